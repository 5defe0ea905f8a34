//! Evaluation: the greedy policy (dropout off; the most probable action, or the Gaussian's
//! mean clipped to the action space) over N fresh episodes, stepped together.

use proxima_envs::{EnvSpec, VecEnv};
use proxima_policy::ActingPolicy;
use proxima_rollout::ActionStepper;
use serde::{Deserialize, Serialize};

/// Returns of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Return of each episode that finished (all of them unless the evaluation gave up).
    pub returns: Vec<f64>,
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// False when the evaluation stopped early because the threshold could no longer be
    /// reached; `mean` is then the mean of the episodes that finished (the shorter ones of
    /// the evaluation, so below the true mean), NaN when none had.
    pub complete: bool,
    /// Mean of the confirmation on further fresh episodes, run when this evaluation reached
    /// the threshold and confirmation is asked for (see [`evaluate_solved`]); NaN when that
    /// confirmation stopped early below the threshold.
    #[serde(default)]
    pub confirm_mean: Option<f64>,
}

impl EvalResult {
    /// Statistics of `returns`; a mean of no episodes is NaN.
    pub(crate) fn from_returns(returns: Vec<f64>, complete: bool) -> Self {
        let n = returns.len().max(1) as f64;
        let mean = if returns.is_empty() {
            f64::NAN
        } else {
            returns.iter().sum::<f64>() / n
        };
        let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        let min = returns.iter().copied().fold(f64::INFINITY, f64::min);
        let max = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Self {
            returns,
            mean,
            std,
            min,
            max,
            complete,
            confirm_mean: None,
        }
    }

    /// The project's definition of solved: a complete evaluation averaging at least
    /// `threshold`, and its confirmation too when there is one.
    pub fn solved(&self, threshold: f64) -> bool {
        self.complete && self.mean >= threshold && self.confirm_mean.is_none_or(|c| c >= threshold)
    }
}

/// Plays `episodes` fresh greedy episodes of `env_id` at once (episode i seeded with
/// `seed + i`) and returns their returns.
///
/// With `give_up_below = Some(threshold)`, stops as soon as the mean can no longer reach
/// the threshold even if every unfinished episode reached the highest return still open to
/// it, and reports `complete = false` with the returns of the episodes that finished. That
/// keeps evaluations of early, weak policies short without changing any "solved" decision.
/// The highest return open to an unfinished episode is the environment's highest return
/// (`EnvSpec::max_episode_return`), or less: its return so far plus its steps left to the
/// time limit at the highest reward one step can give (`EnvSpec::reward_range`). Where
/// rewards are never positive (Pendulum-v1, Acrobot-v1) that is the return so far, which is
/// what lets an evaluation of a weak Pendulum policy stop early at all: its episodes all
/// end together at the time limit, so none has finished before the last step.
pub fn evaluate_greedy<P: ActingPolicy>(
    mut policy: P,
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
) -> Result<EvalResult, String> {
    let mut envs = VecEnv::new(env_id, episodes).map_err(|e| e.to_string())?;
    let dist = policy.arch().action;
    let mut stepper = ActionStepper::new(dist, &envs.spec().action_space, episodes)?;
    let spec = envs.spec().clone();
    envs.reset(Some(seed));
    let mut done = vec![false; episodes];
    // Returns so far of the unfinished episodes, final returns of the finished ones.
    let mut returns = vec![0f64; episodes];
    let mut steps = 0u32;
    let mut remaining = episodes;
    let mut finished_sum = 0.0;
    let (p, a) = (dist.param_dim(), dist.action_dim());
    let mut params = vec![0f32; episodes * p];
    let mut values = vec![0f32; episodes];
    let mut actions = vec![0f32; episodes * a];
    while remaining > 0 {
        policy
            .act_params(envs.observations(), episodes, &mut params, &mut values)
            .map_err(|e| e.to_string())?;
        for (row, action) in params.chunks_exact(p).zip(actions.chunks_exact_mut(a)) {
            dist.greedy(row, action);
        }
        stepper
            .step(&mut envs, &actions)
            .map_err(|e| e.to_string())?;
        steps += 1;
        if give_up_below.is_some() {
            for ((r, &d), reward) in returns.iter_mut().zip(&done).zip(envs.rewards_f64().iter()) {
                if !d {
                    *r += reward;
                }
            }
        }
        for ep in envs.finished_episodes() {
            if !done[ep.env_index] {
                done[ep.env_index] = true;
                returns[ep.env_index] = ep.episode_return;
                finished_sum += ep.episode_return;
                remaining -= 1;
            }
        }
        if let Some(threshold) = give_up_below {
            let open: f64 = returns
                .iter()
                .zip(&done)
                .filter(|(_, &d)| !d)
                .map(|(&so_far, _)| best_open_return(&spec, so_far, steps))
                .sum();
            let best_possible = (finished_sum + open) / episodes as f64;
            if remaining > 0 && best_possible < threshold {
                let got: Vec<f64> = returns
                    .iter()
                    .zip(&done)
                    .filter(|(_, &d)| d)
                    .map(|(r, _)| *r)
                    .collect();
                return Ok(EvalResult::from_returns(got, false));
            }
        }
    }
    Ok(EvalResult::from_returns(returns, true))
}

