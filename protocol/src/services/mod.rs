//! The run's iceoryx2 services: names, every setting, one `open_*_service` function per
//! service (used by both sides, via the typed ports below), and the typed ports.
//!
//! iceoryx2 fixes a service's settings when the first process creates it; later opens only
//! check the settings they name. Every process therefore opens each service through the one
//! function here, with `open_or_create`, so any process may start first.
//!
//! | service | pattern | payload | who writes → who reads |
//! |---|---|---|---|
//! | [`names::RUN_SPEC`] | pub-sub, history 1 | `[u8]` (bincode [`RunSpec`](crate::RunSpec)) | learner → actors, launch |
//! | [`names::WEIGHTS`] | pub-sub, history 1 | `[f32]` + [`WeightsHeader`] | learner → actors |
//! | [`names::ROLLOUTS`] | pub-sub, no history, no overflow | `[f32]` + [`RolloutHeader`] | actors → learner |
//! | [`names::CONTROL`] | pub-sub, history 1 | [`ControlMessage`] | learner, launch → actors |
//! | [`names::ROLLOUT_READY`] | event | — | actors (after each rollout) → learner |
//! | [`names::WEIGHTS_READY`] | event | — | learner (after weights, a stop or an evaluation request) → actors, evaluator |
//! | [`names::EVAL_REQUESTS`] | pub-sub, history 1 | `[f32]` + [`EvalRequest`] | learner → evaluator (Python environments) |
//! | [`names::EVAL_RESULTS`] | pub-sub, no history, no overflow | `[f32]` + [`EvalResultHeader`] | evaluator → learner (then rollout_ready) |

mod control;
mod evaluation;
mod events;
mod rollouts;
mod run_spec;
mod weights;

pub use control::{ControlPublisher, ControlSubscriber};
pub use evaluation::{EvalRequestPublisher, EvalResultSubscriber, EvalResults};
pub use events::{RolloutReadyListener, WeightsReadyListener, WeightsReadyNotifier};
pub use rollouts::{Received, RolloutLoan, RolloutPublisher, RolloutSubscriber, ValidRollout};
pub use run_spec::{RunSpecPublisher, RunSpecSubscriber};
pub use weights::{WeightsPublisher, WeightsSubscriber};

use iceoryx2::prelude::{ipc, ServiceName};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::error::ProtocolError;
use crate::wire::{ControlMessage, EvalRequest, EvalResultHeader, RolloutHeader, WeightsHeader};
use crate::Node;

/// Service names (inside the run's isolated iceoryx2 domain, see [`crate::run`]).
pub mod names {
    /// Run spec (pub-sub).
    pub const RUN_SPEC: &str = "proxima/run_spec";
    /// Weights broadcast (pub-sub).
    pub const WEIGHTS: &str = "proxima/weights";
    /// Rollouts (pub-sub).
    pub const ROLLOUTS: &str = "proxima/rollouts";
    /// Control messages (pub-sub).
    pub const CONTROL: &str = "proxima/control";
    /// "A rollout was sent" (event).
    pub const ROLLOUT_READY: &str = "proxima/rollout_ready";
    /// "New weights, or a stop, were sent" (event).
    pub const WEIGHTS_READY: &str = "proxima/weights_ready";
    /// Evaluation requests (pub-sub), for an environment only Python has.
    pub const EVAL_REQUESTS: &str = "proxima/eval_requests";
    /// Evaluation results (pub-sub).
    pub const EVAL_RESULTS: &str = "proxima/eval_results";
}

/// Every service setting. Shared-memory cost of a pub-sub publisher: its data segment holds
/// `max_subscribers * (buffer + borrowed) + history + max_loaned` chunks of the largest sample.
///
/// **The bridge** (a run across hosts, `bridge/`) takes, in each host's domain, one node, one
/// publisher and one subscriber of every pub-sub service, one notifier and one listener of
/// every event service (its tunnel's ports), plus a second node with one weights, run-spec and
/// control subscriber and one listener of each event (its own wake-ups and its resend of the
/// newest weights). Those fit the "tools" room of every limit below ([`EXTRA_PARTICIPANTS`],
/// the spare publisher slots), with the one exception said at [`ROLLOUT_MAX_SUBSCRIBERS`].
/// Remote actors do not count against the learner host's limits: they all arrive through the
/// tunnel's one rollout publisher (see [`ROLLOUT_BUFFER`]).
pub mod settings {
    use crate::MAX_ACTORS;

