//! In-process training: the collector and the update in one process, no shared memory.
//! Used by `learner --in-process`, by the tutorial preset (`seed`, one episode per update)
//! and by tests; it runs the same collection, batch and update code as the distributed run.

use crate::batch::{build_episode_batch, build_gae_batch, Segment};
use crate::checkpoint;
use crate::config::{AdvantageKind, PpoConfig};
use crate::run_log::StopReason;
use crate::summary::Summary;
use crate::training::{maybe_checkpoint, start_run, train_on_batch, training_state, RunStart};
use anyhow::Result;
use proxima_actor::collect::{Collector, OwnedEpisode};
use proxima_actor::{actor_seed, OwnedRollout};
use std::path::Path;

/// Trains until solved, a budget is spent or `stop()` says so (checked once per update). With `run_dir`, writes
/// `metrics.csv`, `config.toml`, checkpoints and `summary.json` there.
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
        num_actions,
        ..
    } = start_run(cfg, run_dir, resume, quiet)?;
    let act_with_dropout = cfg.dropout > 0.0;
    let reason = match cfg.advantage {
        AdvantageKind::Gae => {
            let (t, e) = (cfg.rollout_steps as usize, cfg.num_envs as usize);
            let mut collector = Collector::new(
                &cfg.env_id,
                e,
                num_actions,
                actor_seed(cfg.seed, 0),
                act_with_dropout,
            )?;
            let mut rollouts: Vec<OwnedRollout> = (0..cfg.segments_per_batch())
                .map(|_| OwnedRollout::new(t as u32, e as u32, obs_dim as u32))
                .collect::<Result<_, _>>()?;
            loop {
                if stop() {
                    break StopReason::Interrupted;
                }
                for r in rollouts.iter_mut() {
                    collector.collect(&updater.policy, t, &mut r.sections_mut())?;
                    log.add_experience(
                        (t * e) as u64,
                        collector.episodes.iter().map(|s| s.episode_return),
                    );
                }
                let segments: Vec<Segment<'_>> = rollouts
                    .iter()
                    .map(|r| Segment::from_sections(r.layout(), &r.sections()))
                    .collect();
                let batch = build_gae_batch(&updater.policy, &segments, cfg)?;
                let metrics =
                    train_on_batch(cfg, &mut updater, &mut log, &batch, |_| Ok(()), true)?;
                log.add_update(metrics, 0.0)?;
                if let Some(r) = log.stop_reason() {
                    break r;
                }
                maybe_checkpoint(cfg, run_dir, &updater, &log)?;
            }
        }
        AdvantageKind::EpisodeReturns => {
            let mut collector = Collector::new(
                &cfg.env_id,
                1,
                num_actions,
                actor_seed(cfg.seed, 0),
                act_with_dropout,
            )?;
            let mut episode = OwnedEpisode::default();
            loop {
                if stop() {
                    break StopReason::Interrupted;
                }
                collector.collect_episode(&updater.policy, &mut episode)?;
                log.add_experience(
                    episode.len() as u64,
                    collector.episodes.iter().map(|s| s.episode_return),
                );
                let batch = build_episode_batch(&updater.policy, &episode.segment(obs_dim), cfg)?;
                let metrics =
                    train_on_batch(cfg, &mut updater, &mut log, &batch, |_| Ok(()), true)?;
                log.add_update(metrics, 0.0)?;
                if let Some(r) = log.stop_reason() {
                    break r;
                }
                maybe_checkpoint(cfg, run_dir, &updater, &log)?;
            }
        }
    };
    log.flush_rows()?;
    if !quiet {
        log.finish_bar();
        println!("{}", log.final_line(&reason));
    }
    if let Some(dir) = run_dir {
        checkpoint::save(
            dir,
            &cfg.env_id,
            &updater.policy,
            &updater.adam,
            &training_state(cfg, &updater, &log),
        )?;
    }
    let summary = Summary::from_log(&log, &reason);
    if let Some(dir) = run_dir {
        summary.write(dir)?;
        crate::plots::write_plots_or_say_why(dir, cfg.reward_threshold);
    }
    Ok(summary)
}

/// A whole episode as the learner's [`Segment`] (one environment, no bootstrap row).
trait EpisodeSegment {
    fn segment(&self, obs_dim: usize) -> Segment<'_>;
}

impl EpisodeSegment for OwnedEpisode {
    fn segment(&self, obs_dim: usize) -> Segment<'_> {
        Segment {
            num_steps: self.len(),
            num_envs: 1,
            obs_dim,
            observations: &self.observations,
            actions: &self.actions,
            behavior_log_probs: &self.behavior_log_probs,
            behavior_values: &self.behavior_values,
            rewards: &self.rewards,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_observations: &[],
        }
    }
}
