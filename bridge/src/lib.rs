//! The bridge: one training run's iceoryx2 services carried between hosts by iceoryx2's own
//! Zenoh tunnel (`iceoryx2-services-tunnel` 0.9.3 with its Zenoh backend), embedded as a
//! library so that it serves the run's own iceoryx2 domain (prefix and root), which the stock
//! `iox2 tunnel` CLI cannot.
//!
//! One bridge runs on each host of a run: on the learner's host it **listens** (it answers the
//! other hosts, hands out their actor ids and resends the newest run spec, weights and control
//! message); on every other host it **joins** the learner's host. Nothing else travels between
//! the hosts: no protocol of proxima's own, only the tunnel's Zenoh traffic (and Zenoh liveliness
//! tokens and one query for the actor ids).
//!
//! # Layout
//!
//! - [`options`]: [`BridgeOptions`], the role ([`Role::Listen`] / [`Role::Join`]), TLS files,
//!   the pacing.
//! - [`zenoh_config`]: the Zenoh configuration of a trainer, not a demo: peer mode, multicast
//!   and gossip scouting off, connect only to the given endpoints, listen only where asked, no
//!   admin space, no Zenoh shared memory, optional (mutual) TLS, and the Zenoh **namespace**
//!   `proxima/<run>/p<PROTOCOL_VERSION>` that keeps runs and protocol versions apart.
//! - [`services`]: [`RunService`], the six services of a run, and which way each flows.
//! - [`backend`]: [`RunBackend`], the tunnel's Zenoh backend wrapped: it announces and accepts
//!   exactly the run's services, lets each service flow one way only (learner → actors for the
//!   spec, weights, control and weights_ready; actors → learner for rollouts and
//!   rollout_ready), refuses malformed or foreign samples before they reach shared memory, and
//!   counts rollouts per actor.
//! - [`local`]: [`LocalDiscovery`], which tells the tunnel about the run's local services, and
//!   only those (the tunnel's own tracker would take every service of the domain).
//! - [`hosts`]: the hosts of a run: liveliness tokens, the actor-id table and its query, the
//!   check that a joining host and the learner's host belong to the same run and protocol
//!   version ([`preflight`]), peers of another run.
//! - [`keeper`]: on the learner's host, the newest run spec, weights and control message,
//!   resent to the other hosts so that start-up never depends on data sent before discovery
//!   and late actors get the newest weights.
//! - [`wake`]: what the bridge's loop waits on (event-driven by default, or a fixed poll).
//! - [`stats`]: rollouts per host, the periodic report and the stats file.
//! - [`run`]: [`run_bridge`], the loop of `discover()` + `propagate()`.

pub mod backend;
pub mod hosts;
pub mod keeper;
pub mod local;
pub mod options;
pub mod run;
pub mod services;
pub mod stats;
pub mod wake;
pub mod zenoh_config;

pub use backend::{RunBackend, Shared, Side};
pub use hosts::{preflight, HostTable, Preflight};
pub use local::LocalDiscovery;
pub use options::{BridgeOptions, Pacing, Role, TlsFiles};
pub use run::{run_bridge, BridgeExit};
pub use services::RunService;
pub use zenoh_config::{namespace, zenoh_config};

/// Exit codes of the `bridge` binary.
pub mod exit_code {
    /// The bridge was stopped (SIGINT/SIGTERM) or its run ended.
    pub const STOPPED: i32 = 0;
    /// Something failed (the message says what).
    pub const FAILED: i32 = 1;
    /// Bad arguments, or the peer belongs to another run or protocol version: refused.
    pub const REFUSED: i32 = 2;
    /// A joining bridge lost the learner's host for longer than its deadline.
    pub const LEARNER_LOST: i32 = 4;
}

/// The line a joining bridge prints on stdout once it holds its actor ids; `launch --join`
/// waits for it before it starts the actors. Followed by `actor_id_base=B total_actors=N`.
pub const READY_LINE: &str = "PROXIMA_BRIDGE_READY";
