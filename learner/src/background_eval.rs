//! Evaluation on a thread of its own, so that training never waits for it.
//!
//! In an asynchronous run the learner hands a snapshot of the weights to this thread after
//! an update and goes on training the next; the thread plays the greedy episodes with the
//! plain-Rust evaluator ([`HostPolicy`]) and sends the result back. At most one evaluation
//! runs at a time, and the learner waits for it before it hands over the next snapshot
//! ([`BackgroundEvaluator::wait_result`]): every snapshot is judged, as in a synchronous
//! run, and training is never more than one update ahead of the judgement. When a result
//! says "solved", the learner stops and keeps the evaluated snapshot, so the saved policy
//! is exactly the one that was judged.
//!
//! Synchronous and in-process runs evaluate inline instead, so that their stopping point
//! does not depend on timing.

use crate::evaluate::{evaluate_solved_split, EvalResult};
use crossbeam::channel::{bounded, Receiver, Sender};
use proxima_policy::{HostPolicy, PolicyArch};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// What to evaluate: a weights snapshot and the counters it was taken at.
#[derive(Debug, Clone)]
pub struct EvalJob {
    /// Updates done when the snapshot was taken.
    pub update: u64,
    pub env_steps: u64,
    /// `[num_params]` in layout order.
    pub weights: Vec<f32>,
    /// Seed of the first evaluation episode.
    pub seed: u64,
}

/// A finished evaluation.
#[derive(Debug)]
pub struct EvalDone {
    pub job: EvalJob,
    pub result: Result<EvalResult, String>,
}

/// Threads that play a confirmation (the first evaluation is this thread's alone). The
/// learner waits for a confirmation with nothing else to do, and the actors wait for the
/// next weights, so on the 2-core machine a second thread has a core to itself: the last
/// judgement of a run, which decides when it stops, takes about half as long.
const EVAL_THREADS: usize = 2;

pub struct BackgroundEvaluator {
    jobs: Option<Sender<EvalJob>>,
    results: Receiver<EvalDone>,
    busy: bool,
    /// Set from a job's hand-over until its episodes are played (not until the learner
    /// collects the result, as `busy`): whether this thread is using a core right now.
    playing: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl BackgroundEvaluator {
    /// Starts the thread: `episodes` greedy episodes of `env_id` per job, stopping early
    /// below `give_up_below`, and `confirm` more when they reach `threshold` (see
    /// [`evaluate_solved`]).
    pub fn new(
        arch: &PolicyArch,
        env_id: &str,
        episodes: usize,
        give_up_below: Option<f64>,
        threshold: f64,
        confirm: usize,
    ) -> Result<Self, String> {
        // Copies of the policy for the confirmation's threads (see EVAL_THREADS).
        let mut policies = vec![HostPolicy::new(arch).map_err(|e| e.to_string())?; EVAL_THREADS];
        let (job_tx, job_rx) = bounded::<EvalJob>(1);
        let (done_tx, done_rx) = bounded::<EvalDone>(1);
        let env_id = env_id.to_string();
        let playing = Arc::new(AtomicBool::new(false));
        let played = playing.clone();
        let handle = std::thread::Builder::new()
            .name("evaluator".into())
            .spawn(move || {
                for job in job_rx {
                    let result = policies
                        .iter_mut()
                        .try_for_each(|p| p.load_flat(&job.weights))
                        .map_err(|e| e.to_string())
                        .and_then(|_| {
                            evaluate_solved_split(
                                &mut policies,
                                &env_id,
                                episodes,
                                job.seed,
                                give_up_below,
                                threshold,
                                confirm,
                            )
                        });
                    played.store(false, Ordering::Release);
                    if done_tx.send(EvalDone { job, result }).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| format!("cannot start the evaluation thread: {e}"))?;
        Ok(Self {
            jobs: Some(job_tx),
            results: done_rx,
            busy: false,
            playing,
            handle: Some(handle),
        })
    }

    /// Set while the thread plays a job's episodes: what the learner's update yields the
    /// second core to ([`crate::update::PpoUpdater::yield_second_core_while`]).
    pub fn playing(&self) -> Arc<AtomicBool> {
        self.playing.clone()
    }

    /// Whether an evaluation is running.
    pub fn is_busy(&self) -> bool {
        self.busy
    }

    /// Starts evaluating `job` unless an evaluation is running (then returns false).
    pub fn submit(&mut self, job: EvalJob) -> bool {
        if self.busy {
            return false;
        }
        self.playing.store(true, Ordering::Release);
        match self.jobs.as_ref().map(|tx| tx.send(job)) {
            Some(Ok(())) => {
                self.busy = true;
                true
            }
            _ => {
                self.playing.store(false, Ordering::Release);
                false
            }
        }
    }

    /// Waits for the running evaluation and returns it (`None` when none runs).
    pub fn wait_result(&mut self) -> Option<EvalDone> {
        if !self.busy {
            return None;
        }
        let done = self.results.recv().ok()?;
        self.busy = false;
        Some(done)
    }

    /// The finished evaluation, if one is ready (never blocks).
    pub fn try_result(&mut self) -> Option<EvalDone> {
        let done = self.results.try_recv().ok()?;
        self.busy = false;
        Some(done)
    }
}

impl Drop for BackgroundEvaluator {
    fn drop(&mut self) {
        // Closing the job channel ends the thread after its current evaluation; do not
        // wait for it (a last evaluation is of no use once the run is over).
        self.jobs = None;
        while self.results.try_recv().is_ok() {}
        if let Some(h) = self.handle.take() {
            if h.is_finished() {
                let _ = h.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proxima_policy::{Activation, InitScheme};

    #[test]
    fn evaluates_a_snapshot_off_the_calling_thread() {
        let _rng = crate::test_rng::exclusive();
        let arch = PolicyArch {
            obs_dim: 4,
            action: proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
            hidden: 8,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let mut ev = BackgroundEvaluator::new(&arch, "CartPole-v1", 10, None, 475.0, 0).unwrap();
        let job = EvalJob {
            update: 3,
            env_steps: 300,
            weights: vec![0.0; arch.num_params()],
            seed: 1,
        };
        let playing = ev.playing();
        assert!(ev.submit(job.clone()));
        assert!(ev.is_busy());
        assert!(!ev.submit(job), "a second job while busy is refused");
        let done = loop {
            if let Some(d) = ev.try_result() {
                break d;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        assert!(!ev.is_busy());
        assert!(
            !playing.load(Ordering::Acquire),
            "done playing once the result is out"
        );
        assert_eq!(done.job.update, 3);
        let r = done.result.unwrap();
        // Zero weights: equal logits, greedy action 0 always; CartPole falls in ~10 steps.
        assert!(
            r.complete && r.returns.len() == 10 && r.mean < 20.0,
            "{r:?}"
        );
    }
}
