//! The learner process of a distributed run: publishes the run spec and the weights,
//! waits for rollouts (event-driven, no busy polling), validates them, drops stale ones,
//! runs the update, evaluates, checkpoints and finally tells the actors to stop.
//!
//! [`run_learner`] is the driver; each of its steps is a method of [`Learner`] below, in
//! the order the driver calls them.

use crate::background_eval::{BackgroundEvaluator, EvalDone, EvalJob};
use crate::batch::{Batch, BatchBuilder, Segment};
use crate::behavior_check::RecentPolicies;
use crate::checkpoint;
use crate::config::PpoConfig;
use crate::refill::RefillClock;
use crate::remote_eval::RemoteEvaluator;
use crate::run_log::{RunLog, StopReason};
use crate::summary::Summary;
use crate::training::{
    checkpoint_due, confirm_episodes, eval_seed, give_up_below, maybe_checkpoint, start_run,
    train_on_batch, training_state, RunStart,
};
use crate::update::{default_update_threads, UpdateThreads};
use anyhow::Result;
use proxima_protocol::{
    open_node, shutdown, unix_ms_now, ControlPublisher, Node, Received, Rejection,
    RolloutReadyListener, RolloutSubscriber, RunSpec, RunSpecPublisher, ValidRollout,
    ValidationContext, ValueBounds, WeightsPublisher, PROTOCOL_VERSION,
};
use proxima_rollout::action_shape;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Options of the learner process beyond the hyperparameters.
#[derive(Debug, Clone)]
pub struct ServiceOptions {
    pub run: String,
    pub run_dir: PathBuf,
    pub num_actors: u32,
    pub quiet: bool,
    /// Continue from the run directory's last checkpoint.
    pub resume: bool,
    /// An environment only Python has (`python -m proxima_actor.describe`'s description):
    /// the run spec and validation bounds come from it, and an evaluator process plays the
    /// greedy evaluations.
    pub python_env: Option<crate::config::EnvDescription>,
}

/// How often the newest spec and weights are re-sent for actors that joined late.
const REPUBLISH_EVERY: Duration = Duration::from_millis(200);
/// At most one log line per rejection reason per this interval.
const REJECTION_LOG_EVERY: Duration = Duration::from_secs(2);
/// Say that the learner waits for actors after this long without a rollout.
const TELL_WAITING_AFTER: Duration = Duration::from_secs(3);

/// Rollouts per weights version each actor may publish: its share of a batch, times
/// (1 + max_policy_lag) so that in asynchronous mode actors keep collecting while the
/// learner trains; in synchronous mode exactly its share.
pub fn segments_per_version(cfg: &PpoConfig, num_actors: u32) -> u32 {
    let share = cfg.segments_per_batch().div_ceil(num_actors.max(1));
    share * (1 + cfg.max_policy_lag)
}

/// Runs the learner of a distributed run to its end: one update per turn of the loop.
pub fn run_learner(cfg: &PpoConfig, opts: &ServiceOptions) -> Result<Summary> {
    let mut learner = Learner::start(cfg, opts)?;
    let reason = loop {
        let (batch, policy_lag) = match learner.gather_batch()? {
            Gathered::Batch { batch, policy_lag } => (batch, policy_lag),
            Gathered::Stop(reason) => break reason,
        };
        learner.train_and_publish(&batch, policy_lag)?;
        if let Some(reason) = learner.collect_evaluation()? {
            break reason;
        }
        if let Some(reason) = learner.log.stop_reason() {
            break reason;
        }
        learner.checkpoint()?;
    };
    learner.finish(reason)
}

/// Who judges the snapshots: the in-process evaluation thread, or the evaluator process of an
/// environment only Python has. The same calls either way (waiting for a judgement is
/// [`Learner::wait_for_judgement`], which keeps the run's services alive meanwhile).
enum Evaluator {
    InThread(BackgroundEvaluator),
    Remote(Box<RemoteEvaluator>),
}

impl Evaluator {
    /// Starts judging `job` unless a judgement is under way.
    fn submit(&mut self, job: EvalJob) -> Result<bool> {
        Ok(match self {
            Evaluator::InThread(bg) => bg.submit(job),
            Evaluator::Remote(r) => r.submit(job)?,
        })
    }

