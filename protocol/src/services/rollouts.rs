//! Rollouts, zero-copy both ways: [`RolloutPublisher`] / [`RolloutLoan`] (actors) and
//! [`RolloutSubscriber`] / [`ValidRollout`] (learner).

use std::time::Duration;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo, ReceiveError};
use iceoryx2::prelude::{ipc, AllocationStrategy, BackpressureStrategy, PortFactory};
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;

use super::{
    names, open_rollout_ready_service, open_rollouts_service, port_err, settings, EventService,
    RolloutsService,
};
use crate::error::ProtocolError;
use crate::layout::{RolloutLayout, RolloutSections, RolloutSectionsMut};
use crate::validate::{validate_rollout, Rejection, ValidationContext};
use crate::wire::RolloutHeader;
use crate::{Node, PROTOCOL_VERSION};

/// Publishes rollouts of one fixed [`RolloutLayout`] and notifies rollout_ready after each.
///
/// When the learner's queue for this actor is full ([`settings::ROLLOUT_BUFFER`] rollouts),
/// the rollout is dropped for it: [`RolloutLoan::send`] then returns fewer subscribers than
/// [`RolloutPublisher::connected_subscribers`] (0 with only the learner), so the actor can
/// count drops. By default a send never waits; [`RolloutPublisher::with_send_timeout`] makes
/// it wait a bounded time for room first.
pub struct RolloutPublisher {
    run: String,
    layout: RolloutLayout,
    publisher: Publisher<ipc::Service, [f32], RolloutHeader>,
    service: RolloutsService,
    notifier: Notifier<ipc::Service>,
    _ready: EventService,
}

/// One loaned rollout sample in shared memory, written in place and then sent.
///
/// Sections start as a sentinel: NaN everywhere except `final_observations` and the episode
/// sections (0.0), so that a section the actor forgets to write makes the rollout fail
/// validation as [`Rejection::NonFinite`] instead of passing stale data from an earlier
/// rollout. The header starts with `protocol_version`, the layout and `num_episodes` filled in;
/// the actor sets `actor_id`, `seq`, `policy_version` and `learner_start_unix_ms`. Dropping a
/// loan without sending returns the memory.
pub struct RolloutLoan<'a> {
    sample: SampleMut<ipc::Service, [f32], RolloutHeader>,
    layout: RolloutLayout,
    publisher: &'a RolloutPublisher,
}

impl RolloutPublisher {
    /// Opens the rollouts and rollout_ready services and creates a publisher with room for one
    /// rollout of `layout` (`layout.payload_len()` f32, static allocation) that drops a rollout
    /// for a subscriber whose queue is full.
    pub fn new(node: &Node, layout: RolloutLayout) -> Result<Self, ProtocolError> {
        Self::with_send_timeout(node, layout, Duration::ZERO)
    }

    /// Like [`Self::new`], but a send to a subscriber with a full queue retries for up to
    /// `timeout` before it drops the rollout for that subscriber (`Duration::ZERO`: drop at
    /// once). The wait is per full subscriber per send; it never blocks forever.
    pub fn with_send_timeout(
        node: &Node,
        layout: RolloutLayout,
        timeout: Duration,
    ) -> Result<Self, ProtocolError> {
        let service = open_rollouts_service(node)?;
        let builder = service
            .publisher_builder()
            .initial_max_slice_len(layout.payload_len())
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData);
        let builder = if timeout.is_zero() {
            builder
        } else {
            builder.set_backpressure_handler(move |info: &BackpressureInfo| {
                if info.elapsed_time < timeout {
                    BackpressureAction::Retry
                } else {
                    BackpressureAction::DiscardData
                }
            })
        };
        let publisher = builder
            .create()
            .map_err(|e| port_err(node, names::ROLLOUTS, "publisher", e))?;
        let ready = open_rollout_ready_service(node)?;
        let notifier = ready
            .notifier_builder()
            .create()
            .map_err(|e| port_err(node, names::ROLLOUT_READY, "notifier", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            layout,
            publisher,
            service,
            notifier,
            _ready: ready,
        })
    }

    /// The layout every rollout of this publisher has.
    pub fn layout(&self) -> RolloutLayout {
        self.layout
    }

    /// Subscribers (learner, tools) of the rollouts service right now.
    pub fn connected_subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Loans shared memory for one rollout whose episode count is set later with
    /// [`RolloutLoan::set_episodes`] (it starts at 0). At most one loan at a time.
    pub fn loan_full(&mut self) -> Result<RolloutLoan<'_>, ProtocolError> {
        self.loan(0)
    }

    /// Loans shared memory for one rollout with `num_episodes` finished episodes
    /// (`0..=T*E`, else [`ProtocolError::TooManyEpisodes`]); the episode sections of
    /// [`RolloutLoan::sections_mut`] then have that length. At most one loan at a time.
    pub fn loan(&mut self, num_episodes: u32) -> Result<RolloutLoan<'_>, ProtocolError> {
        let layout = self.layout;
        if num_episodes > layout.max_episodes() {
            return Err(ProtocolError::TooManyEpisodes {
                requested: num_episodes,
                max: layout.max_episodes(),
            });
        }
        let zero_from = layout.final_observations().start;
        let uninit = self
            .publisher
            .loan_slice_uninit(layout.payload_len())
            .map_err(|e| ProtocolError::Loan {
                run: self.run.clone(),
                service: names::ROLLOUTS,
                detail: format!("{e:?}"),
            })?;
        // final_observations and both episode sections are the tail of the payload.
        let mut sample = uninit.write_from_fn(|i| if i >= zero_from { 0.0 } else { f32::NAN });
        *sample.user_header_mut() = RolloutHeader {
            protocol_version: PROTOCOL_VERSION,
            num_steps: layout.num_steps(),
            num_envs: layout.num_envs(),
            obs_dim: layout.obs_dim(),
            action_dim: layout.action_dim(),
            num_episodes,
            ..RolloutHeader::default()
        };
        Ok(RolloutLoan {
            sample,
            layout,
            publisher: self,
        })
    }
}

