//! Turning rollouts into the batch of one update: values from the critic, returns and
//! advantages, and the tensors the epochs read.

use crate::advantage::{self, GaeInput};
use crate::config::PpoConfig;
use crate::loss::explained_variance;
use proxima_policy::{Policy, PolicyError};
use tch::{Kind, Tensor};

/// One rollout as the learner reads it: `T` steps of `E` environments, every `[T * E]`
/// slice row-major `[t][env]`. Borrowed, so it can point straight into shared memory.
#[derive(Clone, Copy)]
pub struct Segment<'a> {
    pub num_steps: usize,
    pub num_envs: usize,
    pub obs_dim: usize,
    /// `[(T + 1) * E * obs_dim]`; row T is the bootstrap observation after the last step.
    pub observations: &'a [f32],
    /// `[T * E]` discrete action indices, stored as f32.
    pub actions: &'a [f32],
    /// `[T * E]` log pi_behavior(a_t | s_t) when the actor acted.
    pub behavior_log_probs: &'a [f32],
    /// `[T * E]` V_behavior(s_t) when the actor acted.
    pub behavior_values: &'a [f32],
    /// `[T * E]`
    pub rewards: &'a [f32],
    /// `[T * E]` 0.0 / 1.0
    pub terminated: &'a [f32],
    /// `[T * E]` 0.0 / 1.0
    pub truncated: &'a [f32],
    /// `[T * E * obs_dim]` last observation of an episode that ended at step t; zeros elsewhere.
    pub final_observations: &'a [f32],
}

impl Segment<'_> {
    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The tensors of one update, `N` samples.
pub struct Batch {
    /// `[N, obs_dim]`
    pub obs: Tensor,
    /// `[N]` int64
    pub actions: Tensor,
    /// `[N]` log-probabilities of the actions under the policy that acted.
    pub behavior_log_probs: Tensor,
    /// `[N]`
    pub advantages: Tensor,
    /// `[N]` targets of the value loss.
    pub returns: Tensor,
    /// `[N]` values before the update (reference of the clipped value loss).
    pub values: Tensor,
    /// Explained variance of `values` on `returns`.
    pub explained_variance: f64,
    pub len: usize,
}

fn tensor(v: &[f32], device: tch::Device) -> Result<Tensor, PolicyError> {
    Ok(Tensor::f_from_slice(v)?.f_to_device(device)?)
}

