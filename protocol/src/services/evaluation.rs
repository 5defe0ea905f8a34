//! Greedy evaluations done by an evaluator process, for an environment that only Python can
//! step (the learner cannot run its episodes itself): [`EvalRequestPublisher`] and
//! [`EvalResultSubscriber`] are the learner's side; the evaluator is
//! `python -m proxima_actor --evaluator` (`python/proxima_actor/evaluator.py`, checked
//! against these types and settings by `tests/tests/python_actor.rs`).
//!
//! A request carries the weights to judge and says which episodes to play (episode `k`
//! seeded `first_seed + k`), so any evaluator, a restarted one included, plays the same
//! episodes; the request service keeps the newest request as history, so an evaluator that
//! starts late, or again after a crash, still gets it. Results stream as episodes end, each
//! `(k, return, length)`; a result repeated by a restarted evaluator is the same episode.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{ipc, AllocationStrategy, PortFactory};

use super::{
    names, open_eval_requests_service, open_eval_results_service, open_weights_ready_service,
    port_err, EvalRequestsService, EvalResultsService, EventService,
};
use crate::error::ProtocolError;
use crate::wire::{EvalRequest, EvalResultHeader};
use crate::{Node, PROTOCOL_VERSION};

/// Publishes evaluation requests (static allocation of `num_params` f32) and notifies
/// weights_ready after each, where evaluators wait.
pub struct EvalRequestPublisher {
    run: String,
    num_params: usize,
    learner_start_unix_ms: u64,
    next_id: u64,
    publisher: Publisher<ipc::Service, [f32], EvalRequest>,
    service: EvalRequestsService,
    notifier: Notifier<ipc::Service>,
    _ready: EventService,
    /// Subscriber count at the last send or republish (to notice evaluators that came since).
    known_evaluators: usize,
}

impl EvalRequestPublisher {
    /// Opens the request and weights_ready services; `learner_start_unix_ms` is the learner
    /// incarnation written into every request.
    pub fn new(
        node: &Node,
        num_params: usize,
        learner_start_unix_ms: u64,
    ) -> Result<Self, ProtocolError> {
        let service = open_eval_requests_service(node)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(num_params.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_err(node, names::EVAL_REQUESTS, "publisher", e))?;
        let ready = open_weights_ready_service(node)?;
        let notifier = ready
            .notifier_builder()
            .create()
            .map_err(|e| port_err(node, names::WEIGHTS_READY, "notifier", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            num_params,
            learner_start_unix_ms,
            next_id: 1,
            publisher,
            service,
            notifier,
            _ready: ready,
            known_evaluators: 0,
        })
    }

    /// Delivers the newest request to evaluators that connected since it was sent, and wakes
    /// them: iceoryx2 hands a service's history to a new subscriber only on the publisher's
    /// next send or `update_connections`, so an evaluator that starts after the request would
    /// otherwise never see it (and the learner would wait for a judgement that never comes).
    pub fn republish(&mut self) -> Result<(), ProtocolError> {
        self.publisher
            .update_connections()
            .map_err(|e| ProtocolError::Send {
                run: self.run.clone(),
                service: names::EVAL_REQUESTS,
                detail: format!("update_connections: {e:?}"),
            })?;
        let evaluators = self.evaluators();
        let grew = evaluators > self.known_evaluators;
        self.known_evaluators = evaluators;
        if grew {
            self.notify()?;
        }
        Ok(())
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

    /// Requests `num_episodes` greedy episodes of `weights` (episode `k` seeded
    /// `first_seed + k`); returns the request's id. `num_episodes = 0` cancels.
    pub fn request(
        &mut self,
        policy_version: u64,
        weights: &[f32],
        first_seed: u64,
        num_episodes: u32,
    ) -> Result<u64, ProtocolError> {
        if weights.len() != self.num_params {
            return Err(ProtocolError::WeightsLength {
                expected: self.num_params as u64,
                got: weights.len() as u64,
            });
        }
        let send_err = |detail: String| ProtocolError::Send {
            run: self.run.clone(),
            service: names::EVAL_REQUESTS,
            detail,
        };
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.num_params)
            .map_err(|e| send_err(format!("loan: {e:?}")))?;
        let request_id = self.next_id;
        self.next_id += 1;
        *sample.user_header_mut() = EvalRequest {
            protocol_version: PROTOCOL_VERSION,
            num_episodes,
            learner_start_unix_ms: self.learner_start_unix_ms,
            request_id,
            policy_version,
            first_seed,
            num_params: self.num_params as u64,
        };
        sample
            .write_from_slice(weights)
            .send()
            .map_err(|e| send_err(format!("{e:?}")))?;
        self.known_evaluators = self.evaluators();
        self.notify()?;
        Ok(request_id)
    }

    /// Evaluators connected now (subscribers of the request service).
    pub fn evaluators(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// One result sample: which request it answers and the episodes it reports.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResults {
    /// The header as sent.
    pub header: EvalResultHeader,
    /// `(episode index, return, length)` of each episode reported.
    pub episodes: Vec<(u32, f64, u32)>,
}

/// Receives evaluation results (the learner's side).
pub struct EvalResultSubscriber {
    run: String,
    subscriber: Subscriber<ipc::Service, [f32], EvalResultHeader>,
    _service: EvalResultsService,
}

impl EvalResultSubscriber {
    /// Opens the result service and creates a subscriber.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let service = open_eval_results_service(node)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(node, names::EVAL_RESULTS, "subscriber", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            subscriber,
            _service: service,
        })
    }

    /// The next result sample, if one arrived. A sample of another protocol version is an
    /// error ([`ProtocolError::VersionMismatch`]); one whose payload is shorter than its
    /// `num_results` triples, or whose indices, returns or lengths are not finite
    /// non-negative integers where they must be, is [`ProtocolError::BadEvalResult`].
    pub fn receive(&mut self) -> Result<Option<EvalResults>, ProtocolError> {
        let sample = match self.subscriber.receive() {
            Ok(Some(s)) => s,
            Ok(None) => return Ok(None),
            Err(e) => {
                return Err(ProtocolError::Receive {
                    run: self.run.clone(),
                    service: names::EVAL_RESULTS,
                    detail: format!("{e:?}"),
                })
            }
        };
        let header = *sample.user_header();
        if header.protocol_version != PROTOCOL_VERSION {
            return Err(ProtocolError::VersionMismatch {
                ours: PROTOCOL_VERSION,
                theirs: header.protocol_version,
            });
        }
        let payload = sample.payload();
        let n = header.num_results as usize;
        if payload.len() < 3 * n {
            return Err(ProtocolError::BadEvalResult(format!(
                "{n} results announced, {} values sent",
                payload.len()
            )));
        }
        let mut episodes = Vec::with_capacity(n);
        for t in payload[..3 * n].chunks_exact(3) {
            let whole = |v: f32| v.is_finite() && v >= 0.0 && v.fract() == 0.0;
            if !whole(t[0]) || !whole(t[2]) || !t[1].is_finite() {
                return Err(ProtocolError::BadEvalResult(format!(
                    "episode ({}, {}, {}) is not (index, finite return, length)",
                    t[0], t[1], t[2]
                )));
            }
            episodes.push((t[0] as u32, t[1] as f64, t[2] as u32));
        }
        Ok(Some(EvalResults { header, episodes }))
    }
}
