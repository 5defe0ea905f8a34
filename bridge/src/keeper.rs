//! [`Keeper`]: on the learner's host, the newest run spec, weights and control message, resent
//! to the other hosts.
//!
//! Why: iceoryx2 0.9.3 delivers a service's history to a new subscriber only when the
//! publisher sends again (or updates its connections), and the tunnel's subscriber on the
//! learner's host is connected once. So what the learner sent before the remote bridge had
//! discovered a service (its run spec, weights version 0) would never reach that host, and an
//! actor that starts on a remote host after the last weights would wait for the next update,
//! which never comes when the learner is waiting for exactly those actors. The keeper holds a
//! copy of the newest sample of each of the three services and puts it on the tunnel's own
//! Zenoh key for the service (`iox2/publish_subscribe/<service hash>`, in the tunnel's format:
//! user header bytes, then payload bytes), as the tunnel itself would: right after a host joins
//! and then every `resend_every` while any host is there. The remote tunnel publishes it into
//! its domain with a fresh send, which also hands the history to the actors that came late.
//!
//! Duplicates are harmless by design of the receivers: actors take only weights newer than
//! the ones they hold, the newest run spec by learner incarnation, and a stop of their own
//! learner incarnation.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use iceoryx2::service::static_config::StaticConfig;
use iceoryx2_integrations_zenoh_tunnel_backend::keys;
use proxima_protocol::services::{
    open_control_service, open_run_spec_service, open_weights_service, ControlService,
    RunSpecService, WeightsService,
};
use proxima_protocol::{ControlMessage, RunSpec, WeightsHeader};
use zenoh::qos::Reliability;
use zenoh::sample::Locality;
use zenoh::Wait;

use crate::backend::Shared;
use crate::services::RunService;

fn bytes_of<T: Copy>(value: &T) -> Vec<u8> {
    // SAFETY: T is one of the protocol's #[repr(C)] headers, made of integers with explicit
    // padding fields, so every byte is initialised.
    unsafe {
        std::slice::from_raw_parts((value as *const T).cast::<u8>(), std::mem::size_of::<T>())
    }
    .to_vec()
}

/// The newest sample of one service, as the tunnel would put it on Zenoh.
struct Held {
    header: Vec<u8>,
    payload: Vec<u8>,
    /// (learner incarnation, version) for weights, (incarnation, 0) for the spec.
    order: (u64, u64),
}

struct Out {
    publisher: zenoh::pubsub::Publisher<'static>,
    header_size: usize,
}

/// See the module docs.
pub struct Keeper {
    spec_sub: Subscriber<ipc::Service, [u8], ()>,
    weights_sub: Subscriber<ipc::Service, [f32], WeightsHeader>,
    control_sub: Subscriber<ipc::Service, ControlMessage, ()>,
    _spec: RunSpecService,
    _weights: WeightsService,
    _control: ControlService,
    held: [Option<Held>; 3],
    out: [Option<Out>; 3],
    resend_every: Duration,
    next_resend: Option<Instant>,
    burst: Vec<Instant>,
    /// Samples resent so far.
    pub resent: u64,
    /// The learner incarnation of the last stop message (0: from launch or a tool).
    stop_of: Option<u64>,
}

const SPEC: usize = 0;
const WEIGHTS: usize = 1;
const CONTROL: usize = 2;

fn slot(service: RunService) -> Option<usize> {
    match service {
        RunService::RunSpec => Some(SPEC),
        RunService::Weights => Some(WEIGHTS),
        RunService::Control => Some(CONTROL),
        _ => None,
    }
}

impl Keeper {
    /// Subscribes to the three services in the learner's domain.
    pub fn new(node: &proxima_protocol::Node, resend_every: Duration) -> Result<Self, String> {
        let e = |what: &str, err: String| format!("keeper: {what}: {err}");
        let spec = open_run_spec_service(node).map_err(|x| e("run spec", x.to_string()))?;
        let weights = open_weights_service(node).map_err(|x| e("weights", x.to_string()))?;
        let control = open_control_service(node).map_err(|x| e("control", x.to_string()))?;
        Ok(Keeper {
            spec_sub: spec
                .subscriber_builder()
                .buffer_size(1)
                .create()
                .map_err(|x| e("run spec subscriber", format!("{x:?}")))?,
            weights_sub: weights
                .subscriber_builder()
                .buffer_size(1)
                .create()
                .map_err(|x| e("weights subscriber", format!("{x:?}")))?,
            control_sub: control
                .subscriber_builder()
                .buffer_size(1)
                .create()
                .map_err(|x| e("control subscriber", format!("{x:?}")))?,
            _spec: spec,
            _weights: weights,
            _control: control,
            held: [None, None, None],
            out: [None, None, None],
            resend_every,
            next_resend: None,
            burst: Vec::new(),
            resent: 0,
            stop_of: None,
        })
    }

