//! [`RunBackend`]: the tunnel's Zenoh backend (`iceoryx2-integrations-zenoh-tunnel-backend`
//! 0.9.3), wrapped for one run.
//!
//! The wrapper delegates every byte that crosses the network to the Zenoh backend's own
//! discovery and relays; it only decides what they may carry:
//!
//! - **which services**: discovery announces and accepts the run's six services
//!   ([`RunService`]) and nothing else;
//! - **which way**: each relay forwards its service one way only ([`RunService::outgoing`]).
//!   Traffic the other way is dropped before it is sent (local rollouts of the learner's
//!   host never leave it) or, arriving, before it is copied into shared memory (nobody on
//!   another host can publish weights or control messages into the learner's host);
//! - **what arrives**: a sample is refused before the tunnel loans memory for it when its
//!   size is not a whole number of its service's elements or is larger than the service
//!   allows (on the learner's host a rollout must have exactly the run spec's size); a rollout
//!   whose actor id is not one the learner's host handed to another host is dropped (so no
//!   host can speak for a local actor or for another host's actors); an event id above the
//!   service's maximum is dropped. Everything else is validated by the learner exactly as a
//!   local rollout is.
//!
//! It also counts, on the learner's host, the rollouts of every actor (local ones as the
//! tunnel's subscriber sees them, remote ones as they arrive) for the per-host report.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use iceoryx2::prelude::{ipc, EventId};
use iceoryx2::service::static_config::StaticConfig;
use iceoryx2_integrations_zenoh_tunnel_backend as zb;
use iceoryx2_services_tunnel_backend::traits::{
    Backend, Discovery, EventRelay, PublishSubscribeRelay, RelayBuilder, RelayFactory,
};
use iceoryx2_services_tunnel_backend::types::publish_subscribe::{
    LoanFn, Sample, SampleMut, SampleMutUninit,
};
use proxima_protocol::RolloutHeader;
use zenoh::Wait;

use crate::hosts::HostTable;
use crate::services::RunService;

type S = ipc::Service;

/// Which host a bridge serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The learner's host (`--listen`).
    Learner,
    /// Another host of the run (`--join`).
    Remote,
}

/// Why an arriving sample was refused.
pub mod refusal {
    /// Not a whole number of elements, or larger than the service allows.
    pub const SIZE: &str = "size";
    /// A rollout of the wrong size for the run spec.
    pub const ROLLOUT_SIZE: &str = "rollout size";
    /// A rollout whose actor id was not handed to a joined host.
    pub const ACTOR_ID: &str = "actor id";
    /// Traffic against the service's direction.
    pub const DIRECTION: &str = "direction";
    /// An event id out of range, or a malformed event.
    pub const EVENT: &str = "event";
    /// A sample the tunnel's relay could not parse (it panicked on it).
    pub const MALFORMED: &str = "malformed";
}

/// Rollouts counted for one actor id.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ActorCount {
    /// Rollouts seen.
    pub rollouts: u64,
    /// Whether they came from another host (else published on this one).
    pub remote: bool,
}

/// Counters of one bridge.
#[derive(Debug, Clone, Default)]
pub struct Counters {
    /// Rollouts per actor id (learner's host: every actor; other hosts: their own actors).
    pub per_actor: BTreeMap<u32, ActorCount>,
    /// Samples and events refused, by reason ([`refusal`]).
    pub refused: BTreeMap<&'static str, u64>,
    /// Samples sent to the other hosts.
    pub sent: u64,
    /// Samples taken in from the other hosts.
    pub received: u64,
    /// Services announced by peers that are not the run's (ignored).
    pub ignored_services: BTreeSet<String>,
}