    /// The finished judgement, if there is one (never blocks).
    fn try_result(&mut self) -> Result<Option<EvalDone>> {
        Ok(match self {
            Evaluator::InThread(bg) => bg.try_result(),
            Evaluator::Remote(r) => r.try_result()?,
        })
    }
}

/// What gathering a batch ended with.
enum Gathered {
    /// A full batch, and the mean policy lag of its rollouts.
    Batch { batch: Batch, policy_lag: f64 },
    /// The run must stop before this batch was full.
    Stop(StopReason),
}

/// Everything the learner process holds during a run. Field order is drop order: the
/// ports go before the node they belong to.
struct Learner<'a> {
    cfg: &'a PpoConfig,
    opts: &'a ServiceOptions,
    updater: crate::update::PpoUpdater,
    log: RunLog,
    spec_pub: RunSpecPublisher,
    weights: WeightsOut,
    control: ControlPublisher,
    rollouts: RolloutSubscriber,
    ready: RolloutReadyListener,
    /// What every rollout is checked against; `current_policy_version` follows `version`.
    ctx: ValidationContext,
    /// The newest published policy version.
    version: u64,
    /// Whether behavior log-probs can be replayed (not when acting with dropout).
    check_behavior: bool,
    /// Rollouts per batch.
    needed: usize,
    builder: BatchBuilder,
    device: tch::Device,
    obs_dim: usize,
    rejection_logged: HashMap<&'static str, Instant>,
    last_republish: Instant,
    last_rollout: Instant,
    told_waiting: bool,
    /// When to ask the actors for more rollouts of the current version (a short batch).
    refill: RefillClock,
    told_refill: bool,
    /// Asynchronous runs evaluate on a thread of their own; synchronous runs inline, so
    /// that where they stop does not depend on timing. A Python environment's evaluations
    /// are the evaluator process's, in either mode.
    background: Option<Evaluator>,
    evals_started: u64,
    /// The snapshot a background evaluation judged solved: the policy the run keeps.
    solved_snapshot: Option<EvalJob>,
    /// Held, never read: the node must outlive every port above.
    _node: Node,
}