    /// Declares the Zenoh publisher for a service once its static config is known.
    pub fn attach(
        &mut self,
        session: &zenoh::Session,
        service: RunService,
        config: &StaticConfig,
    ) -> Result<(), String> {
        let Some(i) = slot(service) else {
            return Ok(());
        };
        if self.out[i].is_some() {
            return Ok(());
        }
        let key = keys::publish_subscribe(config.service_hash());
        let publisher = session
            .declare_publisher(key)
            .allowed_destination(Locality::Remote)
            .reliability(Reliability::Reliable)
            .wait()
            .map_err(|e| format!("keeper: cannot declare a Zenoh publisher: {e}"))?;
        self.out[i] = Some(Out {
            publisher,
            header_size: config
                .publish_subscribe()
                .message_type_details()
                .user_header
                .size(),
        });
        Ok(())
    }

    fn keep(&mut self, i: usize, held: Held) {
        if self.held[i].as_ref().is_none_or(|h| held.order >= h.order) {
            self.held[i] = Some(held);
        }
    }

    /// Takes the newest samples the learner sent; sets the run's rollout size in `shared`.
    pub fn take_newest(&mut self, shared: &Arc<Shared>) {
        while let Ok(Some(s)) = self.spec_sub.receive() {
            let payload = s.payload().to_vec();
            if let Ok(spec) = RunSpec::decode(&payload) {
                if let Ok(layout) = spec.layout() {
                    shared
                        .rollout_bytes
                        .store(layout.payload_len() * 4, Ordering::Relaxed);
                }
                self.keep(
                    SPEC,
                    Held {
                        header: Vec::new(),
                        payload,
                        order: (spec.learner_start_unix_ms, 0),
                    },
                );
            }
        }
        while let Ok(Some(s)) = self.weights_sub.receive() {
            let h = *s.user_header();
            let payload: Vec<u8> = s.payload().iter().flat_map(|v| v.to_ne_bytes()).collect();
            self.keep(
                WEIGHTS,
                Held {
                    header: bytes_of(&h),
                    payload,
                    order: (h.learner_start_unix_ms, h.version),
                },
            );
        }
        while let Ok(Some(s)) = self.control_sub.receive() {
            let m = *s.payload();
            if m.command == proxima_protocol::COMMAND_STOP {
                self.stop_of = Some(m.learner_start_unix_ms);
            }
            // The newest message wins whatever it says (there is no order among them).
            self.held[CONTROL] = Some(Held {
                header: Vec::new(),
                payload: bytes_of(&m),
                order: (0, 0),
            });
        }
    }

    /// A host joined: resend soon, and a little later again (its tunnel may still be
    /// discovering the services).
    pub fn host_joined(&mut self, now: Instant) {
        for ms in [50u64, 300, 1000, 2500] {
            self.burst.push(now + Duration::from_millis(ms));
        }
    }

    /// Resends what is held when due. `hosts_present`: whether any other host is there.
    pub fn tick(&mut self, now: Instant, hosts_present: bool) {
        let burst_due = self.burst.iter().any(|t| *t <= now);
        self.burst.retain(|t| *t > now);
        let periodic_due = hosts_present && self.next_resend.is_none_or(|t| now >= t);
        if !(burst_due || periodic_due) {
            return;
        }
        self.next_resend = Some(now + self.resend_every);
        for i in [SPEC, WEIGHTS, CONTROL] {
            let (Some(held), Some(out)) = (&self.held[i], &self.out[i]) else {
                continue;
            };
            let mut bytes = Vec::with_capacity(out.header_size + held.payload.len());
            bytes.extend_from_slice(&held.header);
            bytes.resize(out.header_size, 0);
            bytes.extend_from_slice(&held.payload);
            if out.publisher.put(bytes).wait().is_ok() {
                self.resent += 1;
            }
        }
    }

    /// Whether the run's learner (the incarnation of the newest spec) or launch has sent a
    /// stop: the run is ending.
    pub fn saw_stop(&self) -> bool {
        let current = self.held[SPEC].as_ref().map(|h| h.order.0);
        match self.stop_of {
            Some(0) => true,
            Some(start) => current == Some(start),
            None => false,
        }
    }

    /// The next time [`Self::tick`] has something to do.
    pub fn next_due(&self) -> Option<Instant> {
        self.burst.iter().copied().chain(self.next_resend).min()
    }
}