/// State shared between the bridge's loop and its backend (which the tunnel owns).
#[derive(Debug)]
pub struct Shared {
    /// The host this bridge serves.
    pub side: Side,
    /// The Zenoh session, once the backend has opened it.
    pub session: OnceLock<zenoh::Session>,
    /// Why the backend could not be created (the tunnel reports only that it could not).
    pub creation_error: Mutex<Option<String>>,
    /// Counters.
    pub counters: Mutex<Counters>,
    /// The run spec's rollout payload size in bytes (0 until the spec is known).
    pub rollout_bytes: AtomicUsize,
    /// The actor ids of the hosts (learner's host: the table it hands out).
    pub hosts: Mutex<HostTable>,
    /// Samples taken in during the current `propagate()` (the loop resets it): at most
    /// [`INGEST_PER_ROUND`] per service per round, so that the round ends, the tunnel sends
    /// its wake-up event and the receiver drains its queue before more arrive.
    pub ingested_this_round: Mutex<BTreeMap<u64, usize>>,
    /// Set when a relay stopped at [`INGEST_PER_ROUND`]: the loop goes round again at once.
    pub more_pending: std::sync::atomic::AtomicBool,
}

/// Samples of one service taken in per `propagate()` round at most (see
/// [`Shared::ingested_this_round`]); a quarter of the rollout queue
/// (`proxima_protocol::services::settings::ROLLOUT_BUFFER`).
pub const INGEST_PER_ROUND: usize = proxima_protocol::services::settings::ROLLOUT_BUFFER / 4;

impl Shared {
    /// Empty state for a bridge on `side`.
    pub fn new(side: Side, hosts: HostTable) -> Arc<Self> {
        Arc::new(Shared {
            side,
            session: OnceLock::new(),
            creation_error: Mutex::new(None),
            counters: Mutex::new(Counters::default()),
            rollout_bytes: AtomicUsize::new(0),
            hosts: Mutex::new(hosts),
            ingested_this_round: Mutex::new(BTreeMap::new()),
            more_pending: std::sync::atomic::AtomicBool::new(false),
        })
    }

    fn counters(&self) -> std::sync::MutexGuard<'_, Counters> {
        self.counters.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Counts a refused sample.
    pub fn refuse(&self, why: &'static str) {
        *self.counters().refused.entry(why).or_default() += 1;
    }

    fn count_rollout(&self, actor_id: u32, remote: bool) {
        let mut c = self.counters();
        let e = c.per_actor.entry(actor_id).or_default();
        e.rollouts += 1;
        e.remote = remote;
    }

    /// A copy of the counters.
    pub fn snapshot(&self) -> Counters {
        self.counters().clone()
    }

    /// Starts a `propagate()` round.
    pub fn new_round(&self) {
        self.ingested_this_round
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clear();
        self.more_pending.store(false, Ordering::Relaxed);
    }

    /// Counts one sample taken in for relay `id`; `false` once its round's budget is spent.
    fn take_budget(&self, id: u64) -> bool {
        let mut m = self
            .ingested_this_round
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        let n = m.entry(id).or_default();
        if *n >= INGEST_PER_ROUND {
            self.more_pending.store(true, Ordering::Relaxed);
            return false;
        }
        *n += 1;
        true
    }
}

/// Errors of the wrapped backend.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The backend was created without its shared state (a bug).
    #[error("the bridge backend was created without its shared state")]
    NoSharedState,
    /// Zenoh could not open the session.
    #[error("cannot open the Zenoh session: {0}")]
    Session(String),
    /// The Zenoh backend's discovery could not start.
    #[error("cannot start the tunnel's Zenoh discovery: {0}")]
    Discovery(String),
}

/// Errors of a wrapped relay (the Zenoh relay's, as text).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RelayError(String);

/// The backend's configuration: Zenoh's, and the state shared with the bridge's loop.
#[derive(Debug, Default)]
pub struct BackendConfig {
    /// The Zenoh session's configuration ([`crate::zenoh_config`]).
    pub zenoh: zenoh::Config,
    /// Shared with the loop (required; `Option` only because the tunnel wants `Default`).
    pub shared: Option<Arc<Shared>>,
}

/// The tunnel backend of one run (see the module docs).
#[derive(Debug)]
pub struct RunBackend {
    session: zenoh::Session,
    discovery: RunDiscovery,
    shared: Arc<Shared>,
}

