//! The steps that in-process and distributed training share: starting a run (network,
//! seeding, run directory, resume, run log), one update with its learning rate and inline
//! evaluation, the evaluation settings, checkpoints and the checkpointed counters.

use crate::checkpoint::{self, TrainingState};
use crate::config::{files, parse_device, EnvDescription, PpoConfig, SolvedCriterion};
use crate::network::Policy;
use crate::optim::annealed_lr;
use crate::run_log::RunLog;
use crate::update::PpoUpdater;
use anyhow::{Context, Result};
use std::path::Path;

/// Seed of the `k`-th evaluation's first episode: far from every training seed, fresh each time.
pub fn eval_seed(run_seed: u64, k: u64) -> u64 {
    run_seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(1 << 40)
        .wrapping_add(k * 10_000)
}

/// A device that cannot work here (a bad argument: the learner exits 2 and is not restarted).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadDevice(pub String);

/// What a training run starts from, in-process or as the learner process.
pub struct RunStart {
    /// The network (resumed from the checkpoint when asked) and its optimizer.
    pub updater: PpoUpdater,
    /// The run log over the run directory's metrics file, with a resumed run's counters.
    pub log: RunLog,
    pub obs_dim: usize,
    pub device: tch::Device,
    /// The policy version of the checkpoint a resumed run continues from.
    pub resumed_version: Option<u64>,
    /// The environment's description (spaces, reward range, time limit).
    pub env_spec: proxima_envs::EnvSpec,
}

/// Builds the network for `cfg`'s environment (seeded), prepares `run_dir` (its
/// configuration file; a fresh metrics file, or the checkpoint to resume from) and opens
/// the run log. `python_env` describes an environment only Python has.
pub fn start_run(
    cfg: &PpoConfig,
    run_dir: Option<&Path>,
    resume: bool,
    quiet: bool,
    python_env: Option<&EnvDescription>,
) -> Result<RunStart> {
    let device =
        crate::network::usable_device(parse_device(&cfg.device).map_err(anyhow::Error::msg)?)
            .map_err(|e| anyhow::Error::new(BadDevice(e)))?;
    // An environment only Python has is known by its description; every other by proxima_envs.
    let env_spec = match python_env {
        Some(d) => d.env_spec(),
        None => proxima_envs::make(&cfg.env_id)?.spec().clone(),
    };
    let obs_dim = env_spec.observation_space.dim();
    let action = proxima_rollout::distribution_for(&env_spec.action_space);
    tch::manual_seed(cfg.seed as i64);
    let policy = Policy::new(&cfg.policy_arch(obs_dim, action), device)?;
    let mut updater = PpoUpdater::new(policy, cfg);
    let mut resumed = None;
    if let Some(dir) = run_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating run directory {}", dir.display()))?;
        std::fs::write(dir.join(files::CONFIG_FILE), cfg.to_toml())?;
        if resume {
            let loaded = checkpoint::prepare_resume(dir)
                .with_context(|| format!("cannot resume from {}", dir.display()))?;
            checkpoint::restore_updater(&mut updater, &loaded)?;
            resumed = Some(loaded);
        } else {
            // A fresh start in a used directory starts fresh metrics files.
            let _ = std::fs::remove_file(dir.join(files::METRICS_FILE));
            let _ = std::fs::remove_dir_all(dir.join(files::TENSORBOARD_DIR));
        }
    } else if resume {
        anyhow::bail!("resuming needs a run directory");
    }
    let mut log = RunLog::new(
        cfg,
        run_dir.map(|d| d.join(files::METRICS_FILE)).as_deref(),
        quiet,
    )?;
    if let Some(dir) = run_dir {
        let tb_dir = dir.join(files::TENSORBOARD_DIR);
        let writer = match &resumed {
            // Events after the checkpoint are cut as metrics.csv's rows are, then appended.
            Some(l) => proxima_tensorboard::truncate_after(&tb_dir, l.state.env_steps as i64)
                .and_then(|_| proxima_tensorboard::EventWriter::resume(&tb_dir)),
            None => proxima_tensorboard::EventWriter::create(&tb_dir),
        }
        .with_context(|| format!("TensorBoard files in {}", tb_dir.display()))?;
        log.set_tensorboard(writer);
    }
    if let Some(l) = &resumed {
        log.restore(&l.state);
        if !quiet {
            println!(
                "learner: resuming at update {}, {} environment steps",
                l.state.updates, l.state.env_steps
            );
        }
    }
    log.timings.update_threads = updater.update_threads();
    Ok(RunStart {
        updater,
        log,
        obs_dim,
        device,
        resumed_version: resumed.map(|l| l.state.policy_version),
        env_spec,
    })
}

