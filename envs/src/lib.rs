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
//! - [`acrobot`]: [`Acrobot`], `Acrobot-v1` (TimeLimit 500): Gymnasium's RK4 integrator
//!   ([`acrobot::rk4`]) over its "book" dynamics ([`acrobot::dsdt`]), `wrap`, `bound`.
//! - [`mountain_car`]: [`MountainCar`], `MountainCar-v0` (TimeLimit 200).
//! - [`mountain_car_continuous`]: [`MountainCarContinuous`], `MountainCarContinuous-v0`
//!   (TimeLimit 999), with Gymnasium's float32 state after each step.
//! - [`pendulum`]: [`Pendulum`], `Pendulum-v1` (TimeLimit 200).
//! - [`numerics`]: the operations where numpy's arithmetic is not the obvious Rust one
//!   (`x**2` is glibc `pow`, Python's floored `%`, numpy's float32 `sin`/`cos`).
//! - [`vec_env`]: [`VecEnv`], E environments (any of [`KNOWN_ENVS`]) stepped together with
//!   automatic reset and allocation-free stepping, discrete (`step_discrete`) or continuous
//!   (`step_continuous`) actions, plus per-episode statistics ([`EpisodeStats`]); used by
//!   the actor process.
//! - `common` (private): reset draws and error constructors the environments share.
//!
//! Reference episodes recorded from Gymnasium live in `envs/golden/` (see its README,
//! `scripts/record-golden` records more); `tests/golden_*.rs` replay them (through
//! `tests/golden_common/`) and require exact equality.

pub mod acrobot;
pub mod cartpole;
mod common;
pub mod env;
pub mod mountain_car;
pub mod mountain_car_continuous;
pub mod numerics;
pub mod pendulum;
pub mod space;
pub mod vec_env;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use env::{
    is_known, known_envs, make, register, Env, EnvError, EnvFactory, EnvSpec, StepResult,
    KNOWN_ENVS,
};
pub use mountain_car::MountainCar;
pub use mountain_car_continuous::MountainCarContinuous;
pub use pendulum::Pendulum;
pub use space::{Action, ActionScalar, Space};
pub use vec_env::{EnvRef, EpisodeStats, VecEnv};
