//! The contract between proxima's processes: every wire type, iceoryx2 service name and
//! service setting, one constructor per service that both sides call, and the validation of
//! everything that arrives.
//!
//! # Layout
//!
//! - [`run`]: isolation of one training run: the iceoryx2 [`Config`](iceoryx2::config::Config)
//!   derived from the run name (shm prefix, root path), [`open_node`], and the run's files:
//!   [`claim_run`] before a run starts, [`leave_run`] as each process exits (the last one
//!   removes the run's files), [`remove_run_files`] / [`leftover_files`].
//! - [`shutdown`]: the one SIGINT/SIGTERM handler of every proxima process (iceoryx2's own
//!   signal handling is disabled by [`open_node`]).
//! - [`spec`]: [`RunSpec`], the learner's description of the run (environment, observation
//!   size, the actions' kind and size [`ActionShape`], policy architecture, sizes), and its
//!   bincode encoding.
//! - [`layout`]: [`RolloutLayout`], the order and size of the f32 sections in one rollout
//!   payload, and the borrowed section views [`RolloutSections`] / [`RolloutSectionsMut`].
//! - [`wire`]: the fixed `#[repr(C)]` headers and messages that travel in shared memory:
//!   [`WeightsHeader`], [`RolloutHeader`], [`ControlMessage`], stop reasons, [`EvalRequest`],
//!   [`EvalResultHeader`].
//! - [`services`]: service names and every QoS setting in one place ([`services::settings`]),
//!   the `open_*_service` functions, and the typed ports built on them: [`RunSpecPublisher`] /
//!   [`RunSpecSubscriber`], [`WeightsPublisher`] / [`WeightsSubscriber`], [`RolloutPublisher`]
//!   (zero-copy [`RolloutLoan`]) / [`RolloutSubscriber`] ([`Received`], [`ValidRollout`]),
//!   [`ControlPublisher`] / [`ControlSubscriber`], and the wake-up events
//!   ([`RolloutReadyListener`], [`WeightsReadyNotifier`], [`WeightsReadyListener`]), and the
//!   evaluation services of an environment only Python has ([`EvalRequestPublisher`] /
//!   [`EvalResultSubscriber`]: the learner's side; the evaluator is Python).
//! - [`validate`]: pure checks of a received rollout ([`validate_rollout`]) with one
//!   [`Rejection`] per reason and [`RejectionCounts`].
//! - [`error`]: the error type of every fallible call, [`ProtocolError`].
//!
//! Every process of a run opens the services through this crate, so the first process to
//! create a service (whichever it is) creates it with the same settings as everybody else.

#![warn(missing_docs)]

pub mod error;
pub mod layout;
pub mod run;
pub mod services;
pub mod shutdown;
pub mod spec;
pub mod validate;
pub mod wire;

pub use error::ProtocolError;
pub use layout::{RolloutLayout, RolloutSections, RolloutSectionsMut, SectionSize, SECTIONS};
pub use run::{
    claim_run, domain_from_env, iceoryx_config, iceoryx_config_in, leave_run, leftover_files,
    open_node, remove_run_files, run_root, run_root_in, shm_prefix, shm_prefix_in, unix_ms_now,
    validate_domain, validate_run_name, DOMAIN_ENV, MAX_NODE_NAME_LEN, MAX_RUN_NAME_LEN,
};
pub use services::{
    ControlPublisher, ControlSubscriber, EvalRequestPublisher, EvalResultSubscriber, Received,
    RolloutLoan, RolloutPublisher, RolloutReadyListener, RolloutSubscriber, RunSpecPublisher,
    RunSpecSubscriber, ValidRollout, WeightsPublisher, WeightsReadyListener, WeightsReadyNotifier,
    WeightsSubscriber,
};
pub use spec::{ActionShape, RunSpec};
pub use validate::{validate_rollout, Rejection, RejectionCounts, ValidationContext, ValueBounds};
pub use wire::{
    stop_reason, ControlMessage, EvalRequest, EvalResultHeader, RolloutHeader, WeightsHeader,
    COMMAND_REFILL, COMMAND_STOP,
};

/// Version of this wire protocol. Carried in every message; a process that receives another
/// number refuses the message ([`ProtocolError::VersionMismatch`] or
/// [`Rejection::WrongProtocolVersion`]). Bump it with every change to a wire type, a service
/// name or a service setting. (3: the rollout queue grew from 8 to 64 for the bridge; 4: the
/// evaluation services of environments only Python has.)
pub const PROTOCOL_VERSION: u32 = 4;

/// Most actors one run may have. Sizes the per-service limits (publishers, subscribers,
/// notifiers, listeners, nodes); [`RunSpec::num_actors`] must not exceed it.
pub const MAX_ACTORS: u32 = 64;

/// The node type every proxima process uses: inter-process iceoryx2 (`ipc::Service`).
pub type Node = iceoryx2::node::Node<iceoryx2::service::ipc::Service>;
