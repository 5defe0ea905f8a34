//! The learner: PPO on libtorch, as a library that the `learner` binary drives over
//! iceoryx2 and that tests drive in-process.
//!
//! # Layout
//! - [`config`]: re-export of the libtorch-free `proxima-config` crate: [`PpoConfig`], every
//!   hyperparameter with its `--help` line, the `seed` and `fast` presets, validation.
//! - [`network`]: [`Policy`], the network of `proxima_policy` on libtorch, for training.
//! - [`advantage`]: returns and advantages as pure functions (the tutorial's, and GAE with
//!   bootstrapping at truncation).
//! - [`distribution`]: the action distributions (categorical, diagonal Gaussian) in libtorch:
//!   log-probabilities and entropy of a minibatch.
//! - [`loss`]: the loss terms (clipped surrogate, entropy, value loss, reductions) and the
//!   update's diagnostics (approximate KL, clip fraction, explained variance).
//! - [`optim`]: Adam on the flat parameter buffer, global gradient-norm clipping, the
//!   learning-rate schedule.
//! - [`batch`]: rollouts ([`batch::Segment`]) to the tensors of one update.
//! - [`reward_scale`]: rewards scaled by the running standard deviation of the discounted
//!   return (where the configuration asks for it).
//! - [`analytic`]: the PPO loss's gradient in closed form (no autograd), the fast path of
//!   every categorical network without dropout.
//! - [`fused`]: the closed form one network at a time in bare matmuls, the loss and Adam as
//!   loops, the critic's half on a second thread where asked: the CPU fast path of separate
//!   networks, categorical or Gaussian.
//! - [`update`]: [`update::PpoUpdater`], the epochs over minibatches of one update, with
//!   the autograd gradient as the specification.
//! - [`evaluate`]: greedy evaluation over fresh episodes (on one thread or split over
//!   several), its confirmation; the solved criteria.
//! - [`background_eval`]: evaluation off the learner's thread for asynchronous runs.
//! - [`remote_eval`]: evaluation by an evaluator process, for an environment only Python
//!   has (the same seam: hand over a snapshot, collect its judgement).
//! - [`run_log`]: counters, `metrics.csv`, progress lines and bar, the stop decision.
//! - [`checkpoint`]: the atomic checkpoint folder and resuming from it.
//! - [`summary`]: `summary.json`.
//! - [`plots`]: the three PNG plots of a run.
//! - [`behavior_check`]: replaying the policy version that acted to check a rollout's
//!   behavior log-probs.
//! - [`training`]: the steps every way of training shares: starting a run, one update with
//!   its inline evaluation, checkpoints.
//! - [`in_process`]: in-process training (collector and update in one process).
//! - [`service`]: the learner process of a distributed run (over `proxima_protocol`).
//! - [`refill`]: when the learner asks its actors for more rollouts (a batch that stopped
//!   filling because an actor or a host is gone).
//! - [`cli`]: the learner's command line (the `learner` binary is `cli::main`).

pub mod advantage;
pub mod analytic;
pub mod background_eval;
pub mod batch;
pub mod behavior_check;
pub mod checkpoint;
pub mod cli;
pub mod distribution;
pub mod evaluate;
pub mod fused;
pub mod in_process;
pub mod loss;
pub mod network;
pub mod optim;
pub mod plots;
pub mod refill;
pub mod remote_eval;
pub mod reward_scale;
pub mod run_log;
pub mod service;
pub mod summary;
#[cfg(test)]
mod test_rng;
pub mod training;
pub mod update;

pub use config::{PpoConfig, PpoOverrides, Preset};
pub use network::Policy;
/// The configuration lives in its own libtorch-free crate (`launch` reads it too).
pub use proxima_config as config;

/// Ends the process with `code` once the run's work is done, without running libtorch's
/// static destructors: they deregister thousands of operators and take about 0.12 s of the
/// 0.36 s a bare libtorch process lives, time a user waits for after the run has ended.
/// Everything proxima writes is closed (and so in the kernel's hands) before this is called;
/// only stdout and stderr are flushed here.
pub fn exit_now(code: i32) -> ! {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    // SAFETY: _exit ends the process at once; no Rust state is used afterwards.
    unsafe { libc::_exit(code) }
}
