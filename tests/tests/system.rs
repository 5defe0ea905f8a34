//! End-to-end tests of the distributed system with the real binaries and one actor.

use proxima_tests::*;
use std::process::Command;
use std::time::Duration;

const RUN_TIMEOUT: Duration = Duration::from_secs(120);

/// `launch --actors 1` with a fixed seed trains CartPole-v1 to solved, exits 0, leaves the
/// summary and checkpoint in its run directory and no iceoryx2 file behind.
#[test]
fn launch_with_one_actor_solves_cartpole_and_cleans_up() {
    let dir = TempDir::new("solve");
    let run = unique_run("solve");
    let out = run_cmd(
        Command::new(bin("launch"))
            .args(["--actors", "1", "--seed", "11", "--run", &run])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    assert_eq!(
        out.code(),
        Some(0),
        "launch failed:\n{}\n{}",
        out.stdout,
        out.stderr
    );
    assert!(
        out.stdout.contains("Reached reward threshold"),
        "{}",
        out.stdout
    );
    let s = summary(dir.path());
    assert_eq!(s["solved"], true);
    assert!(s["eval_mean_return"].as_f64().unwrap() >= 475.0, "{s}");
    assert_eq!(s["eval_episodes"], 100);
    assert!(s["env_steps"].as_u64().unwrap() > 0 && s["updates"].as_u64().unwrap() > 0);
    assert!(s["wall_seconds"].as_f64().unwrap() > 0.0);
    for f in [
        "policy.safetensors",
        "policy.json",
        "optimizer.safetensors",
        "state.json",
    ] {
        assert!(
            dir.path().join("checkpoint").join(f).exists(),
            "missing checkpoint/{f}"
        );
    }
    let rows = std::fs::read_to_string(dir.path().join("metrics.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(
        rows as u64,
        1 + s["updates_run"].as_u64().unwrap(),
        "one metrics row per update plus the header"
    );
    assert_no_leftovers(&run);
}

fn run_cmd(cmd: &mut Command) -> Output {
    run(cmd, RUN_TIMEOUT)
}

/// The default asynchronous `launch --actors 2`: the background evaluation that judged the
/// run solved is recorded in metrics.csv against the update it judged, earlier evaluations
/// (partial ones included) have numbers there and in the progress lines, and
/// `test_returns.png` draws them.
#[test]
fn asynchronous_launch_records_the_evaluation_that_solved_it() {
    let dir = TempDir::new("async");
    let run = unique_run("async");
    let out = run_cmd(
        Command::new(bin("launch"))
            .args(["--actors", "2", "--seed", "4242", "--run", &run])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    let solved_update = s["updates"].as_u64().unwrap();
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (update, test, episodes, complete) = (
        col("update"),
        col("test_return"),
        col("test_episodes"),
        col("test_complete"),
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let solving = rows
        .iter()
        .find(|r| r[update].parse::<u64>().unwrap() == solved_update)
        .unwrap_or_else(|| panic!("no row for update {solved_update}:\n{csv}"));
    let solving_return: f64 = solving[test].parse().unwrap();
    assert!(solving_return >= 475.0, "solving row: {solving:?}");
    assert_eq!(solving[episodes], "100", "{solving:?}");
    assert_eq!(solving[complete], "1", "{solving:?}");
    let evaluated = rows
        .iter()
        .filter(|r| r[test].parse::<f64>().unwrap().is_finite())
        .count();
    assert!(evaluated >= 2, "only {evaluated} evaluated rows:\n{csv}");
    // Progress lines carry the evaluations' numbers, not a placeholder.
    assert!(
        out.stdout.lines().any(|l| l.contains("Mean Test Rewards:")
            && !l.contains("Mean Test Rewards:     -")
            && !l.contains("Mean Test Rewards: <")),
        "{}",
        out.stdout
    );
    // The test-return plot draws the solving evaluation: a filled marker in its green.
    let green = count_pixels(&dir.path().join("test_returns.png"), [44, 160, 44]);
    assert!(green > 20, "test_returns.png has {green} green pixels");
    assert_no_leftovers(&run);
}

/// Pixels of exactly `rgb` in a PNG file.
fn count_pixels(path: &std::path::Path, rgb: [u8; 3]) -> usize {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf[..info.buffer_size()]
        .chunks(info.color_type.samples())
        .filter(|px| px[..3] == rgb)
        .count()
}

/// The README's recipe by hand, learner first: the learner and two actors find each other
/// through the run name, the run solves, all exit 0, and the last of them to exit removes
/// every file of the run (nobody else cleans up here: no `launch`, no test clean-up).
#[test]
fn learner_and_actors_by_hand_learner_first() {
    by_hand(true);
}

/// The same, actors first: they wait for their learner.
#[test]
fn learner_and_actors_by_hand_actors_first() {
    by_hand(false);
}

fn by_hand(learner_first: bool) {
    let dir = TempDir::new("hand");
    let run = unique_run("hand");
    let mut learner = Command::new(bin("learner"));
    learner
        .args(["--run", &run, "--actors", "2", "--seed", "4", "--quiet"])
        .arg("--run-dir")
        .arg(dir.path());
    let actor = |id: &str| {
        let mut a = Command::new(bin("actor"));
        a.args(["--run", &run, "--actor-id", id, "--learner-timeout", "30"]);
        a
    };
    let (l, a0, a1) = if learner_first {
        let l = spawn(&mut learner);
        std::thread::sleep(Duration::from_millis(300));
        (l, spawn(&mut actor("0")), spawn(&mut actor("1")))
    } else {
        let a0 = spawn(&mut actor("0"));
        let a1 = spawn(&mut actor("1"));
        std::thread::sleep(Duration::from_millis(500));
        (spawn(&mut learner), a0, a1)
    };
    let lo = wait_with_timeout(l, RUN_TIMEOUT);
    let ao = [
        wait_with_timeout(a0, RUN_TIMEOUT),
        wait_with_timeout(a1, RUN_TIMEOUT),
    ];
    assert_eq!(lo.code(), Some(0), "learner:\n{}\n{}", lo.stdout, lo.stderr);
    for a in &ao {
        assert_eq!(a.code(), Some(0), "actor:\n{}\n{}", a.stdout, a.stderr);
    }
    assert_eq!(summary(dir.path())["solved"], true);
    assert_no_leftovers(&run);
}

/// A synchronous run by hand (no launch to restart anyone) whose actor 1 is SIGKILLed after
/// the first update: actor 0 has published its share of the version and waits, the learner
/// waits for the rest of the batch. The learner must notice the batch stopped filling, ask
/// the actor that remains for more (a refill) and train on to solved, saying so, instead of
/// hanging until its --max-seconds.
#[test]
fn a_run_whose_actor_vanished_trains_on_with_the_actor_that_remains() {
    let dir = TempDir::new("vanish");
    let run = unique_run("vanish");
    let l = spawn(
        Command::new(bin("learner"))
            .args(["--run", &run, "--actors", "2", "--seed", "5"])
            .args(["--synchronous", "true", "--max-seconds", "90"])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    let actor = |id: &str| {
        spawn(Command::new(bin("actor")).args([
            "--run",
            &run,
            "--actor-id",
            id,
            "--learner-timeout",
            "30",
            "--quiet",
        ]))
    };
    let (a0, mut a1) = (actor("0"), actor("1"));
    wait_until("the first update's row", RUN_TIMEOUT, || {
        metrics_rows(dir.path()) >= 1
    });
    kill(a1.id(), libc::SIGKILL);
    let _ = a1.wait();
    let updates_at_kill = metrics_rows(dir.path()) as u64;
    let lo = wait_with_timeout(l, RUN_TIMEOUT);
    let ao = wait_with_timeout(a0, RUN_TIMEOUT);
    assert_eq!(lo.code(), Some(0), "learner:\n{}\n{}", lo.stdout, lo.stderr);
    assert_eq!(ao.code(), Some(0), "actor 0:\n{}\n{}", ao.stdout, ao.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert!(
        s["updates_run"].as_u64().unwrap() > updates_at_kill,
        "no update after the kill: {s}"
    );
    assert!(s["refills"].as_u64().unwrap() >= 1, "{s}");
    assert!(
        lo.stderr.contains("batch short") && lo.stderr.contains("asked the actors for more"),
        "{}",
        lo.stderr
    );
    assert_no_leftovers(&run);
}

/// An actor whose id is outside the learner's --actors is refused with a message naming
/// the problem and exit code 2, and the run still solves with the right actor.
#[test]
fn actor_with_id_outside_the_spec_is_refused() {
    let dir = TempDir::new("badid");
    let run = unique_run("badid");
    let l = spawn(
        Command::new(bin("learner"))
            .args(["--run", &run, "--actors", "1", "--seed", "2", "--quiet"])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    // --quiet: on a loaded machine the learner's start (libtorch) can take over a second,
    // and the actor's progress notice "waiting for the learner" would precede the refusal
    // (a flake seen once in four full runs); the refusal itself is what must be one line.
    let bad = run_cmd(Command::new(bin("actor")).args([
        "--run",
        &run,
        "--actor-id",
        "5",
        "--learner-timeout",
        "30",
        "--quiet",
    ]));
    assert_eq!(bad.code(), Some(2), "{}", bad.stderr);
    assert!(
        bad.stderr.contains("actor id 5 is out of range"),
        "{}",
        bad.stderr
    );
    assert_eq!(
        bad.stderr.trim().lines().count(),
        1,
        "one-line message: {}",
        bad.stderr
    );
    let good = spawn(Command::new(bin("actor")).args(["--run", &run, "--actor-id", "0"]));
    let lo = wait_with_timeout(l, RUN_TIMEOUT);
    let go = wait_with_timeout(good, RUN_TIMEOUT);
    assert_eq!(lo.code(), Some(0), "{}", lo.stderr);
    assert_eq!(go.code(), Some(0), "{}", go.stderr);
    assert_no_leftovers(&run);
}

/// A run spec the actor cannot follow (here: observations of another size than
/// CartPole-v1's) makes the actor exit 2 with a message saying what differs, without
/// publishing anything.
#[test]
fn actor_refuses_a_mismatched_run_spec() {
    let run = unique_run("spec");
    let node = proxima_protocol::open_node(&run, "fake-learner").unwrap();
    let mut spec_pub = proxima_protocol::RunSpecPublisher::new(&node).unwrap();
    let arch = proxima_policy::PolicyArch {
        obs_dim: 5,
        action: proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
        hidden: 8,
        activation: proxima_policy::Activation::Tanh,
        dropout: 0.0,
        shared_backbone: false,
        init: proxima_policy::InitScheme::Orthogonal,
        log_std_init: 0.0,
        normalize_observations: false,
    };
    let spec = proxima_protocol::RunSpec {
        protocol_version: proxima_protocol::PROTOCOL_VERSION,
        run_name: run.clone(),
        env_id: "CartPole-v1".into(),
        obs_dim: 5,
        action: proxima_protocol::ActionShape::Discrete { num_actions: 2 },
        policy_json: serde_json::to_string(&arch).unwrap(),
        num_params: arch.num_params() as u64,
        num_actors: 1,
        num_envs: 2,
        rollout_steps: 4,
        synchronous: false,
        segments_per_version: 1,
        seed: 1,
        learner_pid: std::process::id(),
        learner_start_unix_ms: proxima_protocol::unix_ms_now(),
    };
    spec_pub.publish(&spec).unwrap();
    let mut child = spawn(Command::new(bin("actor")).args([
        "--run",
        &run,
        "--actor-id",
        "0",
        "--learner-timeout",
        "20",
    ]));
    // Late subscribers get the spec on republish.
    let start = std::time::Instant::now();
    let status = loop {
        spec_pub.republish().unwrap();
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "actor did not refuse the spec"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = wait_with_timeout(child, Duration::from_secs(5));
    assert_eq!(status.code(), Some(2), "{}", out.stderr);
    assert!(
        out.stderr.contains("run spec mismatch") && out.stderr.contains("learner says 5"),
        "{}",
        out.stderr
    );
    // This test process is the run's other participant (its fake learner): it leaves the
    // run as every proxima process does, and as the last one it removes the run's files.
    drop(spec_pub);
    drop(node);
    assert!(
        proxima_protocol::leave_run(&run).unwrap(),
        "the test was the last to leave"
    );
    assert_no_leftovers(&run);
}

/// Two runs at the same time never see each other: run A's learner has no actor of its
/// own and must receive nothing, while run B trains next to it and solves.
#[test]
fn concurrent_runs_do_not_see_each_other() {
    let (dir_a, dir_b) = (TempDir::new("isoA"), TempDir::new("isoB"));
    let (run_a, run_b) = (unique_run("isoA"), unique_run("isoB"));
    let a = spawn(
        Command::new(bin("learner"))
            .args([
                "--run",
                &run_a,
                "--actors",
                "1",
                "--quiet",
                "--max-seconds",
                "4",
            ])
            .arg("--run-dir")
            .arg(dir_a.path()),
    );
    let b = run_cmd(
        Command::new(bin("launch"))
            .args(["--actors", "1", "--seed", "5", "--quiet", "--run", &run_b])
            .arg("--run-dir")
            .arg(dir_b.path()),
    );
    let ao = wait_with_timeout(a, RUN_TIMEOUT);
    assert_eq!(b.code(), Some(0), "{}\n{}", b.stdout, b.stderr);
    assert_eq!(summary(dir_b.path())["solved"], true);
    assert_eq!(
        ao.code(),
        Some(3),
        "learner A ran out of time unsolved: {}",
        ao.stderr
    );
    let sa = summary(dir_a.path());
    assert_eq!(sa["env_steps"], 0, "run A received rollouts of run B: {sa}");
    assert_eq!(sa["stop_reason"], "max_seconds");
    // No evaluation ran: no mean, and no plot error for a run with nothing to plot.
    assert!(sa["eval_mean_return"].is_null(), "{sa}");
    assert!(
        !ao.stderr.contains("could not write the plots"),
        "{}",
        ao.stderr
    );
    assert_no_leftovers(&run_a);
    assert_no_leftovers(&run_b);
}

/// Synchronous mode with a seed is reproducible: two runs with the same seed and two
/// actors end with the same weights, bit for bit.
#[test]
fn synchronous_runs_with_the_same_seed_give_the_same_weights() {
    let mut weights = Vec::new();
    for k in 0..2 {
        let dir = TempDir::new(&format!("sync{k}"));
        let run = unique_run("sync");
        let out = run_cmd(
            Command::new(bin("launch"))
                .args([
                    "--actors",
                    "2",
                    "--seed",
                    "9",
                    "--quiet",
                    "--synchronous",
                    "true",
                    "--max-policy-lag",
                    "0",
                ])
                .args(["--max-updates", "6", "--run", &run])
                .arg("--run-dir")
                .arg(dir.path()),
        );
        assert!(
            matches!(out.code(), Some(0) | Some(3)),
            "{}\n{}",
            out.stdout,
            out.stderr
        );
        let (_, flat) =
            proxima_policy::checkpoint::read_policy(&dir.path().join("checkpoint")).unwrap();
        let s = summary(dir.path());
        weights.push((flat, s["env_steps"].clone(), s["updates"].clone()));
    }
    assert_eq!(weights[0].1, weights[1].1, "same env steps");
    assert_eq!(weights[0].2, weights[1].2, "same updates");
    assert!(
        weights[0].0 == weights[1].0,
        "final weights differ between two synchronous runs with seed 9"
    );
}