/// The highest final return an unfinished episode of `spec` can still reach after `steps`
/// steps with `so_far`: the environment's highest return, or its return so far plus the
/// steps left to the time limit at the highest reward of one step, whichever is lower.
fn best_open_return(spec: &EnvSpec, so_far: f64, steps: u32) -> f64 {
    let steps_left = spec.max_episode_steps.saturating_sub(steps) as f64;
    // `min` keeps the finite side where an unbounded reward makes the sum NaN (0 x inf).
    spec.max_episode_return
        .min(so_far + steps_left * spec.reward_range.1)
}

/// [`evaluate_greedy`] over `episodes`, and when that reaches `threshold` and `confirm`
/// is not 0, a confirmation over `confirm` further fresh episodes that must reach it too.
///
/// Why: a run evaluates after every update, and a policy whose true mean is a little under
/// the threshold passes one 100-episode evaluation now and then (its mean varies by about
/// 4 between evaluations); stopping at such a lucky pass leaves a policy that fails an
/// independent check. The confirmation makes that rare at the cost of one more evaluation
/// at the end.
pub fn evaluate_solved<P: ActingPolicy>(
    policy: &mut P,
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
    threshold: f64,
    confirm: usize,
) -> Result<EvalResult, String> {
    let mut result = evaluate_greedy(&mut *policy, env_id, episodes, seed, give_up_below)?;
    if confirm > 0 && result.solved(threshold) {
        // Seeds far from the first evaluation's.
        let c = evaluate_greedy(
            &mut *policy,
            env_id,
            confirm,
            seed ^ (1 << 62),
            Some(threshold),
        )?;
        result.confirm_mean = Some(if c.complete { c.mean } else { f64::NAN });
    }
    Ok(result)
}

