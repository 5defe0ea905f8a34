//! Evaluation: the greedy policy (dropout off; the most probable action, or the Gaussian's
//! mean clipped to the action space) over N fresh episodes, stepped together (only those
//! still running), given up on once the threshold is out of reach, and optionally shared
//! out among threads (the background evaluator's confirmation).

use proxima_envs::VecEnv;
use proxima_policy::ActingPolicy;
use proxima_rollout::ActionStepper;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};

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
/// the threshold even if every unfinished episode ended with the best return it can still
/// get ([`best_final_return`]: its return so far plus the most the remaining steps can add,
/// at most the environment's highest return), and reports `complete = false` with the
/// returns of the episodes that finished. That keeps evaluations of early, weak policies
/// short without changing any "solved" decision: on Acrobot-v1 (rewards -1 or 0) an
/// evaluation of a policy that never swings up stops after ~100 steps instead of 500.
pub fn evaluate_greedy<P: ActingPolicy>(
    policy: P,
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
) -> Result<EvalResult, String> {
    let envs = VecEnv::new(env_id, episodes).map_err(|e| e.to_string())?;
    let bests = [starting_bound(&envs)];
    let give_up = give_up_below.map(|threshold| GiveUp {
        threshold,
        episodes,
        bests: &bests,
        part: 0,
    });
    Ok(combine(vec![play_greedy(
        policy,
        envs,
        seed,
        give_up.as_ref(),
    )?]))
}

/// [`evaluate_greedy`] with the episodes shared out among `policies` (copies of one
/// policy), each part on a thread of its own (the first on the calling thread): the same
/// returns, in the same order, in a fraction of the time when cores are free. An early stop
/// looks at every part's best possible returns together, so it stops exactly where the
/// whole evaluation can no longer reach the threshold (within one step of each part).
pub fn evaluate_greedy_split<P: ActingPolicy + Send>(
    policies: &mut [P],
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
) -> Result<EvalResult, String> {
    let parts = policies.len().clamp(1, episodes.max(1));
    // Part k plays episodes [starts[k], starts[k + 1]).
    let starts: Vec<usize> = (0..=parts).map(|k| k * episodes / parts).collect();
    // Every part's environments are built here, before any part plays, so that each part's
    // bound holds from the first step whatever order the threads run in (a part still
    // unbuilt would leave the others nothing to give up on).
    let part_envs: Vec<VecEnv> = starts
        .windows(2)
        .map(|w| VecEnv::new(env_id, w[1] - w[0]).map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let bests: Vec<AtomicU64> = part_envs.iter().map(starting_bound).collect();
    let give_up = |part| {
        give_up_below.map(|threshold| GiveUp {
            threshold,
            episodes,
            bests: &bests,
            part,
        })
    };
    let results: Vec<Result<Part, String>> = std::thread::scope(|s| {
        let mut rest = policies.iter_mut().zip(part_envs);
        let (first, first_envs) = rest.next().expect("at least one policy");
        let handles: Vec<_> = rest
            .enumerate()
            .map(|(k, (policy, envs))| {
                let part_seed = seed + starts[k + 1] as u64;
                let give_up = give_up(k + 1);
                s.spawn(move || play_greedy(policy, envs, part_seed, give_up.as_ref()))
            })
            .collect();
        let mut results = vec![play_greedy(first, first_envs, seed, give_up(0).as_ref())];
        for h in handles {
            results.push(
                h.join()
                    .unwrap_or_else(|_| Err("an evaluation thread panicked".into())),
            );
        }
        results
    });
    Ok(combine(results.into_iter().collect::<Result<_, _>>()?))
}

/// The highest sum of returns the episodes `envs` will play can reach before any has
/// started (f64 bits).
fn starting_bound(envs: &VecEnv) -> AtomicU64 {
    let best = best_final_return(envs.spec(), 0.0, 0);
    AtomicU64::new((envs.num_envs() as f64 * best).to_bits())
}

/// The early stop of one part of an evaluation: every part's highest reachable sum of
/// returns (f64 bits), each written by its part only, and never rising (a step adds at most what the bound allowed for it), so a part that
/// reads another's older value reads a bound that still holds.
struct GiveUp<'a> {
    threshold: f64,
    /// Episodes of the whole evaluation.
    episodes: usize,
    bests: &'a [AtomicU64],
    part: usize,
}

