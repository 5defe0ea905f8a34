//! The counters of a run (rejections by reason, stale rollouts, restarts, skipped gradient
//! steps) travel with the checkpoint, so a learner restarted from it continues them.

use proxima_learner::checkpoint;
use proxima_learner::run_log::RunLog;
use proxima_learner::training::{start_run, training_state};
use proxima_learner::{PpoConfig, Preset};
use proxima_protocol::Rejection;

#[test]
fn a_resumed_learner_continues_every_counter() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("proxima-counters-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = PpoConfig::preset(Preset::Fast);
    let mut first = start_run(&cfg, Some(&dir), false, true, None).unwrap();
    for _ in 0..3 {
        first.log.counters.rejections.record(Rejection::NonFinite);
    }
    first
        .log
        .counters
        .rejections
        .record(Rejection::BehaviorMismatch);
    first.log.counters.stale_rollouts = 7;
    first.log.counters.skipped_gradient_steps = 2;
    checkpoint::save(
        &dir,
        &cfg.env_id,
        &first.updater.policy,
        &first.updater.adam,
        &training_state(&cfg, &first.updater, &first.log),
    )
    .unwrap();

    let resumed: RunLog = start_run(&cfg, Some(&dir), true, true, None).unwrap().log;
    let c = &resumed.counters;
    assert_eq!(c.rejections.get(Rejection::NonFinite), 3);
    assert_eq!(c.rejections.get(Rejection::BehaviorMismatch), 1);
    assert_eq!(c.rejections.total(), 4);
    assert_eq!(c.stale_rollouts, 7);
    assert_eq!(c.skipped_gradient_steps, 2);
    assert_eq!(c.learner_restarts, 1, "this process is the first restart");
    std::fs::remove_dir_all(&dir).unwrap();
}
