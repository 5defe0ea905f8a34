//! Evaluation by an evaluator process, for an environment only Python can step: the same
//! seam as [`crate::background_eval`] (hand over a snapshot, collect its judgement), the
//! episodes played by `python -m proxima_actor --evaluator` over the run's evaluation
//! services ([`proxima_protocol::EvalRequestPublisher`] /
//! [`proxima_protocol::EvalResultSubscriber`]).
//!
//! The solved rule is [`evaluate_solved`](crate::evaluate::evaluate_solved)'s: `episodes`
//! fresh greedy episodes (episode `k` seeded `seed + k`, the seeds the learner's own
//! evaluations use), stopped early once the threshold is out of reach (only where the
//! environment bounds an episode's return), and when they reach the threshold a confirmation
//! over `confirm` further episodes (seeds `seed ^ 2^62 + k`) that must reach it too. Results
//! are kept by episode index, so the episodes a restarted evaluator plays again count once.

use crate::background_eval::{EvalDone, EvalJob};
use crate::evaluate::EvalResult;
use proxima_protocol::{
    shutdown, EvalRequestPublisher, EvalResultSubscriber, Node, ProtocolError, RolloutReadyListener,
};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// A judgement fails when no result came for this long (no evaluator, or a stuck one).
pub const EVALUATOR_SILENCE: Duration = Duration::from_secs(120);

/// The learner's side of the evaluator process.
pub struct RemoteEvaluator {
    run: String,
    learner_start_unix_ms: u64,
    requests: EvalRequestPublisher,
    results: EvalResultSubscriber,
    /// The evaluator notifies rollout_ready after each result (the learner's own wait wakes on
    /// it too); this listener is for [`Self::wait_result`].
    ready: RolloutReadyListener,
    episodes: usize,
    give_up_below: Option<f64>,
    threshold: f64,
    confirm: usize,
    max_episode_return: f64,
    current: Option<Pending>,
}

/// The evaluation being played.
struct Pending {
    job: EvalJob,
    request_id: u64,
    /// Episodes of this request.
    n: usize,
    /// Stop below this once it cannot be reached.
    give_up_below: Option<f64>,
    /// Return of each episode reported so far, by index.
    returns: BTreeMap<u32, f64>,
    /// The first evaluation's result while its confirmation is played.
    main: Option<EvalResult>,
    last_progress: Instant,
}