impl GiveUp<'_> {
    /// Records this part's highest reachable sum; whether the whole evaluation's mean can
    /// no longer reach the threshold.
    fn hopeless(&self, best_here: f64) -> bool {
        self.bests[self.part].store(best_here.to_bits(), Ordering::Relaxed);
        let best: f64 = self
            .bests
            .iter()
            .map(|b| f64::from_bits(b.load(Ordering::Relaxed)))
            .sum();
        best / (self.episodes as f64) < self.threshold
    }
}

/// The returns of one part of an evaluation: `None` for an episode that was still running
/// when the evaluation gave up.
struct Part {
    returns: Vec<Option<f64>>,
}

/// One evaluation's result from its parts, in episode order: complete when every episode
/// finished, else the returns of those that did.
fn combine(parts: Vec<Part>) -> EvalResult {
    let all: Vec<Option<f64>> = parts.into_iter().flat_map(|p| p.returns).collect();
    let complete = all.iter().all(Option::is_some);
    EvalResult::from_returns(all.into_iter().flatten().collect(), complete)
}

/// Plays one greedy episode on each of `envs` (episode i seeded with `seed + i`) until all have
/// finished or `give_up` finds the evaluation hopeless.
fn play_greedy<P: ActingPolicy>(
    mut policy: P,
    mut envs: VecEnv,
    seed: u64,
    give_up: Option<&GiveUp<'_>>,
) -> Result<Part, String> {
    let episodes = envs.num_envs();
    let dist = policy.arch().action;
    let mut stepper = ActionStepper::new(dist, &envs.spec().action_space, episodes)?;
    let spec = envs.spec().clone();
    envs.reset(Some(seed));
    let mut returns = vec![None; episodes];
    let mut finished_sum = 0.0;
    let (p, a) = (dist.param_dim(), dist.action_dim());
    let mut params = vec![0f32; episodes * p];
    let mut values = vec![0f32; episodes];
    let mut actions = vec![0f32; episodes * a];
    // Each env plays one episode: `episode[j]` is the episode env j plays. An env whose
    // episode ended is dropped from `envs`, so only the episodes still running are stepped
    // and go through the network (an evaluation lasts as long as its longest episode, up to
    // the time limit, and most end long before).
    let mut episode: Vec<usize> = (0..episodes).collect();
    let mut keep = vec![true; episodes];
    while !episode.is_empty() {
        let k = episode.len();
        policy
            .act_params(
                envs.observations(),
                k,
                &mut params[..k * p],
                &mut values[..k],
            )
            .map_err(|e| e.to_string())?;
        for (row, action) in params.chunks_exact(p).zip(actions.chunks_exact_mut(a)) {
            dist.greedy(row, action);
        }
        stepper
            .step(&mut envs, &actions[..k * a])
            .map_err(|e| e.to_string())?;
        if !envs.finished_episodes().is_empty() {
            keep[..k].fill(true);
            for ep in envs.finished_episodes() {
                keep[ep.env_index] = false;
                returns[episode[ep.env_index]] = Some(ep.episode_return);
                finished_sum += ep.episode_return;
            }
            envs.keep_only(&keep[..k]);
            let mut flags = keep.iter();
            episode.retain(|_| *flags.next().unwrap_or(&false));
        }
        if let (Some(g), false) = (give_up, episode.is_empty()) {
            let so_far = envs.returns_so_far();
            let unfinished_best: f64 = (0..episode.len())
                .map(|j| best_final_return(&spec, so_far[j], envs.elapsed_steps(j)))
                .sum();
            if g.hopeless(finished_sum + unfinished_best) {
                break;
            }
        }
    }
    Ok(Part { returns })
}

/// The highest return an unfinished episode of `spec`'s environment can end with, given its
/// return `so_far` after `elapsed` steps: each remaining step (up to the time limit) adds at
/// most the highest reward, and nothing when that is negative (the episode may end at
/// once); no episode exceeds the environment's highest return. On CartPole-v1 (reward 1)
/// that is 500 whatever the episode did; on Acrobot-v1, MountainCar-v0 and Pendulum-v1
/// (no positive reward) it is the return so far.
pub fn best_final_return(spec: &proxima_envs::EnvSpec, so_far: f64, elapsed: u32) -> f64 {
    let steps_left = spec.max_episode_steps.saturating_sub(elapsed);
    let gain = match steps_left {
        0 => 0.0,
        n => n as f64 * spec.reward_range.1.max(0.0),
    };
    (so_far + gain).min(spec.max_episode_return)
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
    let result = evaluate_greedy(&mut *policy, env_id, episodes, seed, give_up_below)?;
    with_confirmation(result, seed, threshold, confirm, |n, s| {
        evaluate_greedy(&mut *policy, env_id, n, s, Some(threshold))
    })
}