/// Builds the batch from GAE rollouts. The values are recomputed by the critic being
/// trained (dropout off), for every observation, the bootstrap rows and the final
/// observations of truncated episodes, in one forward pass: under policy lag the baseline
/// should be the current critic's, and the bootstrap values need the critic anyway (the
/// same choice as IMPALA-style learners). `behavior_*` stay as the actors sent them.
pub fn build_gae_batch(
    policy: &Policy,
    segments: &[Segment<'_>],
    cfg: &PpoConfig,
) -> Result<Batch, PolicyError> {
    let device = policy.device();
    let d = policy.arch().obs_dim;
    // Gather every row whose value is needed: all (T + 1) * E observation rows of each
    // segment, then the final observations of truncated steps.
    let mut rows: Vec<f32> = Vec::new();
    let mut truncated_index: Vec<(usize, usize)> = Vec::new(); // (segment, step*env index)
    for s in segments {
        rows.extend_from_slice(s.observations);
    }
    let obs_rows: usize = rows.len() / d;
    for (k, s) in segments.iter().enumerate() {
        for i in 0..s.len() {
            if s.truncated[i] > 0.5 && s.terminated[i] <= 0.5 {
                rows.extend_from_slice(&s.final_observations[i * d..(i + 1) * d]);
                truncated_index.push((k, i));
            }
        }
    }
    let total_rows = rows.len() / d;
    let mut all_values = vec![0f32; total_rows];
    let mut logits = vec![0f32; total_rows * policy.arch().num_actions];
    policy.infer_host(&rows, total_rows, false, &mut logits, &mut all_values)?;

    let n: usize = segments.iter().map(|s| s.len()).sum();
    let mut obs = Vec::with_capacity(n * d);
    let mut actions = Vec::with_capacity(n);
    let mut logp = Vec::with_capacity(n);
    let mut values = Vec::with_capacity(n);
    let mut advantages = vec![0f32; n];
    let mut returns = vec![0f32; n];
    let mut row_base = 0;
    let mut offset = 0;
    let mut trunc_cursor = 0;
    for (k, s) in segments.iter().enumerate() {
        let (t_len, e) = (s.num_steps, s.num_envs);
        let seg_values = &all_values[row_base..row_base + t_len * e];
        let bootstrap = &all_values[row_base + t_len * e..row_base + (t_len + 1) * e];
        let mut tv = vec![0f32; t_len * e];
        while trunc_cursor < truncated_index.len() && truncated_index[trunc_cursor].0 == k {
            let i = truncated_index[trunc_cursor].1;
            tv[i] = all_values[obs_rows + trunc_cursor];
            trunc_cursor += 1;
        }
        let input = GaeInput {
            num_envs: e,
            rewards: s.rewards,
            values: seg_values,
            bootstrap_values: bootstrap,
            terminated: s.terminated,
            truncated: s.truncated,
            truncation_values: &tv,
        };
        advantage::gae(
            &input,
            cfg.discount_factor,
            cfg.gae_lambda,
            &mut advantages[offset..offset + s.len()],
            &mut returns[offset..offset + s.len()],
        );
        obs.extend_from_slice(&s.observations[..t_len * e * d]);
        actions.extend(s.actions.iter().map(|&a| a as i64));
        logp.extend_from_slice(s.behavior_log_probs);
        values.extend_from_slice(seg_values);
        row_base += (t_len + 1) * e;
        offset += s.len();
    }
    finish(obs, actions, logp, advantages, returns, values, d, device)
}

/// Builds the batch of the tutorial's algorithm from one whole episode (`E = 1`, the
/// episode's steps only): normalised discounted returns, advantage = return - value
/// (the values the actor saw while acting, as the tutorial does), normalised.
pub fn build_episode_batch(
    policy: &Policy,
    episode: &Segment<'_>,
    cfg: &PpoConfig,
) -> Result<Batch, PolicyError> {
    assert_eq!(
        episode.num_envs, 1,
        "the tutorial's batch is one episode of one environment"
    );
    let d = policy.arch().obs_dim;
    let t_len = episode.num_steps;
    let mut returns = advantage::discounted_returns(episode.rewards, cfg.discount_factor);
    advantage::normalize(&mut returns);
    let advantages = advantage::tutorial_advantages(&returns, episode.behavior_values);
    finish(
        episode.observations[..t_len * d].to_vec(),
        episode.actions.iter().map(|&a| a as i64).collect(),
        episode.behavior_log_probs.to_vec(),
        advantages,
        returns,
        episode.behavior_values.to_vec(),
        d,
        policy.device(),
    )
}

#[allow(clippy::too_many_arguments)]
fn finish(
    obs: Vec<f32>,
    actions: Vec<i64>,
    logp: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    values: Vec<f32>,
    d: usize,
    device: tch::Device,
) -> Result<Batch, PolicyError> {
    let n = actions.len();
    Ok(Batch {
        explained_variance: explained_variance(&values, &returns),
        obs: tensor(&obs, device)?.f_view([n as i64, d as i64])?,
        actions: Tensor::f_from_slice(&actions)?
            .f_to_device(device)?
            .f_to_kind(Kind::Int64)?,
        behavior_log_probs: tensor(&logp, device)?,
        advantages: tensor(&advantages, device)?,
        returns: tensor(&returns, device)?,
        values: tensor(&values, device)?,
        len: n,
    })
}
