//! The learner process of a distributed run: publishes the run spec and the weights,
//! waits for rollouts (event-driven, no busy polling), validates them, drops stale ones,
//! runs the update, evaluates, checkpoints and finally tells the actors to stop.

use crate::background_eval::{BackgroundEvaluator, EvalJob};
use crate::batch::{BatchBuilder, Segment};
use crate::checkpoint;
use crate::config::PpoConfig;
use crate::local::{
    confirm_episodes, eval_seed, give_up_below, maybe_checkpoint, start_run, train_on_batch,
    training_state, RunStart,
};
use crate::run_log::{RunLog, StopReason};
use crate::summary::Summary;
use anyhow::Result;
use proxima_protocol::{
    open_node, shutdown, unix_ms_now, ControlPublisher, Received, RejectionCounts,
    RolloutReadyListener, RolloutSubscriber, RunSpec, RunSpecPublisher, ValidationContext,
    WeightsPublisher, PROTOCOL_VERSION,
};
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
}

/// How often the newest spec and weights are re-sent for actors that joined late.
const REPUBLISH_EVERY: Duration = Duration::from_millis(200);
/// At most one log line per rejection reason per this interval.
const REJECTION_LOG_EVERY: Duration = Duration::from_secs(2);

/// Rollouts per weights version each actor may publish: its share of a batch, times
/// (1 + max_policy_lag) so that in asynchronous mode actors keep collecting while the
/// learner trains; in synchronous mode exactly its share.
pub fn segments_per_version(cfg: &PpoConfig, num_actors: u32) -> u32 {
    let share = cfg.segments_per_batch().div_ceil(num_actors.max(1));
    share * (1 + cfg.max_policy_lag)
}