impl<'a> Learner<'a> {
    /// Builds the network (or resumes it from the checkpoint), opens the run's services,
    /// publishes the run spec and weights version 0 (or the checkpoint's version).
    fn start(cfg: &'a PpoConfig, opts: &'a ServiceOptions) -> Result<Self> {
        let learner_start = unix_ms_now();
        let node = open_node(&opts.run, "learner")?;
        let RunStart {
            mut updater,
            log,
            obs_dim,
            device,
            resumed_version,
            env_spec,
        } = start_run(
            cfg,
            Some(&opts.run_dir),
            opts.resume,
            opts.quiet,
            opts.python_env.as_ref(),
        )?;
        let arch = updater.policy.arch().clone();
        let spec = RunSpec {
            protocol_version: PROTOCOL_VERSION,
            run_name: opts.run.clone(),
            env_id: cfg.env_id.clone(),
            obs_dim: obs_dim as u32,
            action: action_shape(arch.action),
            policy_json: serde_json::to_string(&arch)?,
            num_params: arch.num_params() as u64,
            num_actors: opts.num_actors,
            num_envs: cfg.num_envs,
            rollout_steps: cfg.rollout_steps,
            synchronous: cfg.synchronous,
            segments_per_version: segments_per_version(cfg, opts.num_actors),
            seed: cfg.seed,
            learner_pid: std::process::id(),
            learner_start_unix_ms: learner_start,
        };
        let layout = spec.layout()?;
        let (obs_low, obs_high) = match &env_spec.observation_space {
            proxima_envs::Space::Box { low, high } => (low.clone(), high.clone()),
            other => (
                vec![f32::NEG_INFINITY; other.dim()],
                vec![f32::INFINITY; other.dim()],
            ),
        };
        let ctx = ValidationContext {
            layout,
            action: action_shape(arch.action),
            num_actors: opts.num_actors,
            current_policy_version: 0,
            learner_start_unix_ms: learner_start,
            bounds: ValueBounds {
                obs_low,
                obs_high,
                reward_low: env_spec.reward_range.0 as f32,
                reward_high: env_spec.reward_range.1 as f32,
                max_episode_steps: env_spec.max_episode_steps,
            },
        };
        let background = if opts.python_env.is_some() {
            // The learner cannot step this environment: the evaluator process plays the
            // episodes, in synchronous runs too (the learner then waits for each judgement).
            Some(Evaluator::Remote(Box::new(RemoteEvaluator::new(
                &node,
                &opts.run,
                arch.num_params(),
                learner_start,
                cfg.eval_episodes as usize,
                give_up_below(cfg),
                cfg.reward_threshold,
                confirm_episodes(cfg),
                env_spec.max_episode_return,
            )?)))
        } else if cfg.synchronous {
            None
        } else {
            Some(Evaluator::InThread(
                BackgroundEvaluator::new(
                    &arch,
                    &cfg.env_id,
                    cfg.eval_episodes as usize,
                    give_up_below(cfg),
                    cfg.reward_threshold,
                    confirm_episodes(cfg),
                )
                .map_err(anyhow::Error::msg)?,
            ))
        };
        if let (UpdateThreads::Auto, Some(Evaluator::InThread(bg))) =
            (default_update_threads(), &background)
        {
            // The update's second thread and a judgement would share the second core: the
            // judgement, which decides when the run stops, gets it.
            updater.yield_second_core_while(bg.playing());
        }
        let needed = if cfg.synchronous {
            (segments_per_version(cfg, opts.num_actors) * opts.num_actors) as usize
        } else {
            cfg.segments_per_batch() as usize
        };
        let mut learner = Learner {
            cfg,
            opts,
            log,
            spec_pub: RunSpecPublisher::new(&node)?,
            weights: WeightsOut {
                publisher: WeightsPublisher::new(&node, arch.num_params(), learner_start)?,
                host_weights: vec![0f32; arch.num_params()],
                recent: RecentPolicies::new(&arch, cfg.max_policy_lag as usize),
            },
            control: ControlPublisher::new(&node, learner_start)?,
            rollouts: RolloutSubscriber::new(&node)?,
            ready: RolloutReadyListener::new(&node)?,
            ctx,
            version: resumed_version.unwrap_or(0),
            check_behavior: arch.dropout == 0.0,
            needed,
            builder: BatchBuilder::default(),
            device,
            obs_dim,
            rejection_logged: HashMap::new(),
            last_republish: Instant::now(),
            last_rollout: Instant::now(),
            told_waiting: false,
            refill: RefillClock::new(cfg.synchronous, Instant::now()),
            told_refill: false,
            background,
            evals_started: 0,
            solved_snapshot: None,
            updater,
            _node: node,
        };
        learner.spec_pub.publish(&spec)?;
        learner
            .weights
            .publish(&learner.updater.policy, learner.version)?;
        learner.ctx.current_policy_version = learner.version;
        Ok(learner)
    }

    /// Waits for rollouts (woken by the actors' events) until a batch is full: each one
    /// validated, checked against the policy that acted, dropped when stale.
    fn gather_batch(&mut self) -> Result<Gathered> {
        let mut lag_sum = 0u64;
        let start = Instant::now();
        self.refill.start_gather(start);
        while self.builder.segments() < self.needed {
            if shutdown::requested() {
                return Ok(Gathered::Stop(StopReason::Interrupted));
            }
            if let Some(reason) = self.collect_evaluation()? {
                return Ok(Gathered::Stop(reason));
            }
            if self.cfg.max_seconds > 0.0 && self.log.wall_seconds() >= self.cfg.max_seconds {
                return Ok(Gathered::Stop(StopReason::MaxSeconds));
            }
            self.ready.wait(Duration::from_millis(20))?;
            while self.builder.segments() < self.needed {
                let Some(received) = self.rollouts.receive(&self.ctx)? else {
                    break;
                };
                self.last_rollout = Instant::now();
                self.refill.rollout_arrived(self.last_rollout);
                self.told_waiting = false;
                match received {
                    Received::Rejected(r) => self.reject(r),
                    Received::Valid(v) => {
                        if let Some(lag) = self.accept(&v)? {
                            lag_sum += lag;
                        }
                    }
                }
            }
            self.keep_actors_informed()?;
            self.ask_for_more_when_short()?;
        }
        self.refill.end_gather();
        let segments = self.builder.segments();
        let batch =
            self.builder
                .finish(self.obs_dim, self.updater.policy.arch().action, self.device)?;
        self.log.timings.gather_seconds += start.elapsed().as_secs_f64();
        Ok(Gathered::Batch {
            batch,
            policy_lag: lag_sum as f64 / segments.max(1) as f64,
        })
    }

