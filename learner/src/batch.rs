//! Turning rollouts into the batch of one update: values from the critic, returns and
//! advantages, and the tensors the epochs read.

use crate::advantage::{self, GaeInput};
use crate::config::PpoConfig;
use crate::loss::explained_variance;
use crate::network::{NetworkError as PolicyError, Policy};
use crate::reward_scale::RewardScaler;
use proxima_policy::ActionDistribution;
pub use proxima_rollout::Segment;
use tch::Tensor;

/// The tensors of one update, `N` samples.
pub struct Batch {
    /// `[N, obs_dim]`
    pub obs: Tensor,
    /// The actions: `[N]` int64 indices (categorical) or `[N, action_dim]` f32 (Gaussian).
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

/// Accumulates GAE rollouts into the batch of one update, one rollout at a time, so a
/// rollout in shared memory can be released as soon as it has been read.
///
/// The values are recomputed by the critic being trained (dropout off) for every
/// observation, the bootstrap rows and the final observations of truncated episodes, in
/// one forward pass per rollout: under policy lag the baseline should be the current
/// critic's, and the bootstrap values need the critic anyway (the choice of IMPALA-style
/// learners). `behavior_*` stay as the actors sent them.
#[derive(Default)]
pub struct BatchBuilder {
    chunks: Vec<((u32, u64), Chunk)>,
    rows: Vec<f32>,
    /// `[rows * param_dim]` distribution parameters of the last rollout's rows.
    params: Vec<f32>,
    values: Vec<f32>,
    scaled_rewards: Vec<f32>,
    /// Seconds spent in `push` and `finish` so far (summary.json's timings).
    pub seconds: f64,
}

struct Chunk {
    obs: Vec<f32>,
    /// `[T * E * action_dim]` as they travelled.
    actions: Vec<f32>,
    logp: Vec<f32>,
    values: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

impl BatchBuilder {
    /// Rollouts pushed so far.
    pub fn segments(&self) -> usize {
        self.chunks.len()
    }