/// Runs the learner of a distributed run to its end.
pub fn run_learner(cfg: &PpoConfig, opts: &ServiceOptions) -> Result<Summary> {
    let learner_start = unix_ms_now();
    let node = open_node(&opts.run, "learner")?;
    let RunStart {
        mut updater,
        mut log,
        obs_dim,
        num_actions,
        device,
        resumed_version,
    } = start_run(cfg, Some(&opts.run_dir), opts.resume, opts.quiet)?;
    let arch = updater.policy.arch().clone();

    let spec = RunSpec {
        protocol_version: PROTOCOL_VERSION,
        run_name: opts.run.clone(),
        env_id: cfg.env_id.clone(),
        obs_dim: obs_dim as u32,
        num_actions: num_actions as u32,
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
    let mut spec_pub = RunSpecPublisher::new(&node)?;
    let mut weights_pub = WeightsPublisher::new(&node, arch.num_params(), learner_start)?;
    let mut control = ControlPublisher::new(&node, learner_start)?;
    let mut rollouts = RolloutSubscriber::new(&node)?;
    let mut ready = RolloutReadyListener::new(&node)?;
    let mut host_weights = vec![0f32; arch.num_params()];
    let mut version = resumed_version.unwrap_or(0);
    updater.policy.pack_into(&mut host_weights)?;
    spec_pub.publish(&spec)?;
    weights_pub.publish(version, &host_weights)?;

    let needed = if cfg.synchronous {
        (segments_per_version(cfg, opts.num_actors) * opts.num_actors) as usize
    } else {
        cfg.segments_per_batch() as usize
    };
    let mut rejections = RejectionCounts::new();
    let mut rejection_logged: std::collections::HashMap<&'static str, Instant> = Default::default();
    let mut stale = 0u64;
    let mut builder = BatchBuilder::default();
    let mut last_republish = Instant::now();
    let mut last_rollout = Instant::now();
    let mut told_waiting = false;

    // Asynchronous runs evaluate on a thread of their own; synchronous runs inline, so
    // that where they stop does not depend on timing.
    let mut background = if cfg.synchronous {
        None
    } else {
        Some(
            BackgroundEvaluator::new(
                &arch,
                &cfg.env_id,
                cfg.eval_episodes as usize,
                give_up_below(cfg),
                cfg.reward_threshold,
                confirm_episodes(cfg),
            )
            .map_err(anyhow::Error::msg)?,
        )
    };
    let mut evals_started = 0u64;
    let mut solved_snapshot: Option<EvalJob> = None;
    let reason = 'training: loop {
        // Gather one batch.
        let mut lag_sum = 0u64;
        while builder.segments() < needed {
            if shutdown::requested() {
                break 'training StopReason::Interrupted;
            }
            if let Some(job) = poll_background(&mut background, &mut log, cfg)? {
                solved_snapshot = Some(job);
                break 'training StopReason::Solved;
            }
            if cfg.max_seconds > 0.0 && log.wall_seconds() >= cfg.max_seconds {
                break 'training StopReason::MaxSeconds;
            }
            ready.wait(Duration::from_millis(20))?;
            let ctx = ValidationContext {
                layout,
                num_actions: num_actions as u32,
                num_actors: opts.num_actors,
                current_policy_version: version,
                learner_start_unix_ms: learner_start,
            };
            while builder.segments() < needed {
                let Some(received) = rollouts.receive(&ctx)? else {
                    break;
                };
                last_rollout = Instant::now();
                told_waiting = false;
                match received {
                    Received::Rejected(r) => {
                        rejections.record(r);
                        let now = Instant::now();
                        let due = rejection_logged
                            .get(r.as_str())
                            .is_none_or(|t| now.duration_since(*t) > REJECTION_LOG_EVERY);
                        if due {
                            rejection_logged.insert(r.as_str(), now);
                            let who = rollouts
                                .last_rejected_header()
                                .map(|h| format!("claimed actor {} seq {}", h.actor_id, h.seq))
                                .unwrap_or_default();
                            eprintln!(
                                "learner: rejected a rollout ({}; {who}); {} rejected so far: {rejections}",
                                r.as_str(),
                                rejections.total()
                            );
                        }
                    }
                    Received::Valid(v) => {
                        let h = *v.header();
                        let sections = v.sections();
                        log.env_steps += layout.steps_envs() as u64;
                        log.add_episodes(sections.episode_returns.iter().map(|&r| r as f64));
                        let lag = version - h.policy_version;
                        let acceptable = if cfg.synchronous {
                            lag == 0
                        } else {
                            lag <= cfg.max_policy_lag as u64
                        };
                        if !acceptable {
                            stale += 1;
                            continue;
                        }
                        lag_sum += lag;
                        let seg = Segment::from_sections(&layout, &sections);
                        builder.push(&updater.policy, &seg, (h.actor_id, h.seq), cfg)?;
                    }
                }
            }
            if last_republish.elapsed() >= REPUBLISH_EVERY {
                spec_pub.republish()?;
                weights_pub.republish()?;
                last_republish = Instant::now();
            }
            if !told_waiting && last_rollout.elapsed() > Duration::from_secs(3) && !opts.quiet {
                eprintln!(
                    "learner: waiting for actors of run '{}' (start them with: actor --run {})",
                    opts.run, opts.run
                );
                told_waiting = true;
            }
        }
        let segments = builder.segments();
        let batch = builder.finish(obs_dim, device)?;
        version += 1;
        let metrics = train_on_batch(
            cfg,
            &mut updater,
            &mut log,
            &batch,
            |u| {
                u.policy.pack_into(&mut host_weights)?;
                weights_pub.publish(version, &host_weights)?;
                Ok(())
            },
            background.is_none(),
        )?;
        log.add_update(
            metrics,
            lag_sum as f64 / segments.max(1) as f64,
            rejections.total(),
            stale,
        )?;
        if let Some(bg) = &mut background {
            if log.updates % cfg.eval_interval as u64 == 0 && !bg.is_busy() {
                bg.submit(EvalJob {
                    update: log.updates,
                    env_steps: log.env_steps,
                    weights: host_weights.clone(),
                    seed: eval_seed(cfg.seed, evals_started),
                });
                evals_started += 1;
            }
            if let Some(job) = poll_background(&mut background, &mut log, cfg)? {
                solved_snapshot = Some(job);
                break StopReason::Solved;
            }
        }
        if let Some(r) = log.stop_reason() {
            break r;
        }
        maybe_checkpoint(cfg, Some(&opts.run_dir), &updater, &log)?;
    };
    // Tell the actors first, so they stop stepping while the checkpoint is written.
    control.send_stop(0)?;
    drop(background);
    if let Some(job) = &solved_snapshot {
        // Keep the policy that was judged solved, not the one trained since.
        updater.policy.load_flat(&job.weights)?;
        log.solved_at = Some((job.update, job.env_steps));
    }
    if !opts.quiet {
        log.finish_bar();
        println!("{}", log.final_line(&reason));
        if rejections.total() > 0 || stale > 0 {
            println!(
                "learner: {} rollouts rejected ({rejections}), {stale} dropped as stale",
                rejections.total()
            );
        }
    }
    checkpoint::save(
        &opts.run_dir,
        &cfg.env_id,
        &updater.policy,
        &updater.adam,
        &training_state(cfg, &updater, &log),
    )?;
    let summary = Summary::from_log(&log, &reason);
    summary.write(&opts.run_dir)?;
    if let Err(e) = crate::plots::write_plots(&opts.run_dir, cfg.reward_threshold) {
        eprintln!("learner: could not write the plots: {e}");
    }
    // Keep the control message available until the actors have left (bounded).
    control.wait_for_subscribers_to_leave(Duration::from_millis(1500));
    Ok(summary)
}

/// Records a finished background evaluation; returns its job when it found the policy solved.
fn poll_background(
    background: &mut Option<BackgroundEvaluator>,
    log: &mut RunLog,
    cfg: &PpoConfig,
) -> Result<Option<EvalJob>> {
    let Some(done) = background.as_mut().and_then(|bg| bg.try_result()) else {
        return Ok(None);
    };
    let result = done
        .result
        .map_err(|e| anyhow::anyhow!("evaluation failed: {e}"))?;
    let solved = result.solved(cfg.reward_threshold);
    log.add_eval(result);
    Ok(solved.then_some(done.job))
}