impl Backend<S> for RunBackend {
    type Config = BackendConfig;
    type CreationError = BackendError;
    type Discovery = RunDiscovery;
    type PublishSubscribeRelay = PubSubRelay;
    type EventRelay = EvRelay;
    type RelayFactory<'a>
        = Factory<'a>
    where
        Self: 'a;

    fn create(config: &Self::Config) -> Result<Self, Self::CreationError> {
        let shared = config.shared.clone().ok_or(BackendError::NoSharedState)?;
        let fail = |e: BackendError| {
            *shared
                .creation_error
                .lock()
                .unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
            e
        };
        let session = zenoh::open(config.zenoh.clone())
            .wait()
            .map_err(|e| fail(BackendError::Session(e.to_string())))?;
        let inner = zb::discovery::Discovery::create(&session)
            .map_err(|e| fail(BackendError::Discovery(e.to_string())))?;
        let _ = shared.session.set(session.clone());
        Ok(RunBackend {
            session,
            discovery: RunDiscovery {
                inner,
                shared: shared.clone(),
            },
            shared,
        })
    }

    fn discovery(&self) -> &impl Discovery {
        &self.discovery
    }

    fn relay_builder(&self) -> Self::RelayFactory<'_> {
        Factory {
            inner: zb::relays::Factory::new(&self.session),
            shared: &self.shared,
        }
    }
}

/// The Zenoh backend's discovery, limited to the run's services.
#[derive(Debug)]
pub struct RunDiscovery {
    inner: zb::discovery::Discovery,
    shared: Arc<Shared>,
}

impl Discovery for RunDiscovery {
    type DiscoveryError = zb::discovery::DiscoveryError;
    type AnnouncementError = zb::discovery::AnnouncementError;

    fn announce(&self, static_config: &StaticConfig) -> Result<(), Self::AnnouncementError> {
        if RunService::of(static_config).is_none() {
            return Ok(());
        }
        self.inner.announce(static_config)
    }

    fn discover<E: core::error::Error, F: FnMut(&StaticConfig) -> Result<(), E>>(
        &self,
        mut process_discovery: F,
    ) -> Result<(), Self::DiscoveryError> {
        self.inner.discover(|config| {
            if RunService::of(config).is_some() {
                process_discovery(config)
            } else {
                self.shared
                    .counters()
                    .ignored_services
                    .insert(config.name().to_string());
                Ok(())
            }
        })
    }
}

/// Relay builders for the run's services.
#[derive(Debug)]
pub struct Factory<'a> {
    inner: zb::relays::Factory<'a, S>,
    shared: &'a Arc<Shared>,
}

impl<'a> RelayFactory<S> for Factory<'a> {
    type PublishSubscribeRelay = PubSubRelay;
    type EventRelay = EvRelay;
    type PublishSubscribeBuilder<'c>
        = PubSubBuilder<'c>
    where
        Self: 'c;
    type EventBuilder<'c>
        = EvBuilder<'c>
    where
        Self: 'c;

    fn publish_subscribe<'c>(&self, static_config: &'c StaticConfig) -> PubSubBuilder<'c>
    where
        Self: 'c,
    {
        PubSubBuilder {
            inner: self.inner.publish_subscribe(static_config),
            static_config,
            shared: self.shared.clone(),
        }
    }

    fn event<'c>(&self, static_config: &'c StaticConfig) -> EvBuilder<'c>
    where
        Self: 'c,
    {
        EvBuilder {
            inner: self.inner.event(static_config),
            static_config,
            shared: self.shared.clone(),
        }
    }
}

/// Builds a [`PubSubRelay`].
#[derive(Debug)]
pub struct PubSubBuilder<'c> {
    inner: zb::relays::publish_subscribe::Builder<'c, S>,
    static_config: &'c StaticConfig,
    shared: Arc<Shared>,
}