impl RolloutLoan<'_> {
    /// The header as it will be sent.
    pub fn header(&self) -> &RolloutHeader {
        self.sample.user_header()
    }

    /// The header, to set `actor_id`, `seq`, `policy_version`, `learner_start_unix_ms`.
    pub fn header_mut(&mut self) -> &mut RolloutHeader {
        self.sample.user_header_mut()
    }

    /// Number of finished episodes in the header (the length of the episode sections).
    pub fn num_episodes(&self) -> u32 {
        self.sample.user_header().num_episodes
    }

    /// Mutable views of every section, directly in shared memory (episode sections of length
    /// [`Self::num_episodes`]).
    pub fn sections_mut(&mut self) -> RolloutSectionsMut<'_> {
        let layout = self.layout;
        let n = self.num_episodes().min(layout.max_episodes());
        let payload = self.sample.payload_mut();
        match layout.split_mut(payload, n) {
            Some(s) => s,
            // Unreachable: the loan has exactly layout.payload_len() elements and n is bounded.
            None => RolloutSectionsMut::default(),
        }
    }

    /// Read-only views of every section.
    pub fn sections(&self) -> RolloutSections<'_> {
        let n = self.num_episodes().min(self.layout.max_episodes());
        split_or_empty(&self.layout, self.sample.payload(), n)
    }

    /// Writes the finished episodes as `(return, length)` pairs into the episode sections,
    /// zeroes the rest of their capacity, and sets `num_episodes` in the header. Returns the
    /// count. More than T·E episodes give [`ProtocolError::TooManyEpisodes`] (header unchanged).
    pub fn set_episodes<I>(&mut self, episodes: I) -> Result<u32, ProtocolError>
    where
        I: IntoIterator<Item = (f32, f32)>,
    {
        let layout = self.layout;
        let max = layout.max_episodes();
        let returns = layout.episode_returns();
        let lengths = layout.episode_lengths();
        let payload = self.sample.payload_mut();
        let mut n: u32 = 0;
        for (ret, len) in episodes {
            if n == max {
                return Err(ProtocolError::TooManyEpisodes {
                    requested: max.saturating_add(1),
                    max,
                });
            }
            let i = n as usize;
            if let Some(r) = payload.get_mut(returns.start + i) {
                *r = ret;
            }
            if let Some(l) = payload.get_mut(lengths.start + i) {
                *l = len;
            }
            n += 1;
        }
        let tail = n as usize;
        if let Some(rest) = payload.get_mut(returns.start + tail..returns.end) {
            rest.fill(0.0);
        }
        if let Some(rest) = payload.get_mut(lengths.start + tail..lengths.end) {
            rest.fill(0.0);
        }
        self.sample.user_header_mut().num_episodes = n;
        Ok(n)
    }

    /// Sends the rollout, then notifies rollout_ready. Returns how many subscribers received
    /// it: less than [`RolloutPublisher::connected_subscribers`] means it was dropped for a
    /// subscriber with a full queue (or none was connected).
    pub fn send(self) -> Result<usize, ProtocolError> {
        let publisher = self.publisher;
        let n = self.sample.send().map_err(|e| ProtocolError::Send {
            run: publisher.run.clone(),
            service: names::ROLLOUTS,
            detail: format!("{e:?}"),
        })?;
        publisher
            .notifier
            .notify()
            .map_err(|e| ProtocolError::Event {
                run: publisher.run.clone(),
                service: names::ROLLOUT_READY,
                detail: format!("notify: {e:?}"),
            })?;
        Ok(n)
    }
}

