//! Stepping E environments with the policy: one batched forward pass per step, sampling on
//! the host, everything written straight into a rollout's sections (in shared memory for
//! the actor process, in a host buffer for in-process training).

use crate::actions::ActionStepper;
use proxima_envs::{EnvError, EpisodeStats, VecEnv};
use proxima_policy::{ActingPolicy, ActionDistribution, PolicyError};
use proxima_protocol::RolloutSectionsMut;
use rand::SeedableRng;

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The policy's action distribution does not fit the environment's action space.
    #[error("{0}")]
    Mismatch(String),
}

/// The environments of one actor, its sampling generator and scratch buffers.
pub struct Collector {
    envs: VecEnv,
    rng: rand::rngs::StdRng,
    dist: ActionDistribution,
    stepper: ActionStepper,
    /// Act with dropout on, as the tutorial collects in `agent.train()` mode.
    act_with_dropout: bool,
    /// `[E * param_dim]` the distribution parameters of the last forward pass.
    params: Vec<f32>,
    values: Vec<f32>,
    /// `[E * action_dim]` actions of the step being taken (for `collect_episode`).
    actions: Vec<f32>,
    /// Episodes that finished during the last [`Collector::collect`] or
    /// [`Collector::collect_episode`].
    pub episodes: Vec<EpisodeStats>,
}

impl Collector {
    /// `num_envs` environments `env_id`, env i reset with seed `seed + i`, acted on through
    /// `dist` (which must fit the environment's action space); the sampling generator is
    /// seeded from `seed` too, so a collector is fully determined by its seed and the policy
    /// it is given.
    pub fn new(
        env_id: &str,
        num_envs: usize,
        dist: ActionDistribution,
        seed: u64,
        act_with_dropout: bool,
    ) -> Result<Self, CollectError> {
        let mut envs = VecEnv::new(env_id, num_envs)?;
        envs.reset(Some(seed));
        let stepper = ActionStepper::new(dist, &envs.spec().action_space, num_envs)
            .map_err(|e| CollectError::Mismatch(format!("{env_id}: {e}")))?;
        Ok(Self {
            envs,
            rng: rand::rngs::StdRng::seed_from_u64(seed ^ 0xac70_u64.rotate_left(40)),
            dist,
            stepper,
            act_with_dropout,
            params: vec![0.0; num_envs * dist.param_dim()],
            values: vec![0.0; num_envs],
            actions: vec![0.0; num_envs * dist.action_dim()],
            episodes: Vec::new(),
        })
    }

    pub fn num_envs(&self) -> usize {
        self.envs.num_envs()
    }

    pub fn obs_dim(&self) -> usize {
        self.envs.obs_dim()
    }

    /// Draws each environment's action from the parameters of the last forward pass into
    /// `actions` (`[E * action_dim]`) and its log-probability into `log_probs` (`[E]`).
    fn sample(&mut self, actions: &mut [f32], log_probs: &mut [f32]) {
        let (p, a) = (self.dist.param_dim(), self.dist.action_dim());
        for ((params, action), lp) in self
            .params
            .chunks_exact(p)
            .zip(actions.chunks_exact_mut(a))
            .zip(log_probs.iter_mut())
        {
            *lp = self.dist.sample(params, &mut self.rng, action);
        }
    }

    /// Steps every environment `num_steps` times with `policy` and writes all sections of
    /// `out` except the episode statistics, which land in [`Collector::episodes`].
    pub fn collect<P: ActingPolicy>(
        &mut self,
        mut policy: P,
        num_steps: usize,
        out: &mut RolloutSectionsMut<'_>,
    ) -> Result<(), CollectError> {
        let (e, d, a) = (
            self.envs.num_envs(),
            self.envs.obs_dim(),
            self.dist.action_dim(),
        );
        self.episodes.clear();
        for t in 0..num_steps {
            let obs_t = &mut out.observations[t * e * d..(t + 1) * e * d];
            obs_t.copy_from_slice(self.envs.observations());
            policy.act(
                obs_t,
                e,
                self.act_with_dropout,
                &mut self.params,
                &mut self.values,
            )?;
            let row = t * e..(t + 1) * e;
            let actions_t = &mut out.actions[t * e * a..(t + 1) * e * a];
            self.sample(actions_t, &mut out.behavior_log_probs[row.clone()]);
            out.behavior_values[row.clone()].copy_from_slice(&self.values);
            self.stepper.step(&mut self.envs, actions_t)?;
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
        let d = self.envs.obs_dim();
        episode.clear();
        self.episodes.clear();
        let mut actions = std::mem::take(&mut self.actions);
        loop {
            let start = episode.observations.len();
            episode
                .observations
                .extend_from_slice(self.envs.observations());
            policy.act(
                &episode.observations[start..start + d],
                1,
                self.act_with_dropout,
                &mut self.params,
                &mut self.values,
            )?;
            let mut log_prob = [0f32];
            self.sample(&mut actions, &mut log_prob);
            self.stepper.step(&mut self.envs, &actions)?;
            episode.actions.extend_from_slice(&actions);
            episode.behavior_log_probs.push(log_prob[0]);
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
                self.actions = actions;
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
    /// `[T * action_dim]`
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

    /// Steps in the episode.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The episode as a rollout of `T = len` steps of one environment, its final
    /// observation as the bootstrap row (so the learner reads it like any rollout).
    pub fn to_rollout(&self) -> Result<crate::OwnedRollout, proxima_protocol::ProtocolError> {
        let (t, d) = (self.len(), self.final_observation.len());
        let a = self.actions.len() / t.max(1);
        let layout = proxima_protocol::RolloutLayout::new(t as u32, 1, d as u32, a as u32)?;
        let mut rollout = crate::OwnedRollout::new(layout);
        let s = rollout.sections_mut();
        s.observations[..t * d].copy_from_slice(&self.observations);
        s.observations[t * d..].copy_from_slice(&self.final_observation);
        s.actions.copy_from_slice(&self.actions);
        s.behavior_log_probs
            .copy_from_slice(&self.behavior_log_probs);
        s.behavior_values.copy_from_slice(&self.behavior_values);
        s.rewards.copy_from_slice(&self.rewards);
        s.terminated.copy_from_slice(&self.terminated);
        s.truncated.copy_from_slice(&self.truncated);
        s.final_observations[(t - 1) * d..].copy_from_slice(&self.final_observation);
        Ok(rollout)
    }
}