    /// Samples (steps) pushed so far.
    pub fn len(&self) -> usize {
        self.chunks.iter().map(|(_, c)| c.actions.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.chunks.is_empty()
    }

    /// Reads one rollout: its values from `policy`'s critic, its GAE advantages and
    /// returns. `key` (actor id, sequence number) orders the rollouts in the batch, so the
    /// batch does not depend on the order they arrived in.
    ///
    /// With `check_behavior` (the rollout was acted by `policy`'s own weights), the same
    /// forward pass also checks its behavior log-probs ([`crate::behavior_check`]); a rollout
    /// that fails is not added and `Ok(false)` is returned.
    pub fn push(
        &mut self,
        policy: &Policy,
        s: &Segment<'_>,
        key: (u32, u64),
        cfg: &PpoConfig,
        check_behavior: bool,
        reward_scaler: Option<&mut RewardScaler>,
    ) -> Result<bool, PolicyError> {
        let start = std::time::Instant::now();
        let added = self.push_timed(policy, s, key, cfg, check_behavior, reward_scaler);
        self.seconds += start.elapsed().as_secs_f64();
        added
    }

    fn push_timed(
        &mut self,
        policy: &Policy,
        s: &Segment<'_>,
        key: (u32, u64),
        cfg: &PpoConfig,
        check_behavior: bool,
        reward_scaler: Option<&mut RewardScaler>,
    ) -> Result<bool, PolicyError> {
        let (d, t_len, e) = (s.obs_dim(), s.num_steps(), s.num_envs());
        let data = &s.data;
        self.rows.clear();
        self.rows
            .extend_from_slice(&data.observations[..(t_len + 1) * e * d]);
        let mut truncated_at = Vec::new();
        for i in 0..s.len() {
            if data.truncated[i] > 0.5 && data.terminated[i] <= 0.5 {
                self.rows
                    .extend_from_slice(&data.final_observations[i * d..(i + 1) * d]);
                truncated_at.push(i);
            }
        }
        let n_rows = self.rows.len() / d;
        let dist = policy.arch().action;
        let p = dist.param_dim();
        self.values.resize(n_rows, 0.0);
        self.params.resize(n_rows * p, 0.0);
        policy.infer_host(
            &self.rows,
            n_rows,
            false,
            &mut self.params,
            &mut self.values,
        )?;
        if check_behavior
            && !crate::behavior_check::log_probs_match(
                dist,
                &self.params[..s.len() * p],
                data.actions,
                data.behavior_log_probs,
            )
        {
            return Ok(false);
        }
        let mut truncation_values = vec![0f32; s.len()];
        for (k, &i) in truncated_at.iter().enumerate() {
            truncation_values[i] = self.values[(t_len + 1) * e + k];
        }
        let values = self.values[..t_len * e].to_vec();
        let rewards = match reward_scaler {
            Some(scaler) => {
                scaler.scale(
                    key.0,
                    e,
                    data.rewards,
                    data.terminated,
                    data.truncated,
                    cfg.discount_factor,
                    &mut self.scaled_rewards,
                );
                &self.scaled_rewards[..]
            }
            None => data.rewards,
        };
        let input = GaeInput {
            num_envs: e,
            rewards,
            values: &values,
            bootstrap_values: &self.values[t_len * e..(t_len + 1) * e],
            terminated: data.terminated,
            truncated: data.truncated,
            truncation_values: &truncation_values,
        };
        let mut advantages = vec![0f32; s.len()];
        let mut returns = vec![0f32; s.len()];
        advantage::gae(
            &input,
            cfg.discount_factor,
            cfg.gae_lambda,
            &mut advantages,
            &mut returns,
        );
        self.chunks.push((
            key,
            Chunk {
                obs: data.observations[..t_len * e * d].to_vec(),
                actions: data.actions.to_vec(),
                logp: data.behavior_log_probs.to_vec(),
                values,
                advantages,
                returns,
            },
        ));
        Ok(true)
    }

    /// The batch of everything pushed, in key order; the builder is empty again afterwards.
    pub fn finish(
        &mut self,
        obs_dim: usize,
        dist: ActionDistribution,
        device: tch::Device,
    ) -> Result<Batch, PolicyError> {
        let start = std::time::Instant::now();
        self.chunks.sort_by_key(|(k, _)| *k);
        let chunks = std::mem::take(&mut self.chunks);
        let cat = |f: &dyn Fn(&Chunk) -> &[f32]| {
            chunks
                .iter()
                .flat_map(|(_, c)| f(c).iter().copied())
                .collect::<Vec<f32>>()
        };
        let batch = finish(
            cat(&|c| &c.obs),
            &cat(&|c| &c.actions),
            cat(&|c| &c.logp),
            cat(&|c| &c.advantages),
            cat(&|c| &c.returns),
            cat(&|c| &c.values),
            obs_dim,
            dist,
            device,
        );
        self.seconds += start.elapsed().as_secs_f64();
        batch
    }
}

/// The batch of GAE rollouts given all at once (in-process training), their rewards
/// scaled by `reward_scaler` when there is one.
pub fn build_gae_batch(
    policy: &Policy,
    segments: &[Segment<'_>],
    cfg: &PpoConfig,
    mut reward_scaler: Option<&mut RewardScaler>,
) -> Result<Batch, PolicyError> {
    let mut b = BatchBuilder::default();
    for (k, s) in segments.iter().enumerate() {
        b.push(
            policy,
            s,
            (0, k as u64),
            cfg,
            false,
            reward_scaler.as_deref_mut(),
        )?;
    }
    b.finish(policy.arch().obs_dim, policy.arch().action, policy.device())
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
        episode.num_envs(),
        1,
        "the tutorial's batch is one episode of one environment"
    );
    let d = policy.arch().obs_dim;
    let t_len = episode.num_steps();
    let data = &episode.data;
    let mut returns = advantage::discounted_returns(data.rewards, cfg.discount_factor);
    advantage::normalize(&mut returns);
    let advantages = advantage::tutorial_advantages(&returns, data.behavior_values);
    finish(
        data.observations[..t_len * d].to_vec(),
        data.actions,
        data.behavior_log_probs.to_vec(),
        advantages,
        returns,
        data.behavior_values.to_vec(),
        d,
        policy.arch().action,
        policy.device(),
    )
}

#[allow(clippy::too_many_arguments)]
fn finish(
    obs: Vec<f32>,
    actions: &[f32],
    logp: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    values: Vec<f32>,
    d: usize,
    dist: ActionDistribution,
    device: tch::Device,
) -> Result<Batch, PolicyError> {
    let n = logp.len();
    let actions = match dist {
        ActionDistribution::Categorical { .. } => {
            let indices: Vec<i64> = actions.iter().map(|&a| a as i64).collect();
            Tensor::f_from_slice(&indices)?.f_to_device(device)?
        }
        ActionDistribution::DiagGaussian { action_dim } => {
            tensor(actions, device)?.f_view([n as i64, action_dim as i64])?
        }
    };
    Ok(Batch {
        explained_variance: explained_variance(&values, &returns),
        obs: tensor(&obs, device)?.f_view([n as i64, d as i64])?,
        actions,
        behavior_log_probs: tensor(&logp, device)?,
        advantages: tensor(&advantages, device)?,
        returns: tensor(&returns, device)?,
        values: tensor(&values, device)?,
        len: n,
    })
}
