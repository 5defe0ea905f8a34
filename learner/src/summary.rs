//! `summary.json`: the machine-readable result of a run.

use crate::run_log::{RunLog, StopReason};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use crate::config::files::SUMMARY_FILE;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The run reached its goal by the configured criterion.
    pub solved: bool,
    pub stop_reason: StopReason,
    /// Environment steps and updates of the final policy (the one judged solved).
    pub env_steps: u64,
    pub updates: u64,
    /// Updates the learner ran in all; more than `updates` when training went on while the
    /// evaluation that judged the policy solved ran in the background.
    pub updates_run: u64,
    /// Environment steps trained on in all (more than `env_steps` in the same case).
    pub env_steps_run: u64,
    pub episodes: u64,
    /// Seconds from the learner's start to the end of the run.
    pub wall_seconds: f64,
    /// Mean of the last evaluation (for one that stopped early below the threshold, the
    /// mean of the episodes it finished: see `eval_complete`); null when it finished none.
    pub eval_mean_return: Option<f64>,
    pub eval_episodes: usize,
    pub eval_complete: bool,
    /// Mean of the confirmation over `confirm_episodes` further fresh episodes, when the
    /// last evaluation reached the threshold and confirmation was asked for.
    pub confirm_mean_return: Option<f64>,
    /// Rollouts the learner rejected as invalid, over every learner process of the run.
    pub rejected_rollouts: u64,
    /// The same, by reason (`{"non_finite": 12, ...}`).
    pub rejections: proxima_protocol::RejectionCounts,
    /// Rollouts dropped as older than max_policy_lag (never trained on, never counted).
    pub stale_rollouts: u64,
    /// Times the learner was restarted from its checkpoint during the run.
    pub learner_restarts: u64,
    /// Gradient steps skipped because their loss or gradient was not finite.
    pub skipped_gradient_steps: u64,
    /// Times a batch stopped filling and the learner asked the actors for more rollouts
    /// (an actor or host gone, a rollout lost); 0 in a healthy run.
    pub refills: u64,
}

impl Summary {
    pub fn from_log(log: &RunLog, reason: &StopReason) -> Self {
        let eval = log.last_eval.as_ref();
        Self {
            solved: *reason == StopReason::Solved,
            stop_reason: reason.clone(),
            env_steps: log.solved_at.map_or(log.env_steps, |s| s.1),
            updates: log.solved_at.map_or(log.updates, |s| s.0),
            updates_run: log.updates,
            env_steps_run: log.env_steps,
            episodes: log.episodes,
            wall_seconds: log.wall_seconds(),
            // A mean of no episodes is no mean.
            eval_mean_return: eval
                .filter(|e| !e.returns.is_empty())
                .map(|e| e.mean)
                .filter(|m| m.is_finite()),
            eval_episodes: eval.map(|e| e.returns.len()).unwrap_or(0),
            eval_complete: eval.map(|e| e.complete).unwrap_or(false),
            confirm_mean_return: eval.and_then(|e| e.confirm_mean).filter(|m| m.is_finite()),
            rejected_rollouts: log.counters.rejections.total(),
            rejections: log.counters.rejections.clone(),
            stale_rollouts: log.counters.stale_rollouts,
            learner_restarts: log.counters.learner_restarts,
            skipped_gradient_steps: log.counters.skipped_gradient_steps,
            refills: log.counters.refills,
        }
    }

    /// Writes `dir/summary.json` atomically.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let json = serde_json::to_vec_pretty(self).expect("Summary serialises");
        proxima_policy::checkpoint::atomic_write(&dir.join(SUMMARY_FILE), &json)
            .map_err(std::io::Error::other)
    }
}