/// One update on `batch` and what follows it in every way of training: the learning rate
/// of the schedule, the epochs, `after_update` (the learner publishes the new weights
/// there), and an evaluation when one is due (recorded in `log`). The caller records the
/// metrics with its own lag and rejection counts. With `evaluate_inline` false the caller
/// evaluates elsewhere (in the background).
pub fn train_on_batch(
    cfg: &PpoConfig,
    updater: &mut PpoUpdater,
    log: &mut RunLog,
    batch: &crate::batch::Batch,
    after_update: impl FnOnce(&PpoUpdater) -> Result<()>,
    evaluate_inline: bool,
) -> Result<crate::update::UpdateMetrics> {
    let lr = if cfg.anneal_lr {
        annealed_lr(cfg.learning_rate, log.env_steps, cfg.max_env_steps)
    } else {
        cfg.learning_rate
    };
    let start = std::time::Instant::now();
    let metrics = updater.update(batch, cfg, lr);
    // The next policy version normalises with statistics that include this batch.
    updater.policy.update_obs_statistics(&batch.obs)?;
    let trained = std::time::Instant::now();
    log.timings.update_seconds += (trained - start).as_secs_f64();
    if let Some(fused) = updater.fused_step() {
        log.timings.critic_halves_taken_back = fused.steps_taken_back();
        log.timings.steps_yielded_to_evaluator = fused.steps_yielded();
    }
    after_update(updater)?;
    log.timings.publish_seconds += trained.elapsed().as_secs_f64();
    if evaluate_inline && (log.updates + 1) % cfg.eval_interval as u64 == 0 {
        let start = std::time::Instant::now();
        let give_up_below = (cfg.eval_early_stop
            && cfg.solved_criterion == SolvedCriterion::GreedyMean)
            .then_some(cfg.reward_threshold);
        let seed = eval_seed(cfg.seed, log.test_returns.len() as u64);
        let eval = crate::evaluate::evaluate_solved(
            &mut &updater.policy,
            &cfg.env_id,
            cfg.eval_episodes as usize,
            seed,
            give_up_below,
            cfg.reward_threshold,
            confirm_episodes(cfg),
        )
        .map_err(anyhow::Error::msg)?;
        log.add_eval(log.updates + 1, eval)?;
        log.timings.inline_eval_seconds += start.elapsed().as_secs_f64();
    }
    Ok(metrics)
}

/// Confirmation episodes of a solved evaluation (only for the greedy-mean criterion).
pub fn confirm_episodes(cfg: &PpoConfig) -> usize {
    if cfg.solved_criterion == SolvedCriterion::GreedyMean {
        cfg.confirm_episodes as usize
    } else {
        0
    }
}

/// The threshold below which an evaluation may stop early, if it may.
pub fn give_up_below(cfg: &PpoConfig) -> Option<f64> {
    (cfg.eval_early_stop && cfg.solved_criterion == SolvedCriterion::GreedyMean)
        .then_some(cfg.reward_threshold)
}

/// Whether `checkpoint_interval` updates have passed since the last checkpoint.
pub fn checkpoint_due(cfg: &PpoConfig, log: &RunLog) -> bool {
    cfg.checkpoint_interval > 0 && log.updates % cfg.checkpoint_interval as u64 == 0
}

/// Writes a checkpoint into `run_dir` when one is due ([`checkpoint_due`]).
pub fn maybe_checkpoint(
    cfg: &PpoConfig,
    run_dir: Option<&Path>,
    updater: &PpoUpdater,
    log: &RunLog,
) -> Result<()> {
    if let Some(dir) = run_dir {
        if checkpoint_due(cfg, log) {
            checkpoint::save(
                dir,
                &cfg.env_id,
                &updater.policy,
                &updater.adam,
                &training_state(cfg, updater, log),
            )?;
        }
    }
    Ok(())
}

/// The counters of a checkpoint.
pub fn training_state(cfg: &PpoConfig, updater: &PpoUpdater, log: &RunLog) -> TrainingState {
    TrainingState {
        updates: log.updates,
        env_steps: log.env_steps,
        episodes: log.episodes,
        policy_version: log.updates,
        wall_seconds: log.wall_seconds(),
        adam_step: updater.adam.step,
        solved: log.solved,
        train_returns: log.train_returns.clone(),
        test_returns: log.test_returns.clone(),
        policy_losses: log.policy_losses.clone(),
        value_losses: log.value_losses.clone(),
        counters: log.counters.clone(),
        reward_scaler: updater.reward_scaler.clone(),
        config: cfg.clone(),
    }
}
