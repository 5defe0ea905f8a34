//! # Layout
//!
//! Reinforcement-learning environments for proxima, reproducing Gymnasium bit for bit.
//!
//! - [`space`]: observation/action spaces ([`Space`]) and the action type handed to
//!   environments ([`Action`]).
//! - [`env`](mod@env): the [`Env`] trait, [`EnvSpec`], [`StepResult`], [`EnvError`], and the registry
//!   ([`make`], [`KNOWN_ENVS`]).
//! - [`cartpole`]: [`CartPole`], Gymnasium 1.x `CartPole-v1` (TimeLimit 500 included), with
//!   fast inherent methods (`step_discrete`, `reset_to`, ...) used by the vectorised env.
//! - [`vec_env`]: [`VecEnv`], E environments stepped together with automatic reset and
//!   allocation-free stepping, plus per-episode statistics ([`EpisodeStats`]); used by the
//!   actor process.
//!
//! Reference episodes recorded from Gymnasium live in `envs/golden/` (see its README);
//! `tests/golden.rs` replays them and requires exact equality.

pub mod cartpole;
pub mod env;
pub mod space;
pub mod vec_env;

pub use cartpole::CartPole;
pub use env::{make, Env, EnvError, EnvSpec, StepResult, KNOWN_ENVS};
pub use space::{Action, Space};
pub use vec_env::{EpisodeStats, VecEnv};