    /// Adds a valid rollout to the batch unless it is stale or its behavior log-probs are
    /// not its policy's; only a rollout that is trained on counts toward the step budget and
    /// the training returns. Returns its policy lag when it was added.
    fn accept(&mut self, v: &ValidRollout) -> Result<Option<u64>> {
        let h = *v.header();
        let sections = v.sections();
        let lag = self.version - h.policy_version;
        let acceptable = if self.cfg.synchronous {
            lag == 0
        } else {
            lag <= self.cfg.max_policy_lag as u64
        };
        if !acceptable {
            self.log.counters.stale_rollouts += 1;
            return Ok(None);
        }
        let layout = self.ctx.layout;
        let steps = layout.steps_envs() as usize;
        if self.check_behavior && lag > 0 {
            let d = layout.obs_dim() as usize;
            let matches = self.weights.recent.matches(
                h.policy_version,
                &sections.observations[..steps * d],
                sections.actions,
                sections.behavior_log_probs,
            );
            if matches == Some(false) {
                self.reject(Rejection::BehaviorMismatch);
                return Ok(None);
            }
        }
        let seg = Segment {
            layout,
            data: sections,
        };
        let check_here = self.check_behavior && lag == 0;
        let added = self.builder.push(
            &self.updater.policy,
            &seg,
            (h.actor_id, h.seq),
            self.cfg,
            check_here,
            self.updater.reward_scaler.as_mut(),
        )?;
        if !added {
            self.reject(Rejection::BehaviorMismatch);
            return Ok(None);
        }
        self.log.add_experience(
            steps as u64,
            sections.episode_returns.iter().map(|&r| r as f64),
        );
        Ok(Some(lag))
    }

    /// Counts a rejected rollout and logs it (at most one line per reason per interval).
    fn reject(&mut self, r: Rejection) {
        self.log.counters.rejections.record(r);
        let now = Instant::now();
        let due = self
            .rejection_logged
            .get(r.as_str())
            .is_none_or(|t| now.duration_since(*t) > REJECTION_LOG_EVERY);
        if due {
            self.rejection_logged.insert(r.as_str(), now);
            let who = self
                .rollouts
                .last_rejected_header()
                .map(|h| format!("claimed actor {} seq {}", h.actor_id, h.seq))
                .unwrap_or_default();
            let counts = &self.log.counters.rejections;
            eprintln!(
                "learner: rejected a rollout ({}; {who}); {} rejected so far: {counts}",
                r.as_str(),
                counts.total()
            );
        }
    }

    /// Re-sends the spec and weights for late joiners, and says when no actor sends.
    fn keep_actors_informed(&mut self) -> Result<()> {
        self.republish_to_newcomers()?;
        if !self.told_waiting
            && self.last_rollout.elapsed() > TELL_WAITING_AFTER
            && !self.opts.quiet
        {
            eprintln!(
                "learner: waiting for actors of run '{}' (start them with: actor --run {})",
                self.opts.run, self.opts.run
            );
            self.told_waiting = true;
        }
        Ok(())
    }

    /// The run spec and the newest weights for processes that came since the last time.
    fn republish_to_newcomers(&mut self) -> Result<()> {
        if self.last_republish.elapsed() >= REPUBLISH_EVERY {
            self.spec_pub.republish()?;
            self.weights.publisher.republish()?;
            self.last_republish = Instant::now();
        }
        Ok(())
    }

