//! The one network definition of proxima, used by the learner to train and by the actors to
//! act, and the files a trained policy is kept in.
//!
//! # Layout
//! - [`arch`]: [`PolicyArch`], the architecture options (hidden size, activation, dropout,
//!   shared backbone, initialisation) and the fixed parameter order ([`ParamInfo`]).
//! - [`network`]: [`Policy`], parameters held in one flat `f32` tensor that is also the
//!   weights payload; forward pass giving action logits and state values.
//! - [`host`]: [`HostPolicy`], the same network evaluated in plain Rust for acting (no
//!   libtorch in actor processes), and [`host::ActingPolicy`], what a collector acts with.
//! - [`sampling`]: categorical sampling, log-probabilities, entropy and greedy actions on host
//!   slices (what an actor needs per step, without extra libtorch calls).
//! - [`checkpoint`]: the policy as `safetensors` plus a JSON description of the architecture,
//!   written atomically.

pub mod arch;
pub mod checkpoint;
pub mod host;
pub mod network;
pub mod sampling;

pub use arch::{Activation, InitScheme, ParamInfo, PolicyArch};
pub use host::{ActingPolicy, HostPolicy};
pub use network::{Policy, PolicyError};
