//! The one network definition of proxima: its architecture, the fixed order of its
//! parameters (the weights broadcast), a plain-Rust evaluator for acting, and the files a
//! trained policy is kept in. libtorch-free, so actor processes start in milliseconds; the
//! learner trains the same network on libtorch (`proxima_learner::network`).
//!
//! # Layout
//! - [`error`]: [`PolicyError`].
//! - [`arch`]: [`PolicyArch`], the architecture options (action distribution, hidden size,
//!   activation, dropout, shared backbone, initialisation), the fixed parameter order
//!   ([`ParamInfo`]) and where each layer sits in it ([`LayerIndices`]).
//! - [`host`]: [`HostPolicy`], the same network evaluated in plain Rust for acting (no
//!   libtorch in actor processes), and [`host::ActingPolicy`], what a collector acts with.
//! - [`distribution`]: the action distributions ([`ActionDistribution`]: categorical,
//!   diagonal Gaussian) on host slices: sampling, log-probabilities, entropy, greedy actions
//!   (what an actor needs per step, without extra libtorch calls).
//! - [`checkpoint`]: the policy as `safetensors` plus a JSON description of the architecture,
//!   written atomically.

pub mod arch;
pub mod checkpoint;
pub mod distribution;
pub mod error;
pub mod host;

pub use arch::{
    ActionDistribution, Activation, InitScheme, LayerIndices, ParamInfo, PolicyArch, OBS_NORM_CLIP,
    OBS_NORM_EPSILON, OBS_NORM_INITIAL_COUNT,
};
pub use error::PolicyError;
pub use host::{ActingPolicy, HostPolicy};