    /// Room for processes other than the learner and actors (launch, monitoring or
    /// fault-injection tools, a restarted process before dead-node clean-up).
    pub const EXTRA_PARTICIPANTS: usize = 8;
    /// `max_nodes` of every service: all actors, the learner, launch and tools.
    pub const MAX_NODES: usize = MAX_ACTORS as usize + EXTRA_PARTICIPANTS;
    /// Readers of a broadcast service (run spec, weights, control): every actor, plus tools.
    pub const BROADCAST_MAX_SUBSCRIBERS: usize = MAX_ACTORS as usize + EXTRA_PARTICIPANTS;

    /// Run spec: publishers (learner, a restarted learner before clean-up).
    pub const RUN_SPEC_MAX_PUBLISHERS: usize = 2;
    /// Run spec: the most bytes of an encoded spec (slice length).
    pub const RUN_SPEC_MAX_BYTES: usize = crate::spec::MAX_RUN_SPEC_BYTES;

    /// Weights: publishers (learner, a restarted learner before clean-up).
    pub const WEIGHTS_MAX_PUBLISHERS: usize = 2;
    /// Weights: samples a subscriber may hold at once (per publisher).
    pub const WEIGHTS_MAX_BORROWED: usize = 1;

    /// Rollouts: publishers (every actor, a restarted actor, a fault-injection tool).
    pub const ROLLOUT_MAX_PUBLISHERS: usize = MAX_ACTORS as usize + 2;
    /// Rollouts: subscribers (the learner, and one tool or the bridge's tunnel: a run that
    /// spans hosts has no room for a tool on the learner's host).
    pub const ROLLOUT_MAX_SUBSCRIBERS: usize = 2;
    /// Rollouts: queued samples per publisher → subscriber connection. Safe overflow is off, so
    /// a full queue makes the actor's send drop the rollout for that subscriber (it never blocks
    /// by default; see [`crate::RolloutPublisher::with_send_timeout`]).
    ///
    /// Sized for the bridge (`bridge/`): on the learner's host every actor of the other hosts
    /// arrives through the one publisher of the bridge's tunnel, so that one connection queues
    /// what all remote actors sent while the learner trained. An actor has at most
    /// `segments_per_version` rollouts (the fast preset: 2) of one policy version in flight,
    /// so 64 holds at least one per actor of [`MAX_ACTORS`] and two each for 32 remote actors
    /// (it was 8 before the bridge). Cost: every rollout publisher's data segment holds
    /// `ROLLOUT_MAX_SUBSCRIBERS * (ROLLOUT_BUFFER + ROLLOUT_MAX_BORROWED) + 1` = 137 rollouts
    /// (about 3.3 MB at the fast preset's 24 KB rollout), zeroed when the actor starts.
    pub const ROLLOUT_BUFFER: usize = 64;
    /// Rollouts: [`crate::ValidRollout`]s the learner may hold at once **per actor**.
    pub const ROLLOUT_MAX_BORROWED: usize = 4;

    /// Control: publishers (learner, launch, a restarted learner, a tool).
    pub const CONTROL_MAX_PUBLISHERS: usize = 4;

    /// rollout_ready: notifiers (one per rollout publisher).
    pub const ROLLOUT_READY_MAX_NOTIFIERS: usize = ROLLOUT_MAX_PUBLISHERS;
    /// rollout_ready: listeners (learner, tools).
    pub const ROLLOUT_READY_MAX_LISTENERS: usize = 4;
    /// weights_ready: notifiers (learner's weights and control publishers, launch, tools).
    pub const WEIGHTS_READY_MAX_NOTIFIERS: usize = 8;
    /// weights_ready: listeners (every actor, tools).
    pub const WEIGHTS_READY_MAX_LISTENERS: usize = MAX_ACTORS as usize + EXTRA_PARTICIPANTS;