impl RemoteEvaluator {
    /// Opens the evaluation services on `node`: `episodes` per evaluation, stopping early
    /// below `give_up_below` when `max_episode_return` is finite, `confirm` more when they
    /// reach `threshold`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        node: &Node,
        run: &str,
        num_params: usize,
        learner_start_unix_ms: u64,
        episodes: usize,
        give_up_below: Option<f64>,
        threshold: f64,
        confirm: usize,
        max_episode_return: f64,
    ) -> Result<Self, ProtocolError> {
        Ok(Self {
            run: run.to_string(),
            learner_start_unix_ms,
            requests: EvalRequestPublisher::new(node, num_params, learner_start_unix_ms)?,
            results: EvalResultSubscriber::new(node)?,
            ready: RolloutReadyListener::new(node)?,
            episodes,
            give_up_below,
            threshold,
            confirm,
            max_episode_return,
            current: None,
        })
    }

    /// Whether an evaluation is under way.
    pub fn is_busy(&self) -> bool {
        self.current.is_some()
    }

    /// Requests the evaluation of `job` unless one is under way (then returns false).
    pub fn submit(&mut self, job: EvalJob) -> Result<bool, ProtocolError> {
        if self.current.is_some() {
            return Ok(false);
        }
        let request_id =
            self.requests
                .request(job.update, &job.weights, job.seed, self.episodes as u32)?;
        self.current = Some(Pending {
            job,
            request_id,
            n: self.episodes,
            give_up_below: self.give_up_below,
            returns: BTreeMap::new(),
            main: None,
            last_progress: Instant::now(),
        });
        Ok(true)
    }

    /// The finished evaluation, if it is finished (never blocks).
    pub fn try_result(&mut self) -> Result<Option<EvalDone>, ProtocolError> {
        if self.current.is_some() {
            // An evaluator that (re)started after the request gets it now.
            self.requests.republish()?;
        }
        self.take_results()?;
        self.judge()
    }

    /// Waits for the evaluation under way and returns it (`None` when none is under way, or
    /// when a stop was requested meanwhile). `meanwhile` runs between waits: the learner
    /// re-sends its run spec and weights there, so that an evaluator (or actor) that
    /// restarts during a long wait can join.
    pub fn wait_result(
        &mut self,
        mut meanwhile: impl FnMut() -> Result<(), ProtocolError>,
    ) -> Result<Option<EvalDone>, ProtocolError> {
        while self.current.is_some() {
            if let Some(done) = self.try_result()? {
                return Ok(Some(done));
            }
            if shutdown::requested() {
                return Ok(None);
            }
            meanwhile()?;
            self.ready.wait(Duration::from_millis(50))?;
        }
        Ok(None)
    }

    /// Files the episodes that arrived for the request under way (others: an earlier
    /// request's, or another learner incarnation's, are dropped).
    fn take_results(&mut self) -> Result<(), ProtocolError> {
        while let Some(r) = self.results.receive()? {
            let Some(p) = self.current.as_mut() else {
                continue;
            };
            let h = r.header;
            if h.request_id != p.request_id || h.learner_start_unix_ms != self.learner_start_unix_ms
            {
                continue;
            }
            for (k, ret, _len) in r.episodes {
                if (k as usize) < p.n && p.returns.insert(k, ret).is_none() {
                    p.last_progress = Instant::now();
                }
            }
        }
        Ok(())
    }

    /// Decides on the request under way: complete, out of reach, or silent too long; starts
    /// the confirmation when the first evaluation passed.
    fn judge(&mut self) -> Result<Option<EvalDone>, ProtocolError> {
        let Some(p) = self.current.as_mut() else {
            return Ok(None);
        };
        let finished: Vec<f64> = p.returns.values().copied().collect();
        let remaining = p.n - finished.len();
        let sum: f64 = finished.iter().sum();
        let out_of_reach = remaining > 0
            && p.give_up_below.is_some_and(|t| {
                (sum + remaining as f64 * self.max_episode_return) / (p.n as f64) < t
            });
        if remaining > 0 && !out_of_reach {
            if p.last_progress.elapsed() > EVALUATOR_SILENCE {
                let p = self.current.take().expect("checked above");
                let why = format!(
                    "no evaluator answered for {} s ({} of {} episodes reported; one serves \
                     run '{}' with: python -m proxima_actor --run {} --evaluator)",
                    EVALUATOR_SILENCE.as_secs(),
                    p.returns.len(),
                    p.n,
                    self.run,
                    self.run
                );
                return Ok(Some(EvalDone {
                    job: p.job,
                    result: Err(why),
                }));
            }
            return Ok(None);
        }
        if out_of_reach {
            // Tell the evaluator to stop playing: a request of no episodes.
            let job = &p.job;
            let (update, seed) = (job.update, job.seed);
            let weights = job.weights.clone();
            self.requests.request(update, &weights, seed, 0)?;
        }
        let p = self.current.as_mut().expect("checked above");
        let result = EvalResult::from_returns(finished, !out_of_reach);
        match p.main.take() {
            None if self.confirm > 0 && result.solved(self.threshold) => {
                // Seeds far from the first evaluation's, as evaluate_solved's.
                let seed = p.job.seed ^ (1 << 62);
                p.request_id = self.requests.request(
                    p.job.update,
                    &p.job.weights,
                    seed,
                    self.confirm as u32,
                )?;
                p.n = self.confirm;
                p.give_up_below = Some(self.threshold);
                p.returns.clear();
                p.main = Some(result);
                p.last_progress = Instant::now();
                Ok(None)
            }
            None => {
                let p = self.current.take().expect("checked above");
                Ok(Some(EvalDone {
                    job: p.job,
                    result: Ok(result),
                }))
            }
            Some(mut main) => {
                main.confirm_mean = Some(if result.complete {
                    result.mean
                } else {
                    f64::NAN
                });
                let p = self.current.take().expect("checked above");
                Ok(Some(EvalDone {
                    job: p.job,
                    result: Ok(main),
                }))
            }
        }
    }
}
