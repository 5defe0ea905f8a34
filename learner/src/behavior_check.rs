//! The learner's check of what an actor says it computed when it acted.
//!
//! A rollout's `behavior_log_prob` enters the PPO ratio `exp(log pi_new - log pi_behavior)`:
//! one finite but absurd value (-1000, -3e38) makes a ratio infinite and the update diverge,
//! and no range check can tell it from an honest one (any log-probability <= 0 can occur).
//! What can tell it: the learner published the weights version that acted and can run it
//! again on the same observations and actions. A rollout whose log-probabilities disagree
//! with that beyond float rounding was not produced by the policy it names, and is rejected
//! ([`proxima_protocol::Rejection::BehaviorMismatch`]).
//!
//! For the current version the learner's own forward pass (which the batch builder runs on
//! every rollout anyway) supplies the logits; for older versions (`max_policy_lag > 0`)
//! [`RecentPolicies`] keeps a host copy of each of the last versions. Acting with dropout
//! is random, so it cannot be replayed: with dropout the check is off and the update's
//! skip of non-finite gradient steps is the remaining guard.

use proxima_policy::{ActionDistribution, HostPolicy, PolicyArch, PolicyError};
use std::collections::VecDeque;

/// Largest accepted difference between a sent and a recomputed log-probability: float
/// rounding between two implementations of the same forward pass (libtorch's and the host
/// evaluator's, or two CPUs) is below 1e-4 here; a wrong one is off by far more.
pub const LOG_PROB_TOLERANCE: f32 = 1e-2;

/// Whether every `behavior_log_probs[i]` is the log-probability of `actions` row `i` under
/// the distribution with parameters `params` row `i`, within [`LOG_PROB_TOLERANCE`]
/// (absolute, plus 1e-4 relative for very unlikely actions). `params` is
/// `[n * param_dim]`, `actions` `[n * action_dim]`, `behavior_log_probs` `[n]`. A discrete
/// action outside the distribution's range fails.
pub fn log_probs_match(
    dist: ActionDistribution,
    params: &[f32],
    actions: &[f32],
    behavior_log_probs: &[f32],
) -> bool {
    let (p, a) = (dist.param_dim(), dist.action_dim());
    params
        .chunks_exact(p)
        .zip(actions.chunks_exact(a).zip(behavior_log_probs))
        .all(|(row, (action, &sent))| {
            if let ActionDistribution::Categorical { num_actions } = dist {
                if !(0.0..num_actions as f32).contains(&action[0]) {
                    return false;
                }
            }
            let own = dist.log_prob(row, action);
            (sent - own).abs() <= LOG_PROB_TOLERANCE + 1e-4 * own.abs()
        })
}

/// Host copies of the last few published weights versions, to recompute the log-probs of
/// rollouts acted by a version older than the current one.
pub struct RecentPolicies {
    arch: PolicyArch,
    /// `(version, policy)`, oldest first; at most `keep` of them.
    kept: VecDeque<(u64, HostPolicy)>,
    keep: usize,
    params: Vec<f32>,
    values: Vec<f32>,
}

impl RecentPolicies {
    /// Keeps the last `keep` versions (`max_policy_lag`; 0 keeps none).
    pub fn new(arch: &PolicyArch, keep: usize) -> Self {
        Self {
            arch: arch.clone(),
            kept: VecDeque::with_capacity(keep + 1),
            keep,
            params: Vec::new(),
            values: Vec::new(),
        }
    }

    /// Records the weights of `version` (`[num_params]`, layout order) as just published.
    pub fn publish(&mut self, version: u64, weights: &[f32]) -> Result<(), PolicyError> {
        if self.keep == 0 {
            return Ok(());
        }
        let mut policy = if self.kept.len() >= self.keep {
            self.kept.pop_front().expect("non-empty").1
        } else {
            HostPolicy::new(&self.arch)?
        };
        policy.load_flat(weights)?;
        self.kept.push_back((version, policy));
        Ok(())
    }

    /// Whether `behavior_log_probs` (`[n]`) are those of `version` on `obs` (`[n * obs_dim]`)
    /// and `actions`; `None` when that version is no longer kept.
    pub fn matches(
        &mut self,
        version: u64,
        obs: &[f32],
        actions: &[f32],
        behavior_log_probs: &[f32],
    ) -> Option<bool> {
        let n = behavior_log_probs.len();
        let dist = self.arch.action;
        let policy = &mut self.kept.iter_mut().find(|(v, _)| *v == version)?.1;
        self.params.resize(n * dist.param_dim(), 0.0);
        self.values.resize(n, 0.0);
        policy.infer(obs, n, false, &mut self.params, &mut self.values);
        Some(log_probs_match(
            dist,
            &self.params,
            actions,
            behavior_log_probs,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_probs_by_hand() {
        let _rng = crate::test_rng::exclusive();
        // Logits [0, ln 3]: probabilities 1/4 and 3/4.
        let c = ActionDistribution::Categorical { num_actions: 2 };
        let logits = [0.0, 3f32.ln()];
        let (lp0, lp1) = (0.25f32.ln(), 0.75f32.ln());
        assert!(log_probs_match(c, &logits, &[0.0], &[lp0]));
        assert!(log_probs_match(c, &logits, &[1.0], &[lp1]));
        assert!(log_probs_match(c, &logits, &[1.0], &[lp1 + 0.005]));
        // The other action's log-prob, an absurd one, one slightly off.
        assert!(!log_probs_match(c, &logits, &[1.0], &[lp0]));
        assert!(!log_probs_match(c, &logits, &[1.0], &[-1000.0]));
        assert!(!log_probs_match(c, &logits, &[1.0], &[-3e38]));
        assert!(!log_probs_match(c, &logits, &[1.0], &[lp1 - 0.05]));
        // An action outside the logits.
        assert!(!log_probs_match(c, &logits, &[2.0], &[lp1]));
        // Gaussian N(0, 1) at a = 1: -1/2 - ln(2 pi)/2; a positive density log is fine.
        let g = ActionDistribution::DiagGaussian { action_dim: 1 };
        let lp = -0.5 - 0.918_938_5;
        assert!(log_probs_match(g, &[0.0, 0.0], &[1.0], &[lp]));
        assert!(!log_probs_match(g, &[0.0, 0.0], &[1.0], &[lp + 1.0]));
        assert!(log_probs_match(
            g,
            &[0.0, -3.0],
            &[0.0],
            &[3.0 - 0.918_938_5]
        ));
    }

    #[test]
    fn recent_versions_are_replayed_and_old_ones_forgotten() {
        let _rng = crate::test_rng::exclusive();
        let arch = PolicyArch {
            obs_dim: 2,
            action: proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
            hidden: 4,
            activation: proxima_policy::Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: proxima_policy::InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let mut recent = RecentPolicies::new(&arch, 2);
        let zeros = vec![0f32; arch.num_params()];
        for v in 1..=3 {
            recent.publish(v, &zeros).unwrap();
        }
        // Zero weights: equal logits, every action has probability 1/2.
        let half = 0.5f32.ln();
        let obs = [0.3, -0.2, 1.0, 2.0];
        assert_eq!(
            recent.matches(3, &obs, &[0.0, 1.0], &[half, half]),
            Some(true)
        );
        assert_eq!(
            recent.matches(2, &obs, &[0.0, 1.0], &[half, -7.0]),
            Some(false)
        );
        assert_eq!(recent.matches(1, &obs, &[0.0, 1.0], &[half, half]), None);
    }
}