/// The tutorial's criterion: the mean of the last `n_trials` values, skipping NaN (an
/// evaluation that gave up early); NaN when there is none.
pub fn rolling_mean(xs: &[f64], n_trials: usize) -> f64 {
    let tail = &xs[xs.len().saturating_sub(n_trials)..];
    let (sum, n) = tail
        .iter()
        .filter(|x| !x.is_nan())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        return f64::NAN;
    }
    sum / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use proxima_policy::{ActionDistribution, Activation, HostPolicy, InitScheme, PolicyArch};

    /// A host policy of zero weights: the most probable action 0 (CartPole: always push
    /// left), or the Gaussian's mean 0 (Pendulum: no torque, a weak policy).
    fn zero_policy(obs_dim: usize, action: ActionDistribution) -> HostPolicy {
        HostPolicy::new(&PolicyArch {
            obs_dim,
            action,
            hidden: 8,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
        })
        .unwrap()
    }

    fn pendulum() -> HostPolicy {
        zero_policy(3, ActionDistribution::DiagGaussian { action_dim: 1 })
    }

    /// The bound by hand, per environment: rewards never positive (Pendulum: the return so
    /// far; MountainCar: -1 a step, so 150 steps left take 150 more), a reward per step
    /// (CartPole: the highest return), a goal reward (MountainCarContinuous: the highest
    /// return).
    #[test]
    fn best_open_return_by_hand() {
        let spec = |id: &str| proxima_envs::make(id).unwrap().spec().clone();
        assert_eq!(best_open_return(&spec("Pendulum-v1"), -300.5, 50), -300.5);
        assert_eq!(best_open_return(&spec("Acrobot-v1"), -40.0, 40), -40.0);
        assert_eq!(best_open_return(&spec("MountainCar-v0"), -50.0, 50), -200.0);
        assert_eq!(best_open_return(&spec("CartPole-v1"), 20.0, 20), 500.0);
        assert_eq!(
            best_open_return(&spec("MountainCarContinuous-v0"), -5.0, 100),
            100.0
        );
    }

    /// Pendulum's episodes all end together at the time limit, so no bound on the
    /// unfinished episodes by the environment's highest return (0) could stop early; the
    /// return so far (its rewards are never positive) does, before any episode ended.
    #[test]
    fn a_weak_pendulum_policy_is_given_up_on_before_its_episodes_end() {
        let full = evaluate_greedy(pendulum(), "Pendulum-v1", 20, 7, None).unwrap();
        assert!(full.complete && full.returns.len() == 20);
        assert!(full.mean < -400.0, "not a weak policy: {}", full.mean);
        let early = evaluate_greedy(pendulum(), "Pendulum-v1", 20, 7, Some(-200.0)).unwrap();
        assert!(!early.complete && early.returns.is_empty(), "{early:?}");
    }

    /// Around the full evaluation's mean, for a task whose episodes end together
    /// (Pendulum) and one whose episodes end at different steps (CartPole): a threshold the
    /// mean reaches gets the complete evaluation with the same returns, one it misses is
    /// not solved; some of those evaluations did stop early.
    #[test]
    fn giving_up_never_changes_a_decision() {
        let mut gave_up = 0;
        let cases: [(&str, fn() -> HostPolicy); 2] = [
            ("Pendulum-v1", pendulum),
            ("CartPole-v1", || {
                zero_policy(4, ActionDistribution::Categorical { num_actions: 2 })
            }),
        ];
        for (id, make) in cases {
            let full = evaluate_greedy(make(), id, 30, 3, None).unwrap();
            let m = full.mean;
            for t in [m - 100.0, m - 1e-9, m, m + 1e-9, m + 1.0, m + 100.0] {
                let r = evaluate_greedy(make(), id, 30, 3, Some(t)).unwrap();
                if m >= t {
                    assert!(
                        r.complete && r.returns == full.returns,
                        "{id} at {t}: {r:?}"
                    );
                } else {
                    assert!(!r.solved(t), "{id} at {t}: {r:?}");
                }
                gave_up += !r.complete as u32;
            }
        }
        assert!(gave_up >= 2, "no evaluation stopped early ({gave_up})");
    }

    #[test]
    fn rolling_mean_by_hand() {
        assert_eq!(rolling_mean(&[1.0, 2.0, 3.0, 4.0], 2), 3.5);
        assert_eq!(rolling_mean(&[1.0, 2.0], 100), 1.5);
        assert!(rolling_mean(&[], 3).is_nan());
        assert_eq!(rolling_mean(&[1.0, f64::NAN, 3.0], 3), 2.0);
    }

    #[test]
    fn a_confirmation_below_the_threshold_is_not_solved() {
        let mut r = EvalResult::from_returns(vec![480.0, 480.0], true);
        assert!(r.solved(475.0));
        r.confirm_mean = Some(470.0);
        assert!(!r.solved(475.0));
        r.confirm_mean = Some(f64::NAN);
        assert!(!r.solved(475.0));
        r.confirm_mean = Some(476.0);
        assert!(r.solved(475.0));
    }

    #[test]
    fn stats_by_hand() {
        let r = EvalResult::from_returns(vec![2.0, 4.0], true);
        assert_eq!((r.mean, r.std, r.min, r.max), (3.0, 1.0, 2.0, 4.0));
        assert!(r.solved(3.0) && !r.solved(3.5));
        assert!(!EvalResult::from_returns(vec![500.0], false).solved(475.0));
        let none = EvalResult::from_returns(vec![], false);
        assert!(none.mean.is_nan() && !none.solved(0.0));
    }
}
