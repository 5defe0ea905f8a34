//! A process of a run that is SIGKILLed leaves its files; claim_run refuses while it lives and
//! cleans up once it is dead and reaped.
//!
//! The child is this test binary again, running only `child_holds_a_node` with
//! `PX_TEST_CHILD_RUN` set.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{spec, unique_run, RunFiles};
use proxima_protocol::*;

const CHILD_ENV: &str = "PX_TEST_CHILD_RUN";

/// Child side: opens a node with a publisher and waits to be killed. A no-op in a normal run.
#[test]
fn child_holds_a_node() {
    let Ok(run) = std::env::var(CHILD_ENV) else {
        return;
    };
    let node = open_node(&run, "victim").unwrap();
    let mut p = RunSpecPublisher::new(&node).unwrap();
    p.publish(&spec(&run, (4, 2, 2), 10)).unwrap();
    let mut w = WeightsPublisher::new(&node, 10, 1).unwrap();
    w.publish(7, &[0.5; 10]).unwrap();
    let _l = RolloutReadyListener::new(&node).unwrap();
    println!("child ready");
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        p.republish().unwrap();
        w.republish().unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn claim_run_refuses_live_runs_and_cleans_dead_ones() {
    if std::env::var(CHILD_ENV).is_ok() {
        return;
    }
    let run = unique_run("crash");
    let _clean = RunFiles(run.clone());
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_holds_a_node",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ENV, &run)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();

    // Wait until the child's node exists.
    let t0 = Instant::now();
    loop {
        match claim_run(&run) {
            Err(ProtocolError::RunInUse { nodes, .. }) => {
                assert!(nodes.contains("victim"), "{nodes}");
                break;
            }
            Ok(_) | Err(_) if t0.elapsed() < Duration::from_secs(20) => {
                std::thread::sleep(Duration::from_millis(20))
            }
            other => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the child's node never appeared: {other:?}");
            }
        }
    }
    // A subscriber in this process sees the child's spec.
    let node = open_node(&run, "observer").unwrap();
    let mut sub = RunSpecSubscriber::new(&node).unwrap();
    let t0 = Instant::now();
    while sub.latest().unwrap().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(10), "spec never arrived");
        std::thread::sleep(Duration::from_millis(10));
    }
    drop((sub, node));

    // SIGKILL and reap: its files stay behind, but the run is claimable.
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !leftover_files(&run).is_empty(),
        "a killed process leaves its files"
    );
    let removed = claim_run(&run).unwrap();
    assert!(removed > 0);
    assert!(leftover_files(&run).is_empty());

    // And the name is usable again, with a restarted "learner" taking the publisher slots.
    let node = open_node(&run, "learner").unwrap();
    let _p = RunSpecPublisher::new(&node).unwrap();
    let _w = WeightsPublisher::new(&node, 10, 2).unwrap();
}

#[test]
fn a_restarted_learner_takes_over_before_dead_node_cleanup() {
    if std::env::var(CHILD_ENV).is_ok() {
        return;
    }
    let run = unique_run("restart");
    let _clean = RunFiles(run.clone());
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_holds_a_node",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ENV, &run)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !matches!(claim_run(&run), Err(ProtocolError::RunInUse { .. })) {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "child never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // An actor holding the old learner's weights (version 7, incarnation 1).
    let actor = open_node(&run, "actor-0").unwrap();
    let mut wsub = WeightsSubscriber::new(&actor).unwrap();
    let mut dst = [0.0f32; 10];
    let t0 = Instant::now();
    while wsub.receive_newer(None, &mut dst).unwrap() != Some(7) {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "old weights never arrived"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(wsub.learner_start_unix_ms(), Some(1));
    child.kill().unwrap();
    child.wait().unwrap();

    // Without removing anything: a new learner node cleans the dead node on creation and
    // opens the same services; an actor follows the new incarnation's weights.
    let learner = open_node(&run, "learner").unwrap();
    let mut wpub = WeightsPublisher::new(&learner, 10, 2).unwrap();
    wpub.publish(0, &[1.0; 10]).unwrap();
    assert_eq!(
        wsub.receive_newer(Some(7), &mut dst).unwrap(),
        Some(0),
        "new incarnation wins"
    );
    assert_eq!(wsub.learner_start_unix_ms(), Some(2));
    assert_eq!(dst, [1.0; 10]);
}