    /// Evaluation requests: publishers (learner, a restarted learner before clean-up).
    pub const EVAL_REQUESTS_MAX_PUBLISHERS: usize = 2;
    /// Evaluation requests: subscribers (evaluators, a restarted one, the bridge, tools).
    pub const EVAL_REQUESTS_MAX_SUBSCRIBERS: usize = BROADCAST_MAX_SUBSCRIBERS;
    /// Evaluation results: publishers (evaluators, restarted ones before clean-up).
    pub const EVAL_RESULTS_MAX_PUBLISHERS: usize = ROLLOUT_MAX_PUBLISHERS;
    /// Evaluation results: subscribers (the learner, a tool or the bridge).
    pub const EVAL_RESULTS_MAX_SUBSCRIBERS: usize = ROLLOUT_MAX_SUBSCRIBERS;
    /// Evaluation results: queued samples per evaluator → learner connection. An evaluator
    /// sends at most one every 50 ms while episodes end, and the learner reads them between
    /// batches (a synchronous run: while it waits for the evaluation).
    pub const EVAL_RESULTS_BUFFER: usize = 8;
    /// Evaluation results: samples the learner may hold at once.
    pub const EVAL_RESULTS_MAX_BORROWED: usize = 4;
}

/// The run-spec service's port factory.
pub type RunSpecService = publish_subscribe::PortFactory<ipc::Service, [u8], ()>;
/// The weights service's port factory.
pub type WeightsService = publish_subscribe::PortFactory<ipc::Service, [f32], WeightsHeader>;
/// The rollouts service's port factory.
pub type RolloutsService = publish_subscribe::PortFactory<ipc::Service, [f32], RolloutHeader>;
/// The control service's port factory.
pub type ControlService = publish_subscribe::PortFactory<ipc::Service, ControlMessage, ()>;
/// The evaluation-request service's port factory.
pub type EvalRequestsService = publish_subscribe::PortFactory<ipc::Service, [f32], EvalRequest>;
/// The evaluation-result service's port factory.
pub type EvalResultsService = publish_subscribe::PortFactory<ipc::Service, [f32], EvalResultHeader>;
/// An event service's port factory.
pub type EventService = event::PortFactory<ipc::Service>;

fn service_name(node: &Node, name: &'static str) -> Result<ServiceName, ProtocolError> {
    ServiceName::new(name).map_err(|e| ProtocolError::ServiceOpen {
        run: crate::run::run_name_of(node),
        service: name,
        detail: format!("invalid service name: {e:?}"),
    })
}

fn open_err(node: &Node, service: &'static str, e: impl std::fmt::Debug) -> ProtocolError {
    ProtocolError::ServiceOpen {
        run: crate::run::run_name_of(node),
        service,
        detail: format!("{e:?}"),
    }
}