impl RelayBuilder for PubSubBuilder<'_> {
    type CreationError = zb::relays::publish_subscribe::CreationError;
    type Relay = PubSubRelay;

    fn create(self) -> Result<PubSubRelay, Self::CreationError> {
        let details = self
            .static_config
            .publish_subscribe()
            .message_type_details();
        let service = RunService::of(self.static_config);
        static NEXT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        Ok(PubSubRelay {
            inner: self.inner.create()?,
            service,
            header_size: details.user_header.size(),
            element_size: details.payload.size().max(1),
            shared: self.shared,
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
        })
    }
}

/// Most bytes of one sample of `service` accepted from the network (header included).
fn max_sample_bytes(service: RunService) -> usize {
    use proxima_protocol::spec::{MAX_PARAMS, MAX_RUN_SPEC_BYTES};
    match service {
        RunService::RunSpec => MAX_RUN_SPEC_BYTES,
        RunService::Weights => {
            std::mem::size_of::<proxima_protocol::WeightsHeader>() + MAX_PARAMS as usize * 4
        }
        RunService::Control => std::mem::size_of::<proxima_protocol::ControlMessage>(),
        RunService::Rollouts => crate::zenoh_config::MAX_MESSAGE_BYTES as usize,
        RunService::WeightsReady | RunService::RolloutReady => 0,
    }
}

/// A publish-subscribe relay of the Zenoh backend, one way only (see the module docs).
#[derive(Debug)]
pub struct PubSubRelay {
    inner: zb::relays::publish_subscribe::Relay<S>,
    service: Option<RunService>,
    header_size: usize,
    element_size: usize,
    shared: Arc<Shared>,
    /// Tells this relay's round budget apart from the others'.
    id: u64,
}

/// What the guarded loan function of [`PubSubRelay::receive`] ended with.
enum Guard<E> {
    Refused,
    Loan(E),
}

impl PubSubRelay {
    fn rollout_header(&self, header: *const u8) -> Option<RolloutHeader> {
        if self.service != Some(RunService::Rollouts)
            || self.header_size != std::mem::size_of::<RolloutHeader>()
        {
            return None;
        }
        // SAFETY: the sample's user header is `header_size` bytes long (its service's type
        // details), which is the size of RolloutHeader, a plain #[repr(C)] type of integers
        // valid for every bit pattern; read_unaligned makes no alignment assumption.
        Some(unsafe { std::ptr::read_unaligned(header.cast::<RolloutHeader>()) })
    }

    /// Why an arriving payload of `payload_bytes` is refused, if it is.
    fn check_size(&self, service: RunService, payload_bytes: usize) -> Option<&'static str> {
        if !service.incoming(self.shared.side) {
            return Some(refusal::DIRECTION);
        }
        // `%`, not `is_multiple_of`: the workspace's rust-version is 1.85.
        #[allow(clippy::manual_is_multiple_of)]
        let partial = payload_bytes % self.element_size != 0;
        if partial || payload_bytes + self.header_size > max_sample_bytes(service) {
            return Some(refusal::SIZE);
        }
        if service == RunService::Rollouts {
            let expected = self.shared.rollout_bytes.load(Ordering::Relaxed);
            if expected != 0 && payload_bytes != expected {
                return Some(refusal::ROLLOUT_SIZE);
            }
        }
        None
    }
}

impl PublishSubscribeRelay<S> for PubSubRelay {
    type SendError = RelayError;
    type ReceiveError = RelayError;

    fn send(&self, sample: Sample<S>) -> Result<(), RelayError> {
        let Some(service) = self.service else {
            return Ok(());
        };
        let side = self.shared.side;
        if let Some(h) = self.rollout_header((sample.user_header() as *const _) as *const u8) {
            // Local actors' rollouts: on the learner's host they stay there (counted for the
            // report); on another host they go to the learner.
            self.shared.count_rollout(h.actor_id, side == Side::Remote);
        }
        if !service.outgoing(side) {
            return Ok(());
        }
        self.inner
            .send(sample)
            .map_err(|e| RelayError(format!("{}: {e}", service.short())))?;
        self.shared.counters().sent += 1;
        Ok(())
    }

