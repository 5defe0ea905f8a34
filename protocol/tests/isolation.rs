//! Two runs never see each other, even when one name is a prefix of the other.

mod common;

use std::time::Duration;

use common::{spec, unique_run, RunFiles};
use proxima_protocol::*;

#[test]
fn two_runs_do_not_see_each_others_run_spec() {
    let run_a = unique_run("iso");
    let run_b = format!("{run_a}_b"); // run_a is a prefix of run_b
    let _clean_a = RunFiles(run_a.clone());
    let _clean_b = RunFiles(run_b.clone());

    let learner_a = open_node(&run_a, "learner").unwrap();
    let actor_a = open_node(&run_a, "actor-0").unwrap();
    let actor_b = open_node(&run_b, "actor-0").unwrap();

    let mut sub_a = RunSpecSubscriber::new(&actor_a).unwrap();
    let mut sub_b = RunSpecSubscriber::new(&actor_b).unwrap();
    let mut ready_b = WeightsReadyListener::new(&actor_b).unwrap();
    let mut pub_a = RunSpecPublisher::new(&learner_a).unwrap();
    let spec_a = spec(&run_a, (8, 2, 4), 100);
    assert_eq!(
        pub_a.publish(&spec_a).unwrap(),
        1,
        "only run A's subscriber"
    );
    let mut wpub_a = WeightsPublisher::new(&learner_a, 100, spec_a.learner_start_unix_ms).unwrap();
    wpub_a.publish(0, &[0.5; 100]).unwrap();

    assert_eq!(sub_a.latest().unwrap(), Some(spec_a.clone()));
    assert_eq!(sub_b.latest().unwrap(), None);
    assert!(!ready_b.wait(Duration::from_millis(30)).unwrap());

    // Run B's own learner publishes its spec; run A still sees only its own.
    let learner_b = open_node(&run_b, "learner").unwrap();
    let mut pub_b = RunSpecPublisher::new(&learner_b).unwrap();
    let mut spec_b = spec(&run_b, (8, 2, 4), 100);
    spec_b.env_id = "Acrobot-v1".into();
    assert_eq!(pub_b.publish(&spec_b).unwrap(), 1);
    assert_eq!(sub_b.latest().unwrap(), Some(spec_b));
    assert_eq!(sub_a.latest().unwrap(), Some(spec_a));

    // Removing run A's files leaves run B's alone (the prefix ends in '.', not '_').
    drop((sub_a, pub_a, wpub_a, learner_a, actor_a));
    let b_before = leftover_files(&run_b);
    assert!(!b_before.is_empty());
    assert!(remove_run_files(&run_a).unwrap() > 0);
    assert!(leftover_files(&run_a).is_empty());
    assert_eq!(leftover_files(&run_b), b_before);
}

#[test]
fn longest_run_name_works() {
    // MAX_RUN_NAME_LEN characters: iceoryx2's unix-socket paths (root + prefix + id) must fit.
    let tag = "x".repeat(MAX_RUN_NAME_LEN);
    let base = unique_run("l");
    let run: String = format!("{base}{tag}")
        .chars()
        .take(MAX_RUN_NAME_LEN)
        .collect();
    assert_eq!(run.len(), MAX_RUN_NAME_LEN);
    let _clean = RunFiles(run.clone());
    let node = open_node(&run, "learner").unwrap();
    let mut listener = RolloutReadyListener::new(&node).unwrap();
    let mut wl = WeightsReadyListener::new(&node).unwrap();
    let n = WeightsReadyNotifier::new(&node).unwrap();
    assert_eq!(n.notify().unwrap(), 1);
    assert!(wl.wait(Duration::from_secs(1)).unwrap());
    assert!(!listener.wait(Duration::from_millis(1)).unwrap());
    let layout = RolloutLayout::new(2, 2, 2, 1).unwrap();
    let _p = RolloutPublisher::new(&node, layout).unwrap();
    let _s = RolloutSubscriber::new(&node).unwrap();
}

#[test]
fn bad_run_and_node_names_are_refused() {
    assert!(matches!(
        open_node("no spaces", "learner"),
        Err(ProtocolError::BadRunName { .. })
    ));
    let run = unique_run("names");
    let _clean = RunFiles(run.clone());
    for bad in ["", "a/b", "a b"] {
        assert!(matches!(
            open_node(&run, bad),
            Err(ProtocolError::BadNodeName { .. })
        ));
    }
    assert!(open_node(&run, "actor-0.x_1").is_ok());
}
