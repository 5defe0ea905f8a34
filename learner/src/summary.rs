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
    /// Where this learner process's time went (absent in summaries of older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timings: Option<Timings>,
}

/// Seconds of this learner process by what it did: wall-clock seconds of the main thread's
/// steps, and CPU seconds of the main thread and of the whole process (the difference is the
/// other threads': the background evaluator's, in an asynchronous run). Cheap: a clock read
/// around each step. A resumed learner counts from its own start.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// The updates (`PpoUpdater::update`: the epochs of gradient steps).
    pub update_seconds: f64,
    /// Building batches from rollouts (values of each rollout, its behavior check, GAE,
    /// the batch's tensors).
    pub batch_seconds: f64,
    /// Publishing new weights (to the actors and the behavior check's copies).
    pub publish_seconds: f64,
    /// Evaluations on the main thread (synchronous and in-process runs).
    pub inline_eval_seconds: f64,
    /// Gathering batches in a distributed run: waiting for the actors' rollouts and taking
    /// them in (includes `batch_seconds`).
    #[serde(default)]
    pub gather_seconds: f64,
    /// Waiting for the background evaluator's judgement of the previous snapshot before
    /// handing it the next one (asynchronous runs).
    #[serde(default)]
    pub judgement_wait_seconds: f64,
    /// Threads of each gradient step (2: the critic's half on a thread of its own).
    #[serde(default)]
    pub update_threads: usize,
    /// Gradient steps whose critic half the main thread took back, the critic's thread not
    /// having started it by the end of the actor's half (a second core busy elsewhere).
    #[serde(default)]
    pub critic_halves_taken_back: u64,
    /// Gradient steps run on the main thread alone while the background evaluator played
    /// (`--update-threads auto`: the update yields the second core to a judgement).
    #[serde(default)]
    pub steps_yielded_to_evaluator: u64,
    /// CPU seconds of the main thread, and of every thread of the process, from the run
    /// log's start (the learner's clock) to the end.
    pub main_thread_cpu_seconds: f64,
    pub process_cpu_seconds: f64,
    /// CPU seconds of the process before the run log's start (loading libtorch, set-up).
    pub startup_cpu_seconds: f64,
    /// The two CPU clocks at the run log's start.
    #[serde(skip)]
    cpu_at_start: (f64, f64),
}

impl Timings {
    /// Zero timings, with the CPU clocks read now (the start of the learner's clock).
    pub fn starting_now() -> Self {
        Self {
            cpu_at_start: (
                cpu_seconds(libc::CLOCK_THREAD_CPUTIME_ID),
                cpu_seconds(libc::CLOCK_PROCESS_CPUTIME_ID),
            ),
            ..Self::default()
        }
    }
}

/// CPU seconds of `clock` (`CLOCK_THREAD_CPUTIME_ID`, `CLOCK_PROCESS_CPUTIME_ID`).
fn cpu_seconds(clock: libc::clockid_t) -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec it is given.
    if unsafe { libc::clock_gettime(clock, &mut ts) } != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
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
            timings: Some(Timings {
                main_thread_cpu_seconds: cpu_seconds(libc::CLOCK_THREAD_CPUTIME_ID)
                    - log.timings.cpu_at_start.0,
                process_cpu_seconds: cpu_seconds(libc::CLOCK_PROCESS_CPUTIME_ID)
                    - log.timings.cpu_at_start.1,
                startup_cpu_seconds: log.timings.cpu_at_start.1,
                ..log.timings.clone()
            }),
        }
    }

    /// Writes `dir/summary.json` atomically.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let json = serde_json::to_vec_pretty(self).expect("Summary serialises");
        proxima_policy::checkpoint::atomic_write(&dir.join(SUMMARY_FILE), &json)
            .map_err(std::io::Error::other)
    }
}