    fn receive<LoanError>(
        &self,
        loan: &mut LoanFn<'_, S, LoanError>,
    ) -> Result<Option<SampleMut<S>>, RelayError> {
        loop {
            if !self.shared.take_budget(self.id) {
                return Ok(None);
            }
            let mut refused: Option<&'static str> = None;
            let received = {
                let service = self.service;
                let mut guarded =
                    |payload_bytes: usize| -> Result<SampleMutUninit<S>, Guard<LoanError>> {
                        let why = match service {
                            Some(s) => self.check_size(s, payload_bytes),
                            None => Some(refusal::DIRECTION),
                        };
                        if let Some(why) = why {
                            refused = Some(why);
                            return Err(Guard::Refused);
                        }
                        loan(payload_bytes).map_err(Guard::Loan)
                    };
                self.inner.receive(&mut guarded)
            };
            match received {
                Ok(None) => return Ok(None),
                Ok(Some(sample)) => {
                    if self.shared.side == Side::Learner {
                        let header = (sample.user_header() as *const _) as *const u8;
                        if let Some(h) = self.rollout_header(header) {
                            let known = self
                                .shared
                                .hosts
                                .lock()
                                .map(|t| t.is_remote_id(h.actor_id))
                                .unwrap_or(false);
                            if !known {
                                // Dropping the loan returns its memory; nothing is sent.
                                self.shared.refuse(refusal::ACTOR_ID);
                                continue;
                            }
                            self.shared.count_rollout(h.actor_id, true);
                        }
                    }
                    self.shared.counters().received += 1;
                    return Ok(Some(sample));
                }
                Err(zb::relays::publish_subscribe::ReceiveError::IceoryxLoan)
                    if refused.is_some() =>
                {
                    self.shared.refuse(refused.unwrap_or(refusal::SIZE));
                }
                Err(e) => {
                    return Err(RelayError(format!(
                        "{}: {e}",
                        self.service.map(RunService::short).unwrap_or("?")
                    )))
                }
            }
        }
    }
}

/// Builds an [`EvRelay`].
#[derive(Debug)]
pub struct EvBuilder<'c> {
    inner: zb::relays::event::Builder<'c, S>,
    static_config: &'c StaticConfig,
    shared: Arc<Shared>,
}

impl RelayBuilder for EvBuilder<'_> {
    type CreationError = zb::relays::event::CreationError;
    type Relay = EvRelay;

    fn create(self) -> Result<EvRelay, Self::CreationError> {
        Ok(EvRelay {
            inner: self.inner.create()?,
            service: RunService::of(self.static_config),
            max_id: self.static_config.event().event_id_max_value(),
            shared: self.shared,
        })
    }
}

/// An event relay of the Zenoh backend, one way only.
#[derive(Debug)]
pub struct EvRelay {
    inner: zb::relays::event::Relay<S>,
    service: Option<RunService>,
    max_id: usize,
    shared: Arc<Shared>,
}

impl EventRelay<S> for EvRelay {
    type SendError = RelayError;
    type ReceiveError = RelayError;

    fn send(&self, event_id: EventId) -> Result<(), RelayError> {
        match self.service {
            Some(s) if s.outgoing(self.shared.side) => self
                .inner
                .send(event_id)
                .map_err(|e| RelayError(format!("{}: {e}", s.short()))),
            _ => Ok(()),
        }
    }

    fn receive(&self) -> Result<Option<EventId>, RelayError> {
        loop {
            match self.inner.receive() {
                Ok(None) => return Ok(None),
                Ok(Some(id)) => {
                    let allowed = self.service.is_some_and(|s| s.incoming(self.shared.side));
                    if !allowed {
                        self.shared.refuse(refusal::DIRECTION);
                        continue;
                    }
                    if id.as_value() > self.max_id {
                        self.shared.refuse(refusal::EVENT);
                        continue;
                    }
                    return Ok(Some(id));
                }
                Err(zb::relays::event::ReceiveError::InvalidEvent) => {
                    self.shared.refuse(refusal::EVENT);
                }
                Err(e) => return Err(RelayError(format!("event: {e}"))),
            }
        }
    }
}
