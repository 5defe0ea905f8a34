//! Wake-up events, so nobody polls in a busy loop: rollout_ready (actors → learner; the
//! notifier lives inside [`crate::RolloutPublisher`]) and weights_ready (learner → actors; sent
//! by [`crate::WeightsPublisher::publish`] and [`crate::ControlPublisher::send_stop`]
//! themselves, and by [`WeightsReadyNotifier`] for anyone else).
//!
//! A notification only says "look now": the data is read from the pub-sub services. Waits use
//! `poll(2)` on the listener's file descriptor rather than iceoryx2's timed wait, so an
//! interrupting signal ends the wait early with `Ok(false)` instead of an error (iceoryx2 0.9.3
//! reports an EINTR there as an opaque `InternalFailure`).

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{ipc, FileDescriptorBased};

use super::{
    names, open_rollout_ready_service, open_weights_ready_service, port_err, EventService,
};
use crate::error::ProtocolError;
use crate::Node;

/// Drains at most this many notifications per wait, so a flood cannot pin a waiter.
const MAX_DRAIN: usize = 1 << 16;

struct EventListener {
    run: String,
    service: &'static str,
    listener: Listener<ipc::Service>,
    _factory: EventService,
}

impl EventListener {
    fn new(
        node: &Node,
        service: &'static str,
        factory: EventService,
    ) -> Result<Self, ProtocolError> {
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| port_err(node, service, "listener", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            service,
            listener,
            _factory: factory,
        })
    }

    fn err(&self, detail: String) -> ProtocolError {
        ProtocolError::Event {
            run: self.run.clone(),
            service: self.service,
            detail,
        }
    }

    /// Drains pending notifications without blocking; `true` if there was at least one.
    fn drain(&self) -> Result<bool, ProtocolError> {
        let mut got = false;
        for _ in 0..MAX_DRAIN {
            match self.listener.try_wait_one() {
                Ok(Some(_)) => got = true,
                Ok(None) => break,
                Err(e) => return Err(self.err(format!("try_wait_one: {e:?}"))),
            }
        }
        Ok(got)
    }

    fn wait(&self, timeout: Duration) -> Result<bool, ProtocolError> {
        if self.drain()? {
            return Ok(true);
        }
        // SAFETY: the descriptor belongs to self.listener, which outlives this call; poll only
        // reads it.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            // Round up to whole milliseconds so a short timeout still waits.
            let ms = left.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as libc::c_int;
            let mut pfd = libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd, count 1.
            let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    // A signal: hand control back so the caller can check its stop flag.
                    return Ok(false);
                }
                return Err(self.err(format!("poll: {e}")));
            }
            if rc > 0 && self.drain()? {
                return Ok(true);
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
        }
    }
}

/// Waits for "a rollout was sent" (learner side).
pub struct RolloutReadyListener {
    inner: EventListener,
}

impl RolloutReadyListener {
    /// Opens the rollout_ready service and creates a listener.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let factory = open_rollout_ready_service(node)?;
        Ok(Self {
            inner: EventListener::new(node, names::ROLLOUT_READY, factory)?,
        })
    }

    /// Blocks up to `timeout` for a notification and drains all pending ones. `true`: at least
    /// one rollout was sent since the last wait (receive until `None`). `false`: timeout, or a
    /// signal interrupted the wait.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, ProtocolError> {
        self.inner.wait(timeout)
    }

    /// The underlying iceoryx2 listener, e.g. to attach it to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.inner.listener
    }
}

/// Waits for "new weights or a stop were sent" (actor side).
pub struct WeightsReadyListener {
    inner: EventListener,
}

impl WeightsReadyListener {
    /// Opens the weights_ready service and creates a listener.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let factory = open_weights_ready_service(node)?;
        Ok(Self {
            inner: EventListener::new(node, names::WEIGHTS_READY, factory)?,
        })
    }

    /// Blocks up to `timeout` for a notification and drains all pending ones. `true`: weights
    /// or a stop were sent since the last wait (check both). `false`: timeout, or a signal
    /// interrupted the wait.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, ProtocolError> {
        self.inner.wait(timeout)
    }

    /// The underlying iceoryx2 listener, e.g. to attach it to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.inner.listener
    }
}

/// Notifies weights_ready. The learner's [`crate::WeightsPublisher`] and
/// [`crate::ControlPublisher`] already notify after each send; this is for other senders.
pub struct WeightsReadyNotifier {
    run: String,
    notifier: Notifier<ipc::Service>,
    _factory: EventService,
}

impl WeightsReadyNotifier {
    /// Opens the weights_ready service and creates a notifier.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let factory = open_weights_ready_service(node)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| port_err(node, names::WEIGHTS_READY, "notifier", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            notifier,
            _factory: factory,
        })
    }

    /// Wakes every weights_ready listener; returns how many were reached.
    pub fn notify(&self) -> Result<usize, ProtocolError> {
        self.notifier.notify().map_err(|e| ProtocolError::Event {
            run: self.run.clone(),
            service: names::WEIGHTS_READY,
            detail: format!("notify: {e:?}"),
        })
    }
}
