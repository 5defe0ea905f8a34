//! The one network definition of proxima: its architecture, the fixed order of its
//! parameters (the weights broadcast), a plain-Rust evaluator for acting, and the files a
//! trained policy is kept in. libtorch-free, so actor processes start in milliseconds; the
//! learner trains the same network on libtorch (`proxima_learner::network`).
//!
//! # Layout
//! - [`error`]: [`PolicyError`].
//! - [`arch`]: [`PolicyArch`], the architecture options (hidden size, activation, dropout,
//!   shared backbone, initialisation) and the fixed parameter order ([`ParamInfo`]).
//! - [`host`]: [`HostPolicy`], the same network evaluated in plain Rust for acting (no
//!   libtorch in actor processes), and [`host::ActingPolicy`], what a collector acts with.
//! - [`sampling`]: categorical sampling, log-probabilities, entropy and greedy actions on host
//!   slices (what an actor needs per step, without extra libtorch calls).
//! - [`checkpoint`]: the policy as `safetensors` plus a JSON description of the architecture,
//!   written atomically.

pub mod arch;
pub mod checkpoint;
pub mod error;
pub mod host;
pub mod sampling;

pub use arch::{Activation, InitScheme, ParamInfo, PolicyArch};
pub use error::PolicyError;
pub use host::{ActingPolicy, HostPolicy};
