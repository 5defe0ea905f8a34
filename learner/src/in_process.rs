//! In-process training: the collector and the update in one process, no shared memory.
//! Used by `learner --in-process`, by the tutorial preset (`seed`, one episode per update)
//! and by tests; it runs the same collection, batch and update code as the distributed run.
//!
//! [`train_in_process`] reads as the phases of one update: collect a batch (GAE rollouts,
//! or the tutorial's one episode), train on it, stop or checkpoint; then finish.

use crate::batch::{build_episode_batch, build_gae_batch, Batch, Segment};
use crate::checkpoint;
use crate::config::{AdvantageKind, PpoConfig};
use crate::network::Policy;
use crate::reward_scale::RewardScaler;
use crate::run_log::{RunLog, StopReason};
use crate::summary::Summary;
use crate::training::{maybe_checkpoint, start_run, train_on_batch, training_state, RunStart};
use anyhow::Result;
use proxima_protocol::RolloutLayout;
use proxima_rollout::{actor_seed, Collector, OwnedEpisode, OwnedRollout};
use std::path::Path;

/// Trains until solved, a budget is spent or `stop()` says so (checked once per update).
/// With `run_dir`, writes `metrics.csv`, `config.toml`, checkpoints and `summary.json` there.
pub fn train_in_process(
    cfg: &PpoConfig,
    run_dir: Option<&Path>,
    stop: &dyn Fn() -> bool,
    quiet: bool,
    resume: bool,
) -> Result<Summary> {
    cfg.validate().map_err(anyhow::Error::msg)?;
    let RunStart {
        mut updater,
        mut log,
        obs_dim,
        ..
    } = start_run(cfg, run_dir, resume, quiet, None)?;
    let mut experience = Experience::new(cfg, &updater.policy, obs_dim)?;
    let reason = loop {
        if stop() {
            break StopReason::Interrupted;
        }
        let batch = experience.collect_batch(
            cfg,
            &updater.policy,
            updater.reward_scaler.as_mut(),
            &mut log,
        )?;
        let metrics = train_on_batch(cfg, &mut updater, &mut log, &batch, |_| Ok(()), true)?;
        log.add_update(metrics, 0.0)?;
        if let Some(r) = log.stop_reason() {
            break r;
        }
        maybe_checkpoint(cfg, run_dir, &updater, &log)?;
    };
    log.close_files()?;
    if !quiet {
        log.finish_bar();
        println!("{}", log.final_line(&reason));
    }
    let summary = Summary::from_log(&log, &reason);
    if let Some(dir) = run_dir {
        checkpoint::save(
            dir,
            &cfg.env_id,
            &updater.policy,
            &updater.adam,
            &training_state(cfg, &updater, &log),
        )?;
        summary.write(dir)?;
        crate::plots::write_plots_or_say_why(dir, cfg.reward_threshold);
    }
    Ok(summary)
}

/// Where in-process training gets its batches from: the collector of actor 0's seed, with
/// the rollout buffers of one batch (GAE) or the tutorial's one episode.
struct Experience {
    collector: Collector,
    source: Source,
}

enum Source {
    /// `segments_per_batch` rollouts of T steps of E environments.
    Rollouts(Vec<OwnedRollout>),
    /// One whole episode of one environment per update.
    Episode(OwnedEpisode),
}

impl Experience {
    fn new(cfg: &PpoConfig, policy: &Policy, obs_dim: usize) -> Result<Self> {
        let dist = policy.arch().action;
        let num_envs = match cfg.advantage {
            AdvantageKind::Gae => cfg.num_envs as usize,
            AdvantageKind::EpisodeReturns => 1,
        };
        let collector = Collector::new(
            &cfg.env_id,
            num_envs,
            dist,
            actor_seed(cfg.seed, 0),
            cfg.dropout > 0.0,
        )?;
        let source = match cfg.advantage {
            AdvantageKind::Gae => {
                let layout = RolloutLayout::new(
                    cfg.rollout_steps,
                    cfg.num_envs,
                    obs_dim as u32,
                    dist.action_dim() as u32,
                )?;
                Source::Rollouts(
                    (0..cfg.segments_per_batch())
                        .map(|_| OwnedRollout::new(layout))
                        .collect(),
                )
            }
            AdvantageKind::EpisodeReturns => Source::Episode(OwnedEpisode::default()),
        };
        Ok(Self { collector, source })
    }

    /// Collects one batch with `policy`, counting its steps and episodes in `log`.
    fn collect_batch(
        &mut self,
        cfg: &PpoConfig,
        policy: &Policy,
        reward_scaler: Option<&mut RewardScaler>,
        log: &mut RunLog,
    ) -> Result<Batch> {
        let collector = &mut self.collector;
        let mut record = |steps: usize, collector: &Collector| {
            log.add_experience(
                steps as u64,
                collector.episodes.iter().map(|s| s.episode_return),
            )
        };
        match &mut self.source {
            Source::Rollouts(rollouts) => {
                for r in rollouts.iter_mut() {
                    let t = r.layout().num_steps() as usize;
                    collector.collect(policy, t, &mut r.sections_mut())?;
                    record(r.layout().steps_envs(), collector);
                }
                let segments: Vec<Segment<'_>> = rollouts.iter().map(|r| r.segment()).collect();
                Ok(build_gae_batch(policy, &segments, cfg, reward_scaler)?)
            }
            Source::Episode(episode) => {
                collector.collect_episode(policy, episode)?;
                record(episode.len(), collector);
                let rollout = episode.to_rollout()?;
                Ok(build_episode_batch(policy, &rollout.segment(), cfg)?)
            }
        }
    }
}
