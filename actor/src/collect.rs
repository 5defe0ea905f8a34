//! Stepping E environments with the policy: one batched forward pass per step, sampling on
//! the host, everything written straight into a rollout's sections (in shared memory for
//! the actor process, in a host buffer for in-process training).

use proxima_envs::{EnvError, EpisodeStats, VecEnv};
use proxima_policy::{sampling, ActingPolicy, PolicyError};
use proxima_protocol::RolloutSectionsMut;
use rand::{Rng, SeedableRng};

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

/// The environments of one actor, its sampling generator and scratch buffers.
pub struct Collector {
    envs: VecEnv,
    rng: rand::rngs::StdRng,
    num_actions: usize,
    /// Act with dropout on, as the tutorial collects in `agent.train()` mode.
    act_with_dropout: bool,
    logits: Vec<f32>,
    values: Vec<f32>,
    actions: Vec<i64>,
    /// Episodes that finished during the last [`Collector::collect`] or
    /// [`Collector::collect_episode`].
    pub episodes: Vec<EpisodeStats>,
}

impl Collector {
    /// `num_envs` environments `env_id`, env i reset with seed `seed + i`; the sampling
    /// generator is seeded from `seed` too, so a collector is fully determined by its seed
    /// and the policy it is given.
    pub fn new(
        env_id: &str,
        num_envs: usize,
        num_actions: usize,
        seed: u64,
        act_with_dropout: bool,
    ) -> Result<Self, EnvError> {
        let mut envs = VecEnv::new(env_id, num_envs)?;
        envs.reset(Some(seed));
        Ok(Self {
            envs,
            rng: rand::rngs::StdRng::seed_from_u64(seed ^ 0xac70_u64.rotate_left(40)),
            num_actions,
            act_with_dropout,
            logits: vec![0.0; num_envs * num_actions],
            values: vec![0.0; num_envs],
            actions: vec![0; num_envs],
            episodes: Vec::new(),
        })
    }

    pub fn num_envs(&self) -> usize {
        self.envs.num_envs()
    }

    pub fn obs_dim(&self) -> usize {
        self.envs.obs_dim()
    }

    /// Steps every environment `num_steps` times with `policy` and writes all sections of
    /// `out` except the episode statistics, which land in [`Collector::episodes`].
    pub fn collect<P: ActingPolicy>(
        &mut self,
        mut policy: P,
        num_steps: usize,
        out: &mut RolloutSectionsMut<'_>,
    ) -> Result<(), CollectError> {
        let (e, d, a) = (self.envs.num_envs(), self.envs.obs_dim(), self.num_actions);
        self.episodes.clear();
        for t in 0..num_steps {
            let obs_t = &mut out.observations[t * e * d..(t + 1) * e * d];
            obs_t.copy_from_slice(self.envs.observations());
            policy.act(
                obs_t,
                e,
                self.act_with_dropout,
                &mut self.logits,
                &mut self.values,
            )?;
            let row = t * e..(t + 1) * e;
            for i in 0..e {
                let (action, log_prob) =
                    sampling::sample(&self.logits[i * a..(i + 1) * a], self.rng.random::<f32>());
                self.actions[i] = action as i64;
                out.actions[t * e + i] = action as f32;
                out.behavior_log_probs[t * e + i] = log_prob;
            }
            out.behavior_values[row.clone()].copy_from_slice(&self.values);
            self.envs.step_discrete(&self.actions)?;
            out.rewards[row.clone()].copy_from_slice(self.envs.rewards());
            let final_t = &mut out.final_observations[t * e * d..(t + 1) * e * d];
            for i in 0..e {
                let (term, trunc) = (self.envs.terminated()[i], self.envs.truncated()[i]);
                out.terminated[t * e + i] = term as u8 as f32;
                out.truncated[t * e + i] = trunc as u8 as f32;
                let dst = &mut final_t[i * d..(i + 1) * d];
                if term || trunc {
                    dst.copy_from_slice(&self.envs.final_observations()[i * d..(i + 1) * d]);
                } else {
                    dst.fill(0.0);
                }
            }
            self.episodes
                .extend_from_slice(self.envs.finished_episodes());
        }
        out.observations[num_steps * e * d..(num_steps + 1) * e * d]
            .copy_from_slice(self.envs.observations());
        Ok(())
    }

    /// The tutorial's collection: one whole episode of the first environment (the
    /// collector must have `num_envs == 1`), into `episode`.
    pub fn collect_episode<P: ActingPolicy>(
        &mut self,
        mut policy: P,
        episode: &mut OwnedEpisode,
    ) -> Result<(), CollectError> {
        assert_eq!(
            self.envs.num_envs(),
            1,
            "collect_episode steps one environment"
        );
        let (d, a) = (self.envs.obs_dim(), self.num_actions);
        episode.clear();
        self.episodes.clear();
        loop {
            let start = episode.observations.len();
            episode
                .observations
                .extend_from_slice(self.envs.observations());
            policy.act(
                &episode.observations[start..start + d],
                1,
                self.act_with_dropout,
                &mut self.logits,
                &mut self.values,
            )?;
            let (action, log_prob) = sampling::sample(&self.logits[..a], self.rng.random::<f32>());
            self.actions[0] = action as i64;
            self.envs.step_discrete(&self.actions)?;
            episode.actions.push(action as f32);
            episode.behavior_log_probs.push(log_prob);
            episode.behavior_values.push(self.values[0]);
            episode.rewards.push(self.envs.rewards()[0]);
            let (term, trunc) = (self.envs.terminated()[0], self.envs.truncated()[0]);
            episode.terminated.push(term as u8 as f32);
            episode.truncated.push(trunc as u8 as f32);
            if term || trunc {
                episode.final_observation.clear();
                episode
                    .final_observation
                    .extend_from_slice(&self.envs.final_observations()[..d]);
                self.episodes
                    .extend_from_slice(self.envs.finished_episodes());
                return Ok(());
            }
        }
    }
}

/// One whole episode of one environment (the tutorial's unit of collection).
#[derive(Debug, Default, Clone)]
pub struct OwnedEpisode {
    /// `[T * obs_dim]` observation before each step.
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub behavior_log_probs: Vec<f32>,
    pub behavior_values: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<f32>,
    pub truncated: Vec<f32>,
    /// `[obs_dim]` the observation the episode ended in.
    pub final_observation: Vec<f32>,
}

impl OwnedEpisode {
    fn clear(&mut self) {
        self.observations.clear();
        self.actions.clear();
        self.behavior_log_probs.clear();
        self.behavior_values.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.final_observation.clear();
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}
