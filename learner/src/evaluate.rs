//! Evaluation: the greedy policy (dropout off; the most probable action, or the Gaussian's
//! mean clipped to the action space) over N fresh episodes, stepped together.

use proxima_envs::VecEnv;
use proxima_policy::ActingPolicy;
use proxima_rollout::ActionStepper;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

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
/// the threshold even if every unfinished episode reached the environment's highest return
/// (`EnvSpec::max_episode_return`), and reports `complete = false` with the returns of the
/// episodes that finished. That keeps evaluations of early, weak policies short without
/// changing any "solved" decision.
pub fn evaluate_greedy<P: ActingPolicy>(
    policy: P,
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
) -> Result<EvalResult, String> {
    let progress = Progress::new(1, episodes, give_up_below);
    let returns = play_share(policy, env_id, 0..episodes, seed, &progress, 0)?;
    Ok(progress.result(vec![returns]))
}

/// [`evaluate_greedy`] with the episodes split into `threads` contiguous shares, each
/// played by its own copy of `policy` on its own thread (the calling thread plays the
/// first). Episode i is the same episode as in [`evaluate_greedy`] (seeded `seed + i`,
/// played alone: a row's action never depends on the other rows), so a complete
/// evaluation returns the same returns in the same order, bit for bit. The early stop
/// looks at every share's progress: it stops them all once the mean over all episodes
/// can no longer reach the threshold (a share may see another's progress a step late,
/// which only makes the bound looser, never wrong).
///
/// Why: the evaluation that ends a run (100 episodes and the 300 of the confirmation,
/// each as long as the time limit) runs while the learner waits for its verdict and the
/// actors wait for the stop; on one thread it was a third of a CartPole run.
pub fn evaluate_greedy_on_threads<P: ActingPolicy + Clone + Send>(
    policy: &P,
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
    threads: usize,
) -> Result<EvalResult, String> {
    // Shares of fewer episodes are not worth a thread.
    let shares = threads.clamp(1, (episodes / MIN_EPISODES_PER_SHARE).max(1));
    if shares == 1 {
        return evaluate_greedy(policy.clone(), env_id, episodes, seed, give_up_below);
    }
    let progress = Progress::new(shares, episodes, give_up_below);
    let bounds: Vec<std::ops::Range<usize>> = (0..shares)
        .map(|s| (episodes * s / shares)..(episodes * (s + 1) / shares))
        .collect();
    let played: Vec<Result<Vec<Option<f64>>, String>> = std::thread::scope(|scope| {
        let progress = &progress;
        let others: Vec<_> = bounds[1..]
            .iter()
            .enumerate()
            .map(|(i, range)| {
                let (policy, range) = (policy.clone(), range.clone());
                scope.spawn(move || {
                    let played = play_share(policy, env_id, range, seed, progress, i + 1);
                    if played.is_err() {
                        progress.stop.store(true, Ordering::Relaxed);
                    }
                    played
                })
            })
            .collect();
        let first = play_share(policy.clone(), env_id, bounds[0].clone(), seed, progress, 0);
        if first.is_err() {
            progress.stop.store(true, Ordering::Relaxed);
        }
        std::iter::once(first)
            .chain(others.into_iter().map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err("an evaluation thread panicked".into()))
            }))
            .collect()
    });
    let returns = played.into_iter().collect::<Result<Vec<_>, String>>()?;
    Ok(progress.result(returns))
}

/// The fewest episodes [`evaluate_greedy_on_threads`] gives a thread of its own.
const MIN_EPISODES_PER_SHARE: usize = 16;

/// What the shares of one evaluation know of each other: episodes finished and the sum of
/// their returns, per share, and whether the evaluation gave up.
struct Progress {
    episodes: usize,
    give_up_below: Option<f64>,
    /// Per share: the sum of finished returns (f64 bits) and the episodes still running.
    shares: Vec<(AtomicU64, AtomicUsize)>,
    stop: AtomicBool,
}

impl Progress {
    fn new(shares: usize, episodes: usize, give_up_below: Option<f64>) -> Self {
        Self {
            episodes,
            give_up_below,
            shares: (0..shares)
                .map(|_| (AtomicU64::new(0f64.to_bits()), AtomicUsize::new(usize::MAX)))
                .collect(),
            stop: AtomicBool::new(false),
        }
    }

    /// Records share `share`'s progress; false when the evaluation is to stop (it gave up,
    /// or another share failed).
    fn report(&self, share: usize, finished_sum: f64, remaining: usize, max_return: f64) -> bool {
        let (sum, left) = &self.shares[share];
        sum.store(finished_sum.to_bits(), Ordering::Relaxed);
        left.store(remaining, Ordering::Relaxed);
        if self.stop.load(Ordering::Relaxed) {
            return false;
        }
        let Some(threshold) = self.give_up_below else {
            return true;
        };
        // A share that has not reported yet counts all of its episodes as running.
        let (mut best, mut running) = (0.0, 0usize);
        for (s, (sum, left)) in self.shares.iter().enumerate() {
            let left = left.load(Ordering::Relaxed);
            let left = if left == usize::MAX {
                self.share_len(s)
            } else {
                left
            };
            best += f64::from_bits(sum.load(Ordering::Relaxed)) + left as f64 * max_return;
            running += left;
        }
        if running > 0 && best / (self.episodes as f64) < threshold {
            self.stop.store(true, Ordering::Relaxed);
            return false;
        }
        true
    }

    fn share_len(&self, share: usize) -> usize {
        let n = self.shares.len();
        self.episodes * (share + 1) / n - self.episodes * share / n
    }