fn split_or_empty<'a>(layout: &RolloutLayout, payload: &'a [f32], n: u32) -> RolloutSections<'a> {
    layout.split(payload, n).unwrap_or_default()
}

/// A received rollout that passed [`validate_rollout`]. It holds the iceoryx2 sample: the
/// sections are views into shared memory, no copy. While it lives it occupies one of the
/// [`settings::ROLLOUT_MAX_BORROWED`] slots of its actor's connection; drop it once its data is
/// used (or copied), otherwise [`RolloutSubscriber::receive`] skips that actor and finally
/// fails with [`ProtocolError::BorrowLimit`].
pub struct ValidRollout {
    sample: Sample<ipc::Service, [f32], RolloutHeader>,
    layout: RolloutLayout,
}

impl ValidRollout {
    /// The validated header.
    pub fn header(&self) -> &RolloutHeader {
        self.sample.user_header()
    }

    /// The layout it was validated against.
    pub fn layout(&self) -> RolloutLayout {
        self.layout
    }

    /// Views of every section in shared memory.
    pub fn sections(&self) -> RolloutSections<'_> {
        split_or_empty(
            &self.layout,
            self.sample.payload(),
            self.sample.user_header().num_episodes,
        )
    }

    /// The whole payload (`layout.payload_len()` f32).
    pub fn payload(&self) -> &[f32] {
        self.sample.payload()
    }
}

impl std::fmt::Debug for ValidRollout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ValidRollout")
            .field("header", self.header())
            .field("layout", &self.layout)
            .finish()
    }
}

/// What [`RolloutSubscriber::receive`] got.
#[derive(Debug)]
pub enum Received {
    /// A rollout that passed validation (zero-copy view).
    Valid(ValidRollout),
    /// A rollout that failed validation; it has been released. Its header is available from
    /// [`RolloutSubscriber::last_rejected_header`].
    Rejected(Rejection),
}

/// Receives rollouts from every actor (learner side).
pub struct RolloutSubscriber {
    run: String,
    subscriber: Subscriber<ipc::Service, [f32], RolloutHeader>,
    _service: RolloutsService,
    last_rejected: Option<RolloutHeader>,
}

impl RolloutSubscriber {
    /// Opens the rollouts service and creates a subscriber with a queue of
    /// [`settings::ROLLOUT_BUFFER`] rollouts per actor.
    pub fn new(node: &Node) -> Result<Self, ProtocolError> {
        let service = open_rollouts_service(node)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(settings::ROLLOUT_BUFFER)
            .create()
            .map_err(|e| port_err(node, names::ROLLOUTS, "subscriber", e))?;
        Ok(Self {
            run: crate::run::run_name_of(node),
            subscriber,
            _service: service,
            last_rejected: None,
        })
    }

    /// Takes the next pending rollout, if any, and validates it against `ctx`. Never blocks;
    /// wait on [`crate::RolloutReadyListener`] between calls.
    pub fn receive(&mut self, ctx: &ValidationContext) -> Result<Option<Received>, ProtocolError> {
        match self.subscriber.receive() {
            Ok(None) => Ok(None),
            Ok(Some(sample)) => match validate_rollout(sample.user_header(), sample.payload(), ctx)
            {
                Ok(()) => Ok(Some(Received::Valid(ValidRollout {
                    sample,
                    layout: ctx.layout,
                }))),
                Err(r) => {
                    self.last_rejected = Some(*sample.user_header());
                    Ok(Some(Received::Rejected(r)))
                }
            },
            Err(ReceiveError::ExceedsMaxBorrows) => Err(ProtocolError::BorrowLimit {
                run: self.run.clone(),
                service: names::ROLLOUTS,
                limit: settings::ROLLOUT_MAX_BORROWED,
            }),
            Err(e) => Err(ProtocolError::Receive {
                run: self.run.clone(),
                service: names::ROLLOUTS,
                detail: format!("{e:?}"),
            }),
        }
    }

    /// Header of the most recently rejected rollout (for logging actor id and sequence).
    pub fn last_rejected_header(&self) -> Option<RolloutHeader> {
        self.last_rejected
    }
}
