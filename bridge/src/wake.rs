//! What the bridge's loop sleeps on ([`crate::Pacing`]).
//!
//! The tunnel is driven by polling (`propagate()` moves whatever is pending). Polling every
//! millisecond keeps latency low but costs CPU even when idle; polling every 100 ms (the stock
//! CLI's default) is cheap but adds up to 100 ms per hop and, in the notes' probe, lost data
//! under load. The default here is event-driven: the loop sleeps in `ppoll(2)` on
//!
//! - an iceoryx2 listener of the run's own wake-up event for what this host sends (an actor's
//!   `rollout_ready` on a joining host, the learner's `weights_ready`, which also follows every
//!   stop, on the learner's host), and
//! - an eventfd that a Zenoh subscriber on the tunnel's keys (`iox2/**`, remote origin only)
//!   bumps whenever a sample or event arrives from another host,
//!
//! and at the latest after the fallback (20 ms), for what has no event (the run spec). So a
//! sample is carried within microseconds of its arrival and an idle bridge wakes 50 times a
//! second. `--poll-ms N` restores fixed polling (for comparison; `bench` measures both).

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{ipc, FileDescriptorBased};
use proxima_protocol::services::{
    open_rollout_ready_service, open_weights_ready_service, EventService,
};
use zenoh::sample::Locality;
use zenoh::Wait;

use crate::backend::Side;
use crate::options::Pacing;

struct Events {
    // Drop order: the Zenoh subscriber (whose callback writes the eventfd) first.
    _subscriber: zenoh::pubsub::Subscriber<()>,
    listener: Listener<ipc::Service>,
    _service: EventService,
    eventfd: OwnedFd,
}

/// See the module docs.
pub struct Wake {
    pacing: Pacing,
    events: Option<Events>,
}

impl Wake {
    /// Sets up the wake-ups of `pacing` for a bridge on `side`.
    pub fn new(
        node: &proxima_protocol::Node,
        session: &zenoh::Session,
        side: Side,
        pacing: Pacing,
    ) -> Result<Self, String> {
        if let Pacing::Poll(_) = pacing {
            return Ok(Wake {
                pacing,
                events: None,
            });
        }
        // SAFETY: eventfd returns a new descriptor or -1.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(format!("eventfd: {}", std::io::Error::last_os_error()));
        }
        // SAFETY: fd is a fresh descriptor owned by nobody else.
        let eventfd = unsafe { OwnedFd::from_raw_fd(fd) };
        let raw = eventfd.as_raw_fd();
        let subscriber = session
            .declare_subscriber("iox2/**")
            .allowed_origin(Locality::Remote)
            .callback(move |_sample| {
                let one: u64 = 1;
                // SAFETY: writes 8 bytes from a local into the eventfd, which outlives this
                // subscriber (see the field order of Events).
                unsafe {
                    libc::write(raw, (&one as *const u64).cast(), 8);
                }
            })
            .wait()
            .map_err(|e| format!("cannot subscribe to the tunnel's keys: {e}"))?;
        let service = match side {
            Side::Learner => open_weights_ready_service(node),
            Side::Remote => open_rollout_ready_service(node),
        }
        .map_err(|e| e.to_string())?;
        let listener = service
            .listener_builder()
            .create()
            .map_err(|e| format!("cannot create the bridge's wake-up listener: {e:?}"))?;
        Ok(Wake {
            pacing,
            events: Some(Events {
                _subscriber: subscriber,
                listener,
                _service: service,
                eventfd,
            }),
        })
    }

    /// Sleeps until something arrives or `timeout` (shortened to the pacing's interval or
    /// fallback) passes. Returns whether something woke it.
    pub fn wait(&self, timeout: Duration) -> bool {
        let (Pacing::Events { fallback } | Pacing::Poll(fallback)) = self.pacing;
        let timeout = timeout.min(fallback);
        let Some(ev) = &self.events else {
            std::thread::sleep(timeout);
            return false;
        };
        // SAFETY: the listener's descriptor lives as long as the listener, which outlives this
        // call; ppoll only reads the descriptors.
        let lfd = unsafe { ev.listener.file_descriptor().native_handle() };
        let mut fds = [
            libc::pollfd {
                fd: ev.eventfd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: lfd,
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: fds is a valid array of 2 pollfd; ts a valid timespec; no signal mask.
        let n = unsafe { libc::ppoll(fds.as_mut_ptr(), 2, &ts, std::ptr::null()) };
        if n <= 0 {
            return false;
        }
        if fds[0].revents != 0 {
            let mut buf = 0u64;
            // SAFETY: reads 8 bytes into a local from the non-blocking eventfd.
            unsafe {
                libc::read(ev.eventfd.as_raw_fd(), (&mut buf as *mut u64).cast(), 8);
            }
        }
        if fds[1].revents != 0 {
            while let Ok(Some(_)) = ev.listener.try_wait_one() {}
        }
        true
    }
}