    /// The result from every share's returns (`None`: the episode did not finish).
    fn result(&self, shares: Vec<Vec<Option<f64>>>) -> EvalResult {
        let all: Vec<Option<f64>> = shares.into_iter().flatten().collect();
        let complete = all.iter().all(Option::is_some);
        EvalResult::from_returns(all.into_iter().flatten().collect(), complete)
    }
}

/// Plays the episodes `range` of an evaluation seeded `seed` (episode i seeded `seed + i`)
/// as share `share` of `progress`; an episode's return is `None` if it did not finish.
fn play_share<P: ActingPolicy>(
    mut policy: P,
    env_id: &str,
    range: std::ops::Range<usize>,
    seed: u64,
    progress: &Progress,
    share: usize,
) -> Result<Vec<Option<f64>>, String> {
    let episodes = range.len();
    let mut returns: Vec<Option<f64>> = vec![None; episodes];
    if episodes == 0 {
        return Ok(returns);
    }
    let mut envs = VecEnv::new(env_id, episodes).map_err(|e| e.to_string())?;
    let dist = policy.arch().action;
    let mut stepper = ActionStepper::new(dist, &envs.spec().action_space, episodes)?;
    let max_return = envs.spec().max_episode_return;
    envs.reset(Some(seed.wrapping_add(range.start as u64)));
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
        for ep in envs.finished_episodes() {
            let slot = &mut returns[ep.env_index];
            if slot.is_none() {
                *slot = Some(ep.episode_return);
                finished_sum += ep.episode_return;
                remaining -= 1;
            }
        }
        if !progress.report(share, finished_sum, remaining, max_return) {
            break;
        }
    }
    Ok(returns)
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
    judge(
        |n, s, g| evaluate_greedy(&mut *policy, env_id, n, s, g),
        episodes,
        seed,
        give_up_below,
        threshold,
        confirm,
    )
}

/// [`evaluate_solved`] with each evaluation played on up to `threads` threads
/// ([`evaluate_greedy_on_threads`]): the same verdict, sooner.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_solved_on_threads<P: ActingPolicy + Clone + Send>(
    policy: &P,
    env_id: &str,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
    threshold: f64,
    confirm: usize,
    threads: usize,
) -> Result<EvalResult, String> {
    judge(
        |n, s, g| evaluate_greedy_on_threads(policy, env_id, n, s, g, threads),
        episodes,
        seed,
        give_up_below,
        threshold,
        confirm,
    )
}

/// The solved rule: `greedy(episodes, seed, give_up_below)`, then the confirmation.
fn judge(
    mut greedy: impl FnMut(usize, u64, Option<f64>) -> Result<EvalResult, String>,
    episodes: usize,
    seed: u64,
    give_up_below: Option<f64>,
    threshold: f64,
    confirm: usize,
) -> Result<EvalResult, String> {
    let mut result = greedy(episodes, seed, give_up_below)?;
    if confirm > 0 && result.solved(threshold) {
        // Seeds far from the first evaluation's.
        let c = greedy(confirm, seed ^ (1 << 62), Some(threshold))?;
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

    fn cartpole_policy(weight_seed: u64) -> proxima_policy::HostPolicy {
        use proxima_policy::{ActionDistribution, Activation, InitScheme, PolicyArch};
        let arch = PolicyArch {
            obs_dim: 4,
            action: ActionDistribution::Categorical { num_actions: 2 },
            hidden: 16,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let mut policy = proxima_policy::HostPolicy::new(&arch).unwrap();
        // Weights from a small LCG: episodes of varied lengths, not all the same.
        let mut x = weight_seed;
        let flat: Vec<f32> = (0..arch.num_params())
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2.0
            })
            .collect();
        policy.load_flat(&flat).unwrap();
        policy
    }

    #[test]
    fn on_threads_gives_the_same_returns_in_the_same_order() {
        for weight_seed in [1, 2, 3] {
            let policy = cartpole_policy(weight_seed);
            let one = evaluate_greedy(policy.clone(), "CartPole-v1", 50, 7, None).unwrap();
            let lengths: std::collections::BTreeSet<u64> =
                one.returns.iter().map(|r| *r as u64).collect();
            assert!(lengths.len() > 1, "the episodes differ: {:?}", one.returns);
            for threads in [2, 3] {
                let split =
                    evaluate_greedy_on_threads(&policy, "CartPole-v1", 50, 7, None, threads)
                        .unwrap();
                assert_eq!(split, one, "weights {weight_seed}, {threads} threads");
            }
        }
    }

    #[test]
    fn on_threads_gives_up_as_one_thread_does_and_only_when_it_must() {
        let policy = cartpole_policy(1);
        let one = evaluate_greedy(policy.clone(), "CartPole-v1", 64, 3, None).unwrap();
        assert!(one.complete);
        // A threshold far above the true mean is out of reach once some episodes have
        // ended short: both give up. One at the true mean must be played out to the end.
        for (threshold, gives_up) in [(400.0, true), (one.mean, false)] {
            let single =
                evaluate_greedy(policy.clone(), "CartPole-v1", 64, 3, Some(threshold)).unwrap();
            let split =
                evaluate_greedy_on_threads(&policy, "CartPole-v1", 64, 3, Some(threshold), 2)
                    .unwrap();
            assert_eq!(single.complete, !gives_up, "threshold {threshold}");
            assert_eq!(split.complete, !gives_up, "threshold {threshold}");
            assert_eq!(split.solved(threshold), single.solved(threshold));
            if gives_up {
                // The episodes that finished are some of the 64, with their own returns.
                assert!(split.returns.len() < 64);
                for r in &split.returns {
                    assert!(one.returns.contains(r));
                }
            } else {
                assert_eq!(split.returns, one.returns);
            }
        }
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
