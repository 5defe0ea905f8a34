//! Training CartPole-v1 to solved in one process (no shared memory), through the same
//! collection, batch and update code the learner binary uses.

use proxima_learner::in_process::train_in_process;
use proxima_learner::run_log::StopReason;
use proxima_learner::{PpoConfig, Preset};

/// The `fast` preset with a fixed seed reaches a greedy mean of at least 475 over 100
/// fresh episodes well inside its step budget.
#[test]
fn fast_preset_solves_cartpole_in_process() {
    tch::set_num_threads(1);
    let mut cfg = PpoConfig::preset(Preset::Fast);
    cfg.seed = 3;
    let s = train_in_process(&cfg, None, &|| false, true, false).unwrap();
    assert_eq!(s.stop_reason, StopReason::Solved, "{s:?}");
    assert!(s.eval_mean_return.unwrap() >= 475.0 && s.eval_episodes == 100 && s.eval_complete);
    assert!(s.env_steps <= cfg.max_env_steps);
}

/// The tutorial's algorithm (`seed` preset: one episode per update) reaches the tutorial's
/// own criterion (mean of the last 100 greedy test episodes >= 475) within its
/// MAX_EPISODES = 500 updates.
#[test]
fn seed_preset_reaches_the_tutorial_threshold() {
    tch::set_num_threads(1);
    let mut cfg = PpoConfig::preset(Preset::Seed);
    cfg.seed = 1;
    let s = train_in_process(&cfg, None, &|| false, true, false).unwrap();
    assert_eq!(s.stop_reason, StopReason::Solved, "{s:?}");
    assert!(s.updates >= 100 && s.updates <= 500, "{s:?}");
}

/// A run directory gets the configuration, one metrics row per update, a checkpoint and
/// the summary; the checkpoint's counters match the summary.
#[test]
fn in_process_run_writes_its_outputs() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("proxima-inproc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = PpoConfig::preset(Preset::Fast);
    cfg.max_updates = 3;
    cfg.seed = 2;
    let s = train_in_process(&cfg, Some(&dir), &|| false, true, false).unwrap();
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, 1 + s.updates);
    let loaded = proxima_learner::checkpoint::load(&dir).unwrap();
    assert_eq!(loaded.state.updates, s.updates);
    assert_eq!(loaded.state.env_steps, s.env_steps);
    assert_eq!(
        loaded.state.adam_step,
        s.updates * cfg.ppo_steps as u64 * (cfg.batch_steps / cfg.batch_size) as u64,
        "one Adam step per minibatch of every epoch"
    );
    let back: PpoConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    assert_eq!(back, cfg);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An unreachable threshold: every evaluation stops before an episode finishes, and the
/// summary says there is no mean rather than reporting the maximum return.
#[test]
fn a_mean_of_no_episodes_is_null() {
    tch::set_num_threads(1);
    let mut cfg = PpoConfig::preset(Preset::Fast);
    cfg.reward_threshold = 1000.0;
    cfg.max_updates = 2;
    let s = train_in_process(&cfg, None, &|| false, true, false).unwrap();
    assert_eq!(s.stop_reason, StopReason::MaxUpdates, "{s:?}");
    assert_eq!(s.eval_episodes, 0, "{s:?}");
    assert_eq!(s.eval_mean_return, None, "{s:?}");
    assert!(!s.eval_complete);
}
