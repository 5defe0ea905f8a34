//! Run-spec broadcast: [`RunSpecPublisher`] (learner) and [`RunSpecSubscriber`] (actors,
//! launch).

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{ipc, AllocationStrategy};

use super::{names, open_run_spec_service, port_err, settings, RunSpecService};
use crate::error::ProtocolError;
use crate::spec::RunSpec;
use crate::Node;

/// Publishes the [`RunSpec`]; the service keeps the newest one as history for late joiners.
pub struct RunSpecPublisher {
    run: String,
    publisher: Publisher<ipc::Service, [u8], ()>,
    _service: RunSpecService,
    published: bool,
}

impl RunSpecPublisher {
    /// Opens the run-spec service and creates a publisher (static allocation of
    /// [`settings::RUN_SPEC_MAX_BYTES`] per sample).
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let service = open_run_spec_service(node)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(settings::RUN_SPEC_MAX_BYTES)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_err(node, names::RUN_SPEC, "publisher", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            publisher,
            _service: service,
            published: false,
        })
    }

    /// Validates, encodes and sends `spec`. Returns the number of subscribers it reached now;
    /// subscribers that join later get it from the history on the next [`Self::republish`].
    pub fn publish(&mut self, spec: &RunSpec) -> Result<usize, ProtocolError> {
        let bytes = spec.encode()?;
        let sample =
            self.publisher
                .loan_slice_uninit(bytes.len())
                .map_err(|e| ProtocolError::Loan {
                    run: self.run.clone(),
                    service: names::RUN_SPEC,
                    detail: format!("{e:?}"),
                })?;
        let n = sample
            .write_from_slice(&bytes)
            .send()
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::RUN_SPEC,
                detail: format!("{e:?}"),
            })?;
        self.published = true;
        Ok(n)
    }

    /// Delivers the newest published spec to subscribers that joined since the last send or
    /// republish (iceoryx2 only hands history to new subscribers when the publisher updates its
    /// connections). No new sample is sent: existing subscribers see nothing new. Call it
    /// periodically (e.g. every loop iteration of the learner); it is cheap when nobody joined.
    /// A no-op before the first [`Self::publish`].
    pub fn republish(&mut self) -> Result<(), ProtocolError> {
        if !self.published {
            return Ok(());
        }
        self.publisher
            .update_connections()
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::RUN_SPEC,
                detail: format!("update_connections: {e:?}"),
            })
    }
}

/// Receives the [`RunSpec`].
pub struct RunSpecSubscriber {
    run: String,
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    _service: RunSpecService,
    latest: Option<RunSpec>,
}

impl RunSpecSubscriber {
    /// Opens the run-spec service and creates a subscriber.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let service = open_run_spec_service(node)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| port_err(node, names::RUN_SPEC, "subscriber", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            subscriber,
            _service: service,
            latest: None,
        })
    }

    /// The newest spec received so far (drains what arrived since the last call), decoded and
    /// validated; `None` while none has arrived. A spec of another protocol version gives
    /// [`ProtocolError::VersionMismatch`] with both numbers. A restarted learner publishes a spec
    /// with a new `learner_start_unix_ms`; compare it to notice.
    pub fn latest(&mut self) -> Result<Option<RunSpec>, ProtocolError> {
        // With two publishers (a restarted learner beside the not yet cleaned-up old one) the
        // arrival order between them is not defined: the newest incarnation wins.
        let mut newest: Option<RunSpec> = None;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let spec = RunSpec::decode(sample.payload())?;
                    if newest
                        .as_ref()
                        .is_none_or(|n| spec.learner_start_unix_ms >= n.learner_start_unix_ms)
                    {
                        newest = Some(spec);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    return Err(ProtocolError::Receive {
                        run: self.run.clone(),
                        service: names::RUN_SPEC,
                        detail: format!("{e:?}"),
                    })
                }
            }
        }
        if newest.is_some() {
            self.latest = newest;
        }
        Ok(self.latest.clone())
    }
}