/// [`evaluate_solved`] with the confirmation's episodes shared out among `policies`
/// (copies of one policy, each on a thread of its own: [`evaluate_greedy_split`]). The first
/// evaluation runs on `policies[0]` alone: in a run it overlaps the learner's next update,
/// while the confirmation is waited for.
pub fn evaluate_solved_split<P: ActingPolicy + Send>(
    policies: &mut [P],
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
    threshold: f64,
    confirm: usize,
) -> Result<EvalResult, String> {
    let first = policies.first_mut().ok_or("an evaluation needs a policy")?;
    let result = evaluate_greedy(first, env_id, episodes, seed, give_up_below)?;
    with_confirmation(result, seed, threshold, confirm, |n, s| {
        evaluate_greedy_split(policies, env_id, n, s, Some(threshold))
    })
}

/// `result` with the mean of its confirmation (`confirm` episodes played by `play` from a
/// seed far from the first evaluation's) when it reached `threshold` and one is asked for.
fn with_confirmation(
    mut result: EvalResult,
    seed: u64,
    threshold: f64,
    confirm: usize,
    play: impl FnOnce(usize, u64) -> Result<EvalResult, String>,
) -> Result<EvalResult, String> {
    if confirm > 0 && result.solved(threshold) {
        let c = play(confirm, seed ^ (1 << 62))?;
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
    use proxima_policy::{
        ActionDistribution, Activation, HostPolicy, InitScheme, PolicyArch, PolicyError,
    };

    /// A host policy that counts the rows it was asked to act on, and its calls.
    struct Counting {
        policy: HostPolicy,
        rows: usize,
        calls: usize,
    }

    impl ActingPolicy for Counting {
        fn arch(&self) -> &PolicyArch {
            self.policy.arch()
        }
        fn act(
            &mut self,
            obs: &[f32],
            n: usize,
            train: bool,
            params_out: &mut [f32],
            values_out: &mut [f32],
        ) -> Result<(), PolicyError> {
            self.rows += n;
            self.calls += 1;
            self.policy.act(obs, n, train, params_out, values_out)
        }
    }

    /// A policy for `obs_dim` observations and `num_actions` actions whose weights are
    /// `scale` times a fixed pseudo-random pattern (0: all zero).
    fn policy(obs_dim: usize, num_actions: usize, scale: f32) -> Counting {
        let arch = PolicyArch {
            obs_dim,
            action: ActionDistribution::Categorical { num_actions },
            hidden: 8,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let mut policy = HostPolicy::new(&arch).unwrap();
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let flat: Vec<f32> = (0..arch.num_params())
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                scale * ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5)
            })
            .collect();
        policy.load_flat(&flat).unwrap();
        Counting {
            policy,
            rows: 0,
            calls: 0,
        }
    }

    /// Episodes played together give each episode's return alone, and only the episodes
    /// still running go through the network: the rows acted on are the episodes' lengths.
    #[test]
    fn many_episodes_at_once_equal_each_alone_and_only_running_ones_act() {
        let mut p = policy(4, 2, 4.0);
        let together = evaluate_greedy(&mut p, "CartPole-v1", 12, 30, None).unwrap();
        assert!(together.complete);
        let lengths: f64 = together.returns.iter().sum(); // CartPole: return = length
        assert_eq!(p.rows as f64, lengths);
        let longest = together.returns.iter().copied().fold(0.0, f64::max);
        assert_eq!(p.calls as f64, longest);
        assert!(
            together.min < together.max,
            "the test needs episodes of different lengths: {together:?}"
        );
        for (i, r) in together.returns.iter().enumerate() {
            let alone = evaluate_greedy(&mut p, "CartPole-v1", 1, 30 + i as u64, None).unwrap();
            assert_eq!(alone.returns, vec![*r], "episode {i}");
        }
    }

    /// Acrobot's rewards are -1 or 0, so an episode still running after t steps ends at -t
    /// or below: a policy that never swings up is given up after 101 steps against -100
    /// (the environment's highest return, 0, alone would have played all 500).
    #[test]
    fn a_hopeless_acrobot_evaluation_stops_once_the_threshold_is_out_of_reach() {
        let mut p = policy(6, 3, 0.0);
        let full = evaluate_greedy(&mut p, "Acrobot-v1", 100, 5, None).unwrap();
        assert!(full.complete && full.max == -500.0, "{full:?}");
        p.calls = 0;
        let given_up = evaluate_greedy(&mut p, "Acrobot-v1", 100, 5, Some(-100.0)).unwrap();
        assert!(!given_up.complete && given_up.returns.is_empty());
        assert_eq!(p.calls, 101);
        // Just reachable: -500 is the mean, so nothing may stop it early.
        let reachable = evaluate_greedy(&mut p, "Acrobot-v1", 100, 5, Some(-500.0)).unwrap();
        assert_eq!(reachable, full);
    }

    /// Shared out among threads, an evaluation gives the same returns in the same order;
    /// a hopeless one is given up on by every part, on the bound of all parts together.
    #[test]
    fn an_evaluation_shared_out_among_threads_is_the_same_evaluation() {
        let alone = evaluate_greedy(&mut policy(4, 2, 4.0), "CartPole-v1", 13, 30, None).unwrap();
        let mut copies: Vec<Counting> = (0..3).map(|_| policy(4, 2, 4.0)).collect();
        let split = evaluate_greedy_split(&mut copies, "CartPole-v1", 13, 30, None).unwrap();
        assert_eq!(split, alone);
        // 4 + 4 + 5 episodes: each copy played its share.
        assert!(copies.iter().all(|c| c.calls > 0));
        let reached = evaluate_greedy_split(&mut copies, "CartPole-v1", 13, 30, Some(alone.mean));
        assert_eq!(reached.unwrap(), alone);

        let mut zero: Vec<Counting> = (0..3).map(|_| policy(6, 3, 0.0)).collect();
        let hopeless =
            evaluate_greedy_split(&mut zero, "Acrobot-v1", 100, 5, Some(-100.0)).unwrap();
        assert!(
            !hopeless.complete && hopeless.returns.is_empty(),
            "{hopeless:?}"
        );
        // A part of 33 episodes at -t each makes the mean -0.33 t even if the other parts
        // have not started: hopeless after 303 steps at the latest, in every part.
        for c in &zero {
            assert!(c.calls <= 304, "{}", c.calls);
        }
        // With one copy, the split evaluation is the plain one, step for step.
        let mut one = vec![policy(6, 3, 0.0)];
        evaluate_greedy_split(&mut one, "Acrobot-v1", 100, 5, Some(-100.0)).unwrap();
        assert_eq!(one[0].calls, 101);
    }

    /// A Gaussian policy on Pendulum-v1 (every episode runs to the time limit): the split
    /// evaluation is the plain one, and the early stop on the returns so far (no reward is
    /// positive) gives up on a threshold well above the mean before the episodes end.
    #[test]
    fn a_gaussian_evaluation_split_or_not_is_the_same() {
        let arch = PolicyArch {
            obs_dim: 3,
            action: ActionDistribution::DiagGaussian { action_dim: 1 },
            hidden: 8,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let mut p = HostPolicy::new(&arch).unwrap();
        let flat: Vec<f32> = (0..arch.num_params())
            .map(|i| ((i * 37 % 17) as f32 - 8.0) * 0.1)
            .collect();
        p.load_flat(&flat).unwrap();
        let alone = evaluate_greedy(&mut p.clone(), "Pendulum-v1", 9, 3, None).unwrap();
        let mut copies = vec![p.clone(), p.clone()];
        let split = evaluate_greedy_split(&mut copies, "Pendulum-v1", 9, 3, None).unwrap();
        assert_eq!(split, alone);
        // Every episode ends at step 200 together, each last step costing up to 16.3: a
        // threshold 50 above the mean is out of reach a few steps before the end.
        let above = evaluate_greedy(&mut p, "Pendulum-v1", 9, 3, Some(alone.mean + 50.0)).unwrap();
        assert!(!above.complete && above.returns.is_empty(), "{above:?}");
    }

    #[test]
    fn best_final_returns_by_hand() {
        let spec = |id| proxima_envs::make(id).unwrap().spec().clone();
        // CartPole: 1 per step up to 500.
        assert_eq!(best_final_return(&spec("CartPole-v1"), 10.0, 10), 500.0);
        // No positive reward: the return so far.
        assert_eq!(best_final_return(&spec("Acrobot-v1"), -37.0, 37), -37.0);
        assert_eq!(best_final_return(&spec("MountainCar-v0"), -37.0, 37), -37.0);
        assert_eq!(best_final_return(&spec("Pendulum-v1"), -812.5, 40), -812.5);
        // The goal's 100 once at most.
        let mcc = spec("MountainCarContinuous-v0");
        assert_eq!(best_final_return(&mcc, -3.0, 10), 100.0);
        // At the time limit nothing more comes.
        assert_eq!(best_final_return(&mcc, -3.0, mcc.max_episode_steps), -3.0);
    }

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
