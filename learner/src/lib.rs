//! The learner: PPO on libtorch, as a library that the `learner` binary drives over
//! iceoryx2 and that tests drive in-process.
//!
//! # Layout
//! - [`config`]: [`PpoConfig`], every hyperparameter with its `--help` line; the `seed`
//!   (tutorial) and `fast` presets; TOML and flag overrides; validation.
//! - [`network`]: [`Policy`], the network of `proxima_policy` on libtorch, for training.
//! - [`config`]: re-export of the `proxima-config` crate.
//! - [`advantage`]: returns and advantages as pure functions (the tutorial's, and GAE with
//!   bootstrapping at truncation).
//! - [`loss`]: the loss terms (clipped surrogate, entropy, value loss, reductions) and the
//!   update's diagnostics (approximate KL, clip fraction, explained variance).
//! - [`optim`]: Adam on the flat parameter buffer, global gradient-norm clipping, the
//!   learning-rate schedule.
//! - [`batch`]: rollouts ([`batch::Segment`]) to the tensors of one update.
//! - [`update`]: [`update::PpoUpdater`], the epochs over minibatches of one update.
//! - [`background_eval`]: evaluation on its own thread for asynchronous runs.
//! - [`evaluate`]: greedy evaluation over fresh episodes; the solved criteria.

pub mod advantage;
pub mod background_eval;
pub mod batch;
pub mod evaluate;
pub mod loss;
pub mod network;
pub mod optim;
pub mod plots;
pub mod update;

pub use config::{PpoConfig, PpoOverrides, Preset};
pub use network::Policy;
/// The configuration lives in its own libtorch-free crate (`launch` reads it too).
pub use proxima_config as config;
pub mod checkpoint;
pub mod local;
pub mod run_log;
pub mod service;
pub mod summary;