/// Opens (or creates) the run-spec service: `[u8]`, history 1, buffer 1, borrowed 1, safe
/// overflow on.
pub fn open_run_spec_service(node: &Node) -> Result<RunSpecService, ProtocolError> {
    let name = names::RUN_SPEC;
    node.service_builder(&service_name(node, name)?)
        .publish_subscribe::<[u8]>()
        .max_publishers(settings::RUN_SPEC_MAX_PUBLISHERS)
        .max_subscribers(settings::BROADCAST_MAX_SUBSCRIBERS)
        .max_nodes(settings::MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the weights service: `[f32]` with [`WeightsHeader`], history 1, buffer 1,
/// borrowed 1, safe overflow on, 2 publishers.
pub fn open_weights_service(node: &Node) -> Result<WeightsService, ProtocolError> {
    let name = names::WEIGHTS;
    node.service_builder(&service_name(node, name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightsHeader>()
        .max_publishers(settings::WEIGHTS_MAX_PUBLISHERS)
        .max_subscribers(settings::BROADCAST_MAX_SUBSCRIBERS)
        .max_nodes(settings::MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(settings::WEIGHTS_MAX_BORROWED)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the rollouts service: `[f32]` with [`RolloutHeader`], no history, buffer
/// [`settings::ROLLOUT_BUFFER`], borrowed [`settings::ROLLOUT_MAX_BORROWED`], safe overflow off.
pub fn open_rollouts_service(node: &Node) -> Result<RolloutsService, ProtocolError> {
    let name = names::ROLLOUTS;
    node.service_builder(&service_name(node, name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<RolloutHeader>()
        .max_publishers(settings::ROLLOUT_MAX_PUBLISHERS)
        .max_subscribers(settings::ROLLOUT_MAX_SUBSCRIBERS)
        .max_nodes(settings::MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(settings::ROLLOUT_BUFFER)
        .subscriber_max_borrowed_samples(settings::ROLLOUT_MAX_BORROWED)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the control service: [`ControlMessage`], history 1, buffer 1, borrowed 1,
/// safe overflow on.
pub fn open_control_service(node: &Node) -> Result<ControlService, ProtocolError> {
    let name = names::CONTROL;
    node.service_builder(&service_name(node, name)?)
        .publish_subscribe::<ControlMessage>()
        .max_publishers(settings::CONTROL_MAX_PUBLISHERS)
        .max_subscribers(settings::BROADCAST_MAX_SUBSCRIBERS)
        .max_nodes(settings::MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the evaluation-request service: `[f32]` with [`EvalRequest`], history 1,
/// buffer 1, borrowed 1, safe overflow on (a newer request replaces an unread one).
pub fn open_eval_requests_service(node: &Node) -> Result<EvalRequestsService, ProtocolError> {
    let name = names::EVAL_REQUESTS;
    node.service_builder(&service_name(node, name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<EvalRequest>()
        .max_publishers(settings::EVAL_REQUESTS_MAX_PUBLISHERS)
        .max_subscribers(settings::EVAL_REQUESTS_MAX_SUBSCRIBERS)
        .max_nodes(settings::MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the evaluation-result service: `[f32]` with [`EvalResultHeader`], no
/// history, buffer [`settings::EVAL_RESULTS_BUFFER`], safe overflow off.
pub fn open_eval_results_service(node: &Node) -> Result<EvalResultsService, ProtocolError> {
    let name = names::EVAL_RESULTS;
    node.service_builder(&service_name(node, name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<EvalResultHeader>()
        .max_publishers(settings::EVAL_RESULTS_MAX_PUBLISHERS)
        .max_subscribers(settings::EVAL_RESULTS_MAX_SUBSCRIBERS)
        .max_nodes(settings::MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(settings::EVAL_RESULTS_BUFFER)
        .subscriber_max_borrowed_samples(settings::EVAL_RESULTS_MAX_BORROWED)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the rollout_ready event service.
pub fn open_rollout_ready_service(node: &Node) -> Result<EventService, ProtocolError> {
    let name = names::ROLLOUT_READY;
    node.service_builder(&service_name(node, name)?)
        .event()
        .max_notifiers(settings::ROLLOUT_READY_MAX_NOTIFIERS)
        .max_listeners(settings::ROLLOUT_READY_MAX_LISTENERS)
        .max_nodes(settings::MAX_NODES)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

/// Opens (or creates) the weights_ready event service.
pub fn open_weights_ready_service(node: &Node) -> Result<EventService, ProtocolError> {
    let name = names::WEIGHTS_READY;
    node.service_builder(&service_name(node, name)?)
        .event()
        .max_notifiers(settings::WEIGHTS_READY_MAX_NOTIFIERS)
        .max_listeners(settings::WEIGHTS_READY_MAX_LISTENERS)
        .max_nodes(settings::MAX_NODES)
        .open_or_create()
        .map_err(|e| open_err(node, name, e))
}

fn port_err(
    node: &Node,
    service: &'static str,
    port: &'static str,
    e: impl std::fmt::Debug,
) -> ProtocolError {
    ProtocolError::PortCreate {
        run: crate::run::run_name_of(node),
        service,
        port,
        detail: format!("{e:?}"),
    }
}