    /// A batch that stopped filling (an actor or a host gone, a rollout lost) gets a refill
    /// request: the actors that remain publish another share of the version they hold.
    fn ask_for_more_when_short(&mut self) -> Result<()> {
        if self.builder.segments() >= self.needed || !self.refill.refill_due(Instant::now()) {
            return Ok(());
        }
        self.control.send_refill(self.version)?;
        self.log.counters.refills += 1;
        if !self.told_refill && !self.opts.quiet {
            eprintln!(
                "learner: batch short ({} of {} rollouts) and none came for {} ms: asked the \
                 actors for more (an actor or host may be gone; training goes on with those \
                 that remain)",
                self.builder.segments(),
                self.needed,
                self.refill.wait().as_millis()
            );
            self.told_refill = true;
        }
        Ok(())
    }

    /// One update on `batch`, the new weights published as the next version, the metrics
    /// recorded, and (asynchronous runs) the new policy handed to the background evaluator
    /// when it is free.
    fn train_and_publish(&mut self, batch: &Batch, policy_lag: f64) -> Result<()> {
        self.version += 1;
        let (version, weights) = (self.version, &mut self.weights);
        // The new weights go out before a synchronous run's inline evaluation: the actors
        // collect the next batch meanwhile.
        let metrics = train_on_batch(
            self.cfg,
            &mut self.updater,
            &mut self.log,
            batch,
            |u| weights.publish(&u.policy, version),
            self.background.is_none(),
        )?;
        self.ctx.current_policy_version = self.version;
        let update = self.log.updates + 1;
        let due = self.background.is_some() && update % self.cfg.eval_interval as u64 == 0;
        if due {
            // The previous snapshot's judgement first: training stays at most one update
            // ahead of it, so a run stops within one update of the snapshot that solved it,
            // and every due snapshot is judged.
            if let Some(done) = self.wait_for_judgement()? {
                self.record_judgement(done)?;
            }
        }
        let hand_over = due && self.solved_snapshot.is_none();
        if hand_over {
            // Its row waits for the result, so metrics.csv records it against this update.
            self.log.await_eval(update);
        }
        self.log.add_update(metrics, policy_lag)?;
        if let (true, Some(bg)) = (hand_over, &mut self.background) {
            bg.submit(EvalJob {
                update,
                env_steps: self.log.env_steps,
                weights: self.weights.host_weights.clone(),
                seed: eval_seed(self.cfg.seed, self.evals_started),
            })?;
        }
        if hand_over && self.background.is_some() {
            self.evals_started += 1;
            if self.cfg.synchronous {
                // A synchronous run on a Python environment: judged before the next batch,
                // so where it stops does not depend on timing.
                if let Some(done) = self.wait_for_judgement()? {
                    self.record_judgement(done)?;
                }
            }
        }
        Ok(())
    }

    /// Waits for the judgement under way (`None`: none, or a stop was requested). An
    /// evaluator process is waited for while the run spec and weights keep being republished:
    /// iceoryx2 hands a service's history to a subscriber that came late only on the
    /// publisher's next send or `update_connections`, so an evaluator (or actor) that starts
    /// during the wait would otherwise never get its spec, and the judgement never come.
    fn wait_for_judgement(&mut self) -> Result<Option<EvalDone>> {
        let start = Instant::now();
        let (spec, weights) = (&mut self.spec_pub, &mut self.weights.publisher);
        let done = match self.background.as_mut() {
            None => None,
            Some(Evaluator::InThread(bg)) => bg.wait_result(),
            Some(Evaluator::Remote(r)) => r.wait_result(|| {
                spec.republish()?;
                weights.republish()
            })?,
        };
        self.log.timings.judgement_wait_seconds += start.elapsed().as_secs_f64();
        Ok(done)
    }

    /// Records a finished background evaluation, if one is ready, against the update it
    /// judged; `Solved` once one judged its snapshot solved (synchronous runs decide inline,
    /// in the update).
    fn collect_evaluation(&mut self) -> Result<Option<StopReason>> {
        if self.solved_snapshot.is_none() {
            if let Some(done) = self
                .background
                .as_mut()
                .map(|bg| bg.try_result())
                .transpose()?
                .flatten()
            {
                self.record_judgement(done)?;
            }
        }
        Ok(self.solved_snapshot.is_some().then_some(StopReason::Solved))
    }

