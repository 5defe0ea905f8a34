//! Reward scaling by the running standard deviation of the discounted return, what
//! Stable-Baselines3's `VecNormalize(norm_reward=True)` and CleanRL's `NormalizeReward` do:
//! for every environment of every actor the discounted return `G <- gamma G + r` (back to 0
//! where an episode ended), its running variance over all of them, and each reward divided
//! by `sqrt(var + 1e-8)` and clipped to `[-10, 10]`.
//!
//! The statistics live in the learner (actors send raw rewards, so training returns and
//! evaluations stay in the environment's units) and are saved in the checkpoint. The
//! per-environment returns follow each actor's rollouts in the order they are trained on.

use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Scaled rewards are clipped to `[-REWARD_CLIP, REWARD_CLIP]`.
pub const REWARD_CLIP: f32 = 10.0;
const EPSILON: f64 = 1e-8;

/// The running statistics of the discounted return, and the returns in progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub mean: f64,
    pub var: f64,
    pub count: f64,
    /// Discounted return of each environment of each actor so far (not saved: a resumed
    /// run starts them again at 0).
    #[serde(skip)]
    returns: HashMap<u32, Vec<f64>>,
}

impl Default for RewardScaler {
    fn default() -> Self {
        Self {
            mean: 0.0,
            var: 1.0,
            count: 1e-4,
            returns: HashMap::new(),
        }
    }
}

impl RewardScaler {
    /// Scales the rewards of one rollout of `actor` (`[T * E]` row-major `[t][env]`, with its
    /// `terminated` and `truncated` flags) into `out`: the rollout's discounted returns enter
    /// the statistics first, then every reward is divided by their standard deviation.
    pub fn scale(
        &mut self,
        actor: u32,
        num_envs: usize,
        rewards: &[f32],
        terminated: &[f32],
        truncated: &[f32],
        gamma: f64,
        out: &mut Vec<f32>,
    ) {
        let returns = self
            .returns
            .entry(actor)
            .or_insert_with(|| vec![0.0; num_envs]);
        returns.resize(num_envs, 0.0);
        let mut seen = Vec::with_capacity(rewards.len());
        for (i, &r) in rewards.iter().enumerate() {
            let env = i % num_envs;
            returns[env] = returns[env] * gamma + r as f64;
            seen.push(returns[env]);
            if terminated[i] > 0.5 || truncated[i] > 0.5 {
                returns[env] = 0.0;
            }
        }
        self.update(&seen);
        let std = (self.var + EPSILON).sqrt();
        out.clear();
        out.extend(
            rewards
                .iter()
                .map(|&r| ((r as f64 / std) as f32).clamp(-REWARD_CLIP, REWARD_CLIP)),
        );
    }

    /// The parallel update of mean, variance and count with a batch of values.
    fn update(&mut self, xs: &[f64]) {
        if xs.is_empty() {
            return;
        }
        let n = xs.len() as f64;
        let batch_mean = xs.iter().sum::<f64>() / n;
        let batch_var = xs.iter().map(|x| (x - batch_mean).powi(2)).sum::<f64>() / n;
        let total = self.count + n;
        let delta = batch_mean - self.mean;
        self.mean += delta * n / total;
        let m2 = self.var * self.count + batch_var * n + delta * delta * self.count * n / total;
        self.var = m2 / total;
        self.count = total;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One environment, rewards 1, 1 with gamma 0.5: returns 1 and 1.5; mean 1.25, variance
    /// 0.0625 (the prior's weight 1e-4 is negligible at this precision), so the rewards are
    /// divided by sqrt(0.0625 + 1e-8) ~ 0.25.
    #[test]
    fn statistics_and_scaling_by_hand() {
        let mut s = RewardScaler::default();
        let mut out = Vec::new();
        s.scale(0, 1, &[1.0, 1.0], &[0.0, 0.0], &[0.0, 0.0], 0.5, &mut out);
        assert!((s.mean - 1.25).abs() < 1e-3, "{}", s.mean);
        assert!((s.var - 0.0625).abs() < 1e-3, "{}", s.var);
        assert!((out[0] - 4.0).abs() < 0.01, "{out:?}");
        // Clipped at 10: statistics of a million returns of variance 1e-4 barely move for
        // one more, and 100 / 0.01 is far beyond the clip.
        let mut settled = RewardScaler {
            mean: 0.0,
            var: 1e-4,
            count: 1e6,
            ..RewardScaler::default()
        };
        settled.scale(1, 1, &[100.0], &[0.0], &[0.0], 0.5, &mut out);
        assert_eq!(out[0], REWARD_CLIP);
        settled.scale(2, 1, &[-100.0], &[0.0], &[0.0], 0.5, &mut out);
        assert_eq!(out[0], -REWARD_CLIP);
    }

    /// The return restarts after an episode ends, per environment.
    #[test]
    fn returns_restart_after_an_episode() {
        let mut s = RewardScaler::default();
        let mut out = Vec::new();
        // Two envs; env 0 ends at t = 0.
        s.scale(
            0,
            2,
            &[1.0, 1.0, 1.0, 1.0],
            &[1.0, 0.0, 0.0, 0.0],
            &[0.0; 4],
            1.0,
            &mut out,
        );
        assert_eq!(s.returns[&0], vec![1.0, 2.0]);
    }
}
