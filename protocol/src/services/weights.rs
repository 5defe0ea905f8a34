//! Weights broadcast: [`WeightsPublisher`] (learner) and [`WeightsSubscriber`] (actors).

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{ipc, AllocationStrategy, PortFactory};

use super::{
    names, open_weights_ready_service, open_weights_service, port_err, EventService, WeightsService,
};
use crate::error::ProtocolError;
use crate::spec::MAX_PARAMS;
use crate::wire::WeightsHeader;
use crate::{Node, PROTOCOL_VERSION};

/// Publishes the flat parameter vector, `[f32; num_params]`, with a [`WeightsHeader`], and
/// notifies the weights_ready event after each publish.
pub struct WeightsPublisher {
    run: String,
    num_params: usize,
    learner_start_unix_ms: u64,
    publisher: Publisher<ipc::Service, [f32], WeightsHeader>,
    service: WeightsService,
    notifier: Notifier<ipc::Service>,
    _ready: EventService,
    published: bool,
    /// Subscriber count at the last publish or republish (to notice newcomers).
    known_subscribers: usize,
}

impl WeightsPublisher {
    /// Opens the weights service and creates a publisher sized for exactly `num_params` f32
    /// (static allocation). `learner_start_unix_ms` is the learner incarnation written into
    /// every header (the same value as in the run spec).
    pub fn new(
        node: &Node,
        num_params: usize,
        learner_start_unix_ms: u64,
    ) -> Result<Self, ProtocolError> {
        if num_params == 0 || num_params as u64 > MAX_PARAMS {
            return Err(ProtocolError::BadRunSpec {
                field: "num_params",
                problem: format!("must be 1 to {MAX_PARAMS}, is {num_params}"),
            });
        }
        let service = open_weights_service(node)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(num_params)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_err(node, names::WEIGHTS, "publisher", e))?;
        let ready = open_weights_ready_service(node)?;
        let notifier = ready
            .notifier_builder()
            .create()
            .map_err(|e| port_err(node, names::WEIGHTS_READY, "notifier", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            num_params,
            learner_start_unix_ms,
            publisher,
            service,
            notifier,
            _ready: ready,
            published: false,
            known_subscribers: 0,
        })
    }

    /// Number of parameters this publisher sends.
    pub fn num_params(&self) -> usize {
        self.num_params
    }

    /// Sends `params` as policy version `version`, written straight into shared memory (one
    /// copy, from `params`), then notifies weights_ready. Refuses a wrong length
    /// ([`ProtocolError::WeightsLength`]) and non-finite values
    /// ([`ProtocolError::NonFiniteWeights`]). Returns the subscribers reached now.
    pub fn publish(&mut self, version: u64, params: &[f32]) -> Result<usize, ProtocolError> {
        if params.len() != self.num_params {
            return Err(ProtocolError::WeightsLength {
                expected: self.num_params as u64,
                got: params.len() as u64,
            });
        }
        if let Some(index) = params.iter().position(|v| !v.is_finite()) {
            return Err(ProtocolError::NonFiniteWeights { version, index });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.num_params)
            .map_err(|e| ProtocolError::Loan {
                run: self.run.clone(),
                service: names::WEIGHTS,
                detail: format!("{e:?}"),
            })?;
        *sample.user_header_mut() = WeightsHeader {
            protocol_version: PROTOCOL_VERSION,
            _reserved: 0,
            version,
            num_params: self.num_params as u64,
            learner_start_unix_ms: self.learner_start_unix_ms,
        };
        let n = sample
            .write_from_slice(params)
            .send()
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::WEIGHTS,
                detail: format!("{e:?}"),
            })?;
        self.published = true;
        self.known_subscribers = self.service.dynamic_config().number_of_subscribers();
        self.notify()?;
        Ok(n)
    }

    fn notify(&self) -> Result<(), ProtocolError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| ProtocolError::Event {
                run: self.run.clone(),
                service: names::WEIGHTS_READY,
                detail: format!("notify: {e:?}"),
            })
    }

    /// Delivers the newest weights to subscribers that joined since the last send (history of
    /// 1), without sending a new sample, and notifies weights_ready when the number of
    /// subscribers grew, so a newly joined actor waiting for its first weights wakes (and
    /// actors that are not waiting do not pile up notifications). Call it periodically, e.g.
    /// every few hundred ms; it is cheap when nobody joined. A no-op before the first
    /// [`Self::publish`].
    pub fn republish(&mut self) -> Result<(), ProtocolError> {
        if !self.published {
            return Ok(());
        }
        self.publisher
            .update_connections()
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::WEIGHTS,
                detail: format!("update_connections: {e:?}"),
            })?;
        let subscribers = self.service.dynamic_config().number_of_subscribers();
        let grew = subscribers > self.known_subscribers;
        self.known_subscribers = subscribers;
        if grew {
            self.notify()?;
        }
        Ok(())
    }
}