    /// Records one background evaluation; keeps its snapshot when it judged it solved.
    fn record_judgement(&mut self, done: EvalDone) -> Result<()> {
        let result = done
            .result
            .map_err(|e| anyhow::anyhow!("evaluation failed: {e}"))?;
        let solved = result.solved(self.cfg.reward_threshold);
        self.log.add_eval(done.job.update, result)?;
        if solved {
            self.solved_snapshot = Some(done.job);
        }
        Ok(())
    }

    /// Writes a checkpoint when one is due. A checkpoint covers `metrics.csv` up to its
    /// update, so the judgement that holds back the latest rows comes first: a learner
    /// killed after the checkpoint would otherwise resume past rows never written (a gap).
    fn checkpoint(&mut self) -> Result<()> {
        if checkpoint_due(self.cfg, &self.log) && self.log.awaits_eval() {
            if let Some(done) = self.wait_for_judgement()? {
                self.record_judgement(done)?;
            }
        }
        maybe_checkpoint(self.cfg, Some(&self.opts.run_dir), &self.updater, &self.log)
    }

    /// Ends the run: tells the actors to stop, keeps the policy that was judged solved,
    /// prints the final lines, writes the checkpoint, `summary.json` and the plots, and
    /// waits (bounded) for the actors to leave.
    fn finish(mut self, reason: StopReason) -> Result<Summary> {
        // Tell the actors first, so they stop stepping while the checkpoint is written.
        self.control.send_stop(0)?;
        drop(self.background.take());
        self.log.close_files()?;
        if let Some(job) = &self.solved_snapshot {
            // Keep the policy that was judged solved, not the one trained since.
            self.updater.policy.load_flat(&job.weights)?;
            self.log.solved_at = Some((job.update, job.env_steps));
        }
        let (cfg, opts) = (self.cfg, self.opts);
        if !opts.quiet {
            self.log.finish_bar();
            println!("{}", self.log.final_line(&reason));
            let c = &self.log.counters;
            if c.rejections.total() > 0 || c.stale_rollouts > 0 {
                println!(
                    "learner: {} rollouts rejected ({}), {} dropped as stale",
                    c.rejections.total(),
                    c.rejections,
                    c.stale_rollouts
                );
            }
            if c.skipped_gradient_steps > 0 {
                println!(
                    "learner: {} gradient steps skipped (their gradient was not finite)",
                    c.skipped_gradient_steps
                );
            }
        }
        // metrics.csv is complete: draw the plots beside the checkpoint and summary writes.
        let plots = {
            let (run_dir, threshold) = (opts.run_dir.clone(), cfg.reward_threshold);
            std::thread::spawn(move || crate::plots::write_plots_or_say_why(&run_dir, threshold))
        };
        let saved = checkpoint::save(
            &opts.run_dir,
            &cfg.env_id,
            &self.updater.policy,
            &self.updater.adam,
            &training_state(cfg, &self.updater, &self.log),
        );
        self.log.timings.batch_seconds = self.builder.seconds;
        let summary = Summary::from_log(&self.log, &reason);
        let written = (|| -> Result<()> {
            saved?;
            summary.write(&opts.run_dir)?;
            Ok(())
        })();
        // Joined before any error returns, so no plot is left half written.
        if plots.join().is_err() {
            eprintln!("learner: could not write the plots: the plotting thread panicked");
        }
        written?;
        // Keep the control message available until the actors have left (bounded).
        self.control
            .wait_for_subscribers_to_leave(Duration::from_millis(1500));
        Ok(summary)
    }
}

/// Where new weights go: the weights service, and the host copies the behavior check of
/// lagged rollouts replays.
struct WeightsOut {
    publisher: WeightsPublisher,
    /// `[num_params]` the newest published weights, in layout order.
    host_weights: Vec<f32>,
    recent: RecentPolicies,
}

impl WeightsOut {
    /// Sends `policy`'s weights as `version`.
    fn publish(&mut self, policy: &crate::network::Policy, version: u64) -> Result<()> {
        policy.pack_into(&mut self.host_weights)?;
        self.publisher.publish(version, &self.host_weights)?;
        self.recent.publish(version, &self.host_weights)?;
        Ok(())
    }
}
