//! Control messages: [`ControlPublisher`] (learner, launch) and [`ControlSubscriber`]
//! (actors): stop requests, and the learner's refill requests when its batch is short.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{ipc, PortFactory};

use super::{
    names, open_control_service, open_weights_ready_service, port_err, ControlService, EventService,
};
use crate::error::ProtocolError;
use crate::wire::{ControlMessage, COMMAND_REFILL, COMMAND_STOP};
use crate::{Node, PROTOCOL_VERSION};

/// Sends stop and refill requests. The service keeps the last message as history, so an
/// actor that starts after the stop still sees it (after [`Self::republish`] or the next
/// send).
pub struct ControlPublisher {
    run: String,
    learner_start_unix_ms: u64,
    publisher: Publisher<ipc::Service, ControlMessage, ()>,
    service: ControlService,
    notifier: Notifier<ipc::Service>,
    _ready: EventService,
    sent: bool,
    /// Subscriber count at the last send or republish (to notice newcomers).
    known_subscribers: usize,
}

impl ControlPublisher {
    /// Opens the control and weights_ready services. `learner_start_unix_ms` goes into every
    /// message: the learner's incarnation, or 0 when launch or a tool sends.
    pub fn new(node: &Node, learner_start_unix_ms: u64) -> Result<Self, ProtocolError> {
        let service = open_control_service(node)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_err(node, names::CONTROL, "publisher", e))?;
        let ready = open_weights_ready_service(node)?;
        let notifier = ready
            .notifier_builder()
            .create()
            .map_err(|e| port_err(node, names::WEIGHTS_READY, "notifier", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            learner_start_unix_ms,
            publisher,
            service,
            notifier,
            _ready: ready,
            sent: false,
            known_subscribers: 0,
        })
    }

    /// Sends a stop request with a reason from [`crate::stop_reason`], then notifies
    /// weights_ready so actors blocked waiting for weights wake up and see it. Returns the
    /// subscribers reached now.
    pub fn send_stop(&mut self, reason: u32) -> Result<usize, ProtocolError> {
        self.send(COMMAND_STOP, reason)
    }

    /// Asks the actors that hold weights `version` and have published their rollouts of it
    /// for as many again (see [`COMMAND_REFILL`]), then notifies weights_ready so waiting
    /// actors wake up and see it. Returns the subscribers reached.
    pub fn send_refill(&mut self, version: u64) -> Result<usize, ProtocolError> {
        self.send(COMMAND_REFILL, u32::try_from(version).unwrap_or(u32::MAX))
    }

    fn send(&mut self, command: u32, reason: u32) -> Result<usize, ProtocolError> {
        let msg = ControlMessage {
            protocol_version: PROTOCOL_VERSION,
            command,
            learner_start_unix_ms: self.learner_start_unix_ms,
            reason,
            _reserved: 0,
        };
        let n = self
            .publisher
            .send_copy(msg)
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::CONTROL,
                detail: format!("{e:?}"),
            })?;
        self.sent = true;
        self.known_subscribers = self.service.dynamic_config().number_of_subscribers();
        self.notify()?;
        Ok(n)
    }

    /// Delivers the last message to subscribers that joined since, and notifies weights_ready
    /// when the number of subscribers grew. A no-op before the first send.
    pub fn republish(&mut self) -> Result<(), ProtocolError> {
        if !self.sent {
            return Ok(());
        }
        self.publisher
            .update_connections()
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::CONTROL,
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

    /// After a stop: keeps the message available, re-sending it to late joiners, until no
    /// subscriber is left (every actor has gone) or `timeout` passes. Returns whether they left.
    pub fn wait_for_subscribers_to_leave(&mut self, timeout: std::time::Duration) -> bool {
        let start = std::time::Instant::now();
        loop {
            if self.service.dynamic_config().number_of_subscribers() == 0 {
                return true;
            }
            if start.elapsed() >= timeout {
                return false;
            }
            let _ = self.republish();
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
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
}

/// Receives control messages (actor side).
pub struct ControlSubscriber {
    run: String,
    subscriber: Subscriber<ipc::Service, ControlMessage, ()>,
    _service: ControlService,
    stop: Option<ControlMessage>,
    refill: Option<ControlMessage>,
}

impl ControlSubscriber {
    /// Opens the control service and creates a subscriber.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let service = open_control_service(node)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| port_err(node, names::CONTROL, "subscriber", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            subscriber,
            _service: service,
            stop: None,
            refill: None,
        })
    }

    /// `true` once a stop request has been received (sticky: stays `true`). Messages of
    /// another protocol version give [`ProtocolError::VersionMismatch`]; refill requests are
    /// kept for [`Self::take_refill`]; unknown commands are ignored.
    pub fn stop_requested(&mut self) -> Result<bool, ProtocolError> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let msg = *sample.payload();
                    if msg.protocol_version != PROTOCOL_VERSION {
                        return Err(ProtocolError::VersionMismatch {
                            ours: PROTOCOL_VERSION,
                            theirs: msg.protocol_version,
                        });
                    }
                    match msg.command {
                        COMMAND_STOP => self.stop = Some(msg),
                        COMMAND_REFILL => self.refill = Some(msg),
                        _ => {}
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    return Err(ProtocolError::Receive {
                        run: self.run.clone(),
                        service: names::CONTROL,
                        detail: format!("{e:?}"),
                    })
                }
            }
        }
        Ok(self.stop.is_some())
    }

    /// The newest stop message received (reason, sender incarnation), if any. Its
    /// `learner_start_unix_ms` is 0 when launch or a tool sent it: that stop applies to every
    /// learner incarnation.
    pub fn stop_message(&self) -> Option<ControlMessage> {
        self.stop
    }

    /// The newest refill request of the learner incarnation `learner_start_unix_ms` received
    /// by the last [`Self::stop_requested`], as the weights version it is short of; taken
    /// once.
    pub fn take_refill(&mut self, learner_start_unix_ms: u64) -> Option<u64> {
        self.refill
            .take()
            .filter(|m| m.learner_start_unix_ms == learner_start_unix_ms)
            .map(|m| u64::from(m.reason))
    }
}