/// Receives weights into a caller-owned buffer.
pub struct WeightsSubscriber {
    run: String,
    subscriber: Subscriber<ipc::Service, [f32], WeightsHeader>,
    _service: WeightsService,
    learner_start_unix_ms: Option<u64>,
}

impl WeightsSubscriber {
    /// Opens the weights service and creates a subscriber.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let service = open_weights_service(node)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| port_err(node, names::WEIGHTS, "subscriber", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            subscriber,
            _service: service,
            learner_start_unix_ms: None,
        })
    }

    /// Learner incarnation of the last weights accepted by [`Self::receive_newer`].
    pub fn learner_start_unix_ms(&self) -> Option<u64> {
        self.learner_start_unix_ms
    }

    /// Drains every pending weights sample and copies the newest acceptable one into `dst`.
    /// Returns its version, or `None` (and leaves `dst` untouched) if nothing newer arrived.
    ///
    /// A sample is newer if `newer_than` is `None`, or its version is greater than
    /// `newer_than`, or it comes from a later learner incarnation than the last accepted one (a
    /// restarted learner counts versions from 0 again); samples of an earlier incarnation
    /// are skipped. Every sample's header is checked first: protocol version
    /// ([`ProtocolError::VersionMismatch`]), `num_params == dst.len()`
    /// ([`ProtocolError::WeightsLength`]), payload length, and all values finite
    /// ([`ProtocolError::NonFiniteWeights`]); a failing sample is consumed and its error
    /// returned.
    pub fn receive_newer(
        &mut self,
        newer_than: Option<u64>,
        dst: &mut [f32],
    ) -> Result<Option<u64>, ProtocolError> {
        let mut accepted: Option<u64> = None;
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    return Err(ProtocolError::Receive {
                        run: self.run.clone(),
                        service: names::WEIGHTS,
                        detail: format!("{e:?}"),
                    })
                }
            };
            let h = *sample.user_header();
            if h.protocol_version != PROTOCOL_VERSION {
                return Err(ProtocolError::VersionMismatch {
                    ours: PROTOCOL_VERSION,
                    theirs: h.protocol_version,
                });
            }
            let payload = sample.payload();
            if h.num_params != dst.len() as u64 || payload.len() != dst.len() {
                return Err(ProtocolError::WeightsLength {
                    expected: dst.len() as u64,
                    got: if h.num_params != dst.len() as u64 {
                        h.num_params
                    } else {
                        payload.len() as u64
                    },
                });
            }
            if let Some(index) = payload.iter().position(|v| !v.is_finite()) {
                return Err(ProtocolError::NonFiniteWeights {
                    version: h.version,
                    index,
                });
            }
            let newer = match self.learner_start_unix_ms {
                Some(held) if h.learner_start_unix_ms < held => false,
                Some(held) if h.learner_start_unix_ms > held => true,
                _ => {
                    let floor = accepted.or(newer_than);
                    floor.is_none_or(|v| h.version > v)
                }
            };
            if newer {
                dst.copy_from_slice(payload);
                accepted = Some(h.version);
                self.learner_start_unix_ms = Some(h.learner_start_unix_ms);
            }
        }
        Ok(accepted)
    }
}
