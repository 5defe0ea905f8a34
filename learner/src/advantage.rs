//! Returns and advantages, as pure functions on host slices.
//!
//! Two ways, as the configuration's `advantage` chooses:
//! - the tutorial's: discounted returns of one whole episode, normalised; advantage =
//!   return - value, normalised ([`discounted_returns`], [`normalize`], [`tutorial_advantages`]);
//! - GAE(gamma, lambda) over fixed-length rollouts of several environments, with correct
//!   bootstrapping at episode ends ([`gae`]).

/// `G_t = r_t + gamma * G_{t+1}`, `G_T = 0`: discounted returns of one whole episode.
pub fn discounted_returns(rewards: &[f32], gamma: f64) -> Vec<f32> {
    let mut out = vec![0.0f32; rewards.len()];
    let mut acc = 0.0f64;
    for t in (0..rewards.len()).rev() {
        acc = rewards[t] as f64 + gamma * acc;
        out[t] = acc as f32;
    }
    out
}

/// `(x - mean(x)) / std(x)` in place, with the unbiased (n - 1) standard deviation as
/// `torch.Tensor.std` computes it. With fewer than two values, or all values equal, only
/// the mean is subtracted (the tutorial's code would divide by zero or NaN there).
pub fn normalize(xs: &mut [f32]) {
    let n = xs.len();
    if n == 0 {
        return;
    }
    let mean = xs.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
    let var = if n > 1 {
        xs.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let std = var.sqrt();
    for x in xs.iter_mut() {
        let centred = *x as f64 - mean;
        *x = if std > 0.0 {
            (centred / std) as f32
        } else {
            centred as f32
        };
    }
}

/// The tutorial's advantage: `A_t = normalize(G_t - V(s_t))`, where `returns` are already
/// normalised discounted returns.
pub fn tutorial_advantages(returns: &[f32], values: &[f32]) -> Vec<f32> {
    let mut adv: Vec<f32> = returns.iter().zip(values).map(|(g, v)| g - v).collect();
    normalize(&mut adv);
    adv
}

/// Inputs of [`gae`] for one rollout of `num_envs` environments over `T` steps; every
/// `[T * E]` slice is row-major `[t][env]`.
pub struct GaeInput<'a> {
    pub num_envs: usize,
    /// `[T * E]` reward of step t.
    pub rewards: &'a [f32],
    /// `[T * E]` V(s_t), the value of the observation the action was taken in.
    pub values: &'a [f32],
    /// `[E]` V(s_T), the value of the bootstrap observation after the last step.
    pub bootstrap_values: &'a [f32],
    /// `[T * E]` 1.0 where the episode terminated at step t (a true end: no future value).
    pub terminated: &'a [f32],
    /// `[T * E]` 1.0 where the episode was cut by the time limit at step t.
    pub truncated: &'a [f32],
    /// `[T * E]` V(final observation) where truncated and not terminated; ignored elsewhere.
    pub truncation_values: &'a [f32],
}

/// Generalised advantage estimation with correct bootstrapping:
///
/// `delta_t = r_t + gamma * V_next_t - V(s_t)`, `A_t = delta_t + gamma * lambda * A_{t+1}`,
/// `R_t = A_t + V(s_t)`, where at an episode's end the chain is cut (`A_{t+1}` is not
/// carried over) and
/// - terminated at t: `V_next_t = 0` (nothing follows a true end);
/// - truncated at t (time limit, not terminated): `V_next_t = V(final observation)`, since
///   the episode would have gone on; the next row holds the new episode's first observation;
/// - otherwise `V_next_t = V(s_{t+1})`, and `V(s_T)` = `bootstrap_values` for the last step.
///
/// Writes `advantages` and `returns`, both `[T * E]`.
pub fn gae(
    input: &GaeInput<'_>,
    gamma: f64,
    lambda: f64,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let e = input.num_envs;
    let n = input.rewards.len();
    debug_assert_eq!(n % e, 0);
    let steps = n / e;
    let (gamma, lambda) = (gamma as f32, lambda as f32);
    for env in 0..e {
        let mut next_adv = 0.0f32;
        let mut next_value = input.bootstrap_values[env];
        for t in (0..steps).rev() {
            let i = t * e + env;
            let value = input.values[i];
            let (delta, carry) = if input.terminated[i] > 0.5 {
                (input.rewards[i] - value, 0.0)
            } else if input.truncated[i] > 0.5 {
                (
                    input.rewards[i] + gamma * input.truncation_values[i] - value,
                    0.0,
                )
            } else {
                (
                    input.rewards[i] + gamma * next_value - value,
                    gamma * lambda * next_adv,
                )
            };
            let adv = delta + carry;
            advantages[i] = adv;
            returns[i] = adv + value;
            next_adv = adv;
            next_value = value;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn discounted_returns_by_hand() {
        // gamma 0.5: G2 = 1, G1 = 1 + 0.5 = 1.5, G0 = 1 + 0.75 = 1.75
        assert_eq!(
            discounted_returns(&[1.0, 1.0, 1.0], 0.5),
            vec![1.75, 1.5, 1.0]
        );
    }

    #[test]
    fn normalize_by_hand() {
        // [1, 2, 3]: mean 2, unbiased std 1 -> [-1, 0, 1]
        let mut x = [1.0, 2.0, 3.0];
        normalize(&mut x);
        assert_eq!(x, [-1.0, 0.0, 1.0]);
        let mut one = [5.0];
        normalize(&mut one);
        assert_eq!(one, [0.0]);
    }

    #[test]
    fn tutorial_advantages_by_hand() {
        // returns - values = [2, 4, 6] -> mean 4, std 2 -> [-1, 0, 1]
        let a = tutorial_advantages(&[3.0, 5.0, 7.0], &[1.0, 1.0, 1.0]);
        assert_eq!(a, vec![-1.0, 0.0, 1.0]);
    }

    /// One env, three steps, gamma 0.9, lambda 0.5, values [1, 2, 3], bootstrap V = 4,
    /// reward 1 each step, no episode end:
    /// delta2 = 1 + 0.9*4 - 3 = 1.6;  A2 = 1.6
    /// delta1 = 1 + 0.9*3 - 2 = 1.7;  A1 = 1.7 + 0.45*1.6 = 2.42
    /// delta0 = 1 + 0.9*2 - 1 = 1.8;  A0 = 1.8 + 0.45*2.42 = 2.889
    #[test]
    fn gae_without_episode_end_by_hand() {
        let (adv, ret) = run(&[0.0, 0.0, 0.0], &[0.0, 0.0, 0.0], &[0.0; 3]);
        assert!(
            close(adv[2], 1.6) && close(adv[1], 2.42) && close(adv[0], 2.889),
            "{adv:?}"
        );
        assert!(close(ret[0], 3.889) && close(ret[2], 4.6));
    }

    /// Terminated at t = 1: delta1 = 1 - 2 = -1, A1 = -1 (no bootstrap, no carry);
    /// A2 = 1.6 as before (new episode); A0 = 1.8 + 0.45 * (-1) = 1.35.
    #[test]
    fn gae_terminated_is_not_bootstrapped() {
        let (adv, _) = run(&[0.0, 1.0, 0.0], &[0.0, 0.0, 0.0], &[0.0; 3]);
        assert!(
            close(adv[1], -1.0) && close(adv[0], 1.35) && close(adv[2], 1.6),
            "{adv:?}"
        );
    }

    /// Truncated at t = 1 with V(final obs) = 10: delta1 = 1 + 0.9*10 - 2 = 8, A1 = 8
    /// (bootstrapped from the final observation, not from s_2 of the next episode);
    /// A0 = 1.8 + 0.45 * 8 = 5.4.
    #[test]
    fn gae_truncated_is_bootstrapped_from_the_final_observation() {
        let (adv, _) = run(&[0.0, 0.0, 0.0], &[0.0, 1.0, 0.0], &[0.0, 10.0, 0.0]);
        assert!(
            close(adv[1], 8.0) && close(adv[0], 5.4) && close(adv[2], 1.6),
            "{adv:?}"
        );
    }

    /// Terminated and truncated at once (the time limit hit on a failing step): terminated wins.
    #[test]
    fn gae_terminated_and_truncated_counts_as_terminated() {
        let (adv, _) = run(&[0.0, 1.0, 0.0], &[0.0, 1.0, 0.0], &[0.0, 10.0, 0.0]);
        assert!(close(adv[1], -1.0), "{adv:?}");
    }

    fn run(term: &[f32], trunc: &[f32], tv: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let input = GaeInput {
            num_envs: 1,
            rewards: &[1.0, 1.0, 1.0],
            values: &[1.0, 2.0, 3.0],
            bootstrap_values: &[4.0],
            terminated: term,
            truncated: trunc,
            truncation_values: tv,
        };
        let mut adv = vec![0.0; 3];
        let mut ret = vec![0.0; 3];
        gae(&input, 0.9, 0.5, &mut adv, &mut ret);
        (adv, ret)
    }

    /// The vectorised layout [t][env] against a plain scalar loop, one env at a time, on random data.
    #[test]
    fn gae_matches_a_scalar_loop_on_random_data() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (t_len, e) = (37, 5);
        let n = t_len * e;
        let r: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
        let boot: Vec<f32> = (0..e).map(|_| rng.random_range(-5.0..5.0)).collect();
        let term: Vec<f32> = (0..n)
            .map(|_| (rng.random::<f32>() < 0.1) as u8 as f32)
            .collect();
        let trunc: Vec<f32> = (0..n)
            .map(|_| (rng.random::<f32>() < 0.1) as u8 as f32)
            .collect();
        let tv: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
        let input = GaeInput {
            num_envs: e,
            rewards: &r,
            values: &v,
            bootstrap_values: &boot,
            terminated: &term,
            truncated: &trunc,
            truncation_values: &tv,
        };
        let (gamma, lambda) = (0.97, 0.9);
        let mut adv = vec![0.0; n];
        let mut ret = vec![0.0; n];
        gae(&input, gamma, lambda, &mut adv, &mut ret);
        for env in 0..e {
            // Scalar reference, written the other way round: forward sums of discounted deltas.
            let idx = |t: usize| t * e + env;
            let delta = |t: usize| -> f64 {
                let i = idx(t);
                let next = if term[i] > 0.5 {
                    0.0
                } else if trunc[i] > 0.5 {
                    tv[i] as f64
                } else if t + 1 == t_len {
                    boot[env] as f64
                } else {
                    v[idx(t + 1)] as f64
                };
                r[i] as f64 + gamma * next - v[i] as f64
            };
            for t in 0..t_len {
                let mut a = 0.0f64;
                let mut w = 1.0f64;
                for k in t..t_len {
                    a += w * delta(k);
                    let i = idx(k);
                    if term[i] > 0.5 || trunc[i] > 0.5 {
                        break;
                    }
                    w *= gamma * lambda;
                }
                assert!(
                    (adv[idx(t)] as f64 - a).abs() < 1e-3,
                    "env {env} t {t}: {} vs {a}",
                    adv[idx(t)]
                );
                assert!((ret[idx(t)] - adv[idx(t)] - v[idx(t)]).abs() < 1e-5);
            }
        }
    }
}
