//! The action distributions on the host: sampling, log-probabilities, entropy and the
//! greedy action, from one row of distribution parameters (what a forward pass gives per
//! observation, see [`ActionDistribution::param_dim`]).
//!
//! Actors sample on the host: after one batched forward pass the parameters are already in
//! a host buffer, and for a handful of actions a few float operations per environment are
//! far cheaper than more libtorch calls. The learner computes the same quantities with
//! libtorch inside the update (`proxima_learner::distribution`).
//!
//! - categorical: logits; the free functions [`log_softmax`], [`sample`], [`entropy`],
//!   [`greedy`] are its primitives.
//! - diagonal Gaussian: `[mean, log_std]`; samples `mean + exp(log_std) * z` with `z` a
//!   standard normal (Box-Muller over two uniforms), the greedy action is the mean.

pub use crate::arch::ActionDistribution;
use rand::Rng;

/// `ln(2 pi) / 2`.
const HALF_LN_2PI: f32 = 0.918_938_5;

impl ActionDistribution {
    /// Draws an action from the distribution of `params` (`[param_dim]`) into `action`
    /// (`[action_dim]`) and returns its log-probability (density, for a Gaussian). A
    /// categorical draw uses one `rng.random::<f32>()`, a Gaussian two per component.
    pub fn sample<R: Rng>(&self, params: &[f32], rng: &mut R, action: &mut [f32]) -> f32 {
        match *self {
            Self::Categorical { .. } => {
                let (a, log_prob) = sample(params, rng.random::<f32>());
                action[0] = a as f32;
                log_prob
            }
            Self::DiagGaussian { action_dim } => {
                let (mean, log_std) = params.split_at(action_dim);
                for ((a, m), ls) in action.iter_mut().zip(mean).zip(log_std) {
                    *a = m + ls.exp() * standard_normal(rng);
                }
                gaussian_log_prob(mean, log_std, action)
            }
        }
    }

    /// `log pi(action)` under `params`; `action` is `[action_dim]` (a categorical action is
    /// its index as f32, which must be in range).
    pub fn log_prob(&self, params: &[f32], action: &[f32]) -> f32 {
        match *self {
            Self::Categorical { .. } => {
                let max = params.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let sum: f32 = params.iter().map(|&l| (l - max).exp()).sum();
                params[action[0] as usize] - (max + sum.ln())
            }
            Self::DiagGaussian { action_dim } => {
                let (mean, log_std) = params.split_at(action_dim);
                gaussian_log_prob(mean, log_std, action)
            }
        }
    }

    /// Entropy of the distribution of `params`, in nats.
    pub fn entropy(&self, params: &[f32]) -> f32 {
        match *self {
            Self::Categorical { .. } => entropy(params),
            Self::DiagGaussian { action_dim } => params[action_dim..]
                .iter()
                .map(|ls| 0.5 + HALF_LN_2PI + ls)
                .sum(),
        }
    }

    /// The greedy action into `action`: the most probable index, or the mean.
    pub fn greedy(&self, params: &[f32], action: &mut [f32]) {
        match *self {
            Self::Categorical { .. } => action[0] = greedy(params) as f32,
            Self::DiagGaussian { action_dim } => action.copy_from_slice(&params[..action_dim]),
        }
    }
}

/// `sum_i [-(a_i - m_i)^2 / (2 s_i^2) - log s_i - ln(2 pi) / 2]` with `s = exp(log_std)`.
pub fn gaussian_log_prob(mean: &[f32], log_std: &[f32], action: &[f32]) -> f32 {
    mean.iter()
        .zip(log_std)
        .zip(action)
        .map(|((m, ls), a)| {
            let z = (a - m) * (-ls).exp();
            -0.5 * z * z - ls - HALF_LN_2PI
        })
        .sum()
}

/// A standard normal draw by Box-Muller from two uniforms (`1 - u` keeps the logarithm's
/// argument in `(0, 1]`).
pub fn standard_normal<R: Rng>(rng: &mut R) -> f32 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// `log softmax(logits)_a = logits_a - max - ln(sum_j exp(logits_j - max))`, into `out`.
pub fn log_softmax(logits: &[f32], out: &mut [f32]) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = logits.iter().map(|&l| (l - max).exp()).sum();
    let log_z = max + sum.ln();
    for (o, &l) in out.iter_mut().zip(logits) {
        *o = l - log_z;
    }
}

/// Draws an action from `Categorical(softmax(logits))` by inverting the CDF at `u` in
/// `[0, 1)`; returns the action and its log-probability.
pub fn sample(logits: &[f32], u: f32) -> (usize, f32) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = logits.iter().map(|&l| (l - max).exp()).sum();
    let log_z = max + sum.ln();
    let target = u * sum;
    let mut acc = 0.0;
    let last = logits.len() - 1;
    for (a, &l) in logits.iter().enumerate() {
        acc += (l - max).exp();
        if target < acc || a == last {
            return (a, l - log_z);
        }
    }
    unreachable!("logits is non-empty")
}

/// Entropy `-sum_a p_a ln p_a` of `Categorical(softmax(logits))`, in nats.
pub fn entropy(logits: &[f32]) -> f32 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = logits.iter().map(|&l| (l - max).exp()).sum();
    let log_z = max + sum.ln();
    logits
        .iter()
        .map(|&l| {
            let lp = l - log_z;
            -lp.exp() * lp
        })
        .sum()
}

/// The most probable action (the first one on ties, as `torch.argmax`).
pub fn greedy(logits: &[f32]) -> usize {
    let mut best = 0;
    for (a, &l) in logits.iter().enumerate() {
        if l > logits[best] {
            best = a;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_softmax_by_hand() {
        // logits [0, ln 3]: p = [1/4, 3/4]
        let mut out = [0.0; 2];
        log_softmax(&[0.0, 3f32.ln()], &mut out);
        assert!((out[0] - 0.25f32.ln()).abs() < 1e-6);
        assert!((out[1] - 0.75f32.ln()).abs() < 1e-6);
    }

    #[test]
    fn sample_inverts_the_cdf() {
        let logits = [0.0, 3f32.ln()]; // p = [0.25, 0.75]
        assert_eq!(sample(&logits, 0.0).0, 0);
        assert_eq!(sample(&logits, 0.2499).0, 0);
        assert_eq!(sample(&logits, 0.2501).0, 1);
        assert_eq!(sample(&logits, 0.9999).0, 1);
        let (a, lp) = sample(&logits, 0.9);
        assert_eq!(a, 1);
        assert!((lp - 0.75f32.ln()).abs() < 1e-6);
    }

    #[test]
    fn entropy_by_hand() {
        // uniform over 2: ln 2; p = [1/4, 3/4]: -(0.25 ln 0.25 + 0.75 ln 0.75) = 0.562335
        assert!((entropy(&[1.0, 1.0]) - 2f32.ln()).abs() < 1e-6);
        assert!((entropy(&[0.0, 3f32.ln()]) - 0.562_335_1).abs() < 1e-6);
    }

    #[test]
    fn categorical_rows_by_hand() {
        let d = ActionDistribution::Categorical { num_actions: 2 };
        let logits = [0.0, 3f32.ln()];
        assert!((d.log_prob(&logits, &[1.0]) - 0.75f32.ln()).abs() < 1e-6);
        assert!((d.entropy(&logits) - 0.562_335_1).abs() < 1e-6);
        let mut a = [0.0];
        d.greedy(&logits, &mut a);
        assert_eq!(a, [1.0]);
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mut ones = 0;
        for _ in 0..4000 {
            let lp = d.sample(&logits, &mut rng, &mut a);
            assert_eq!(lp, d.log_prob(&logits, &a));
            ones += (a[0] == 1.0) as u32;
        }
        // p(1) = 3/4: 3000 expected, standard deviation 27.
        assert!((2850..3150).contains(&ones), "{ones}");
    }

    #[test]
    fn gaussian_by_hand() {
        let d = ActionDistribution::DiagGaussian { action_dim: 2 };
        // mean [0, 1], log_std [0, ln 2]: at a = [1, 1],
        // -(1/2) - 0 - c + (-0) - ln 2 - c with c = ln(2 pi)/2 = 0.9189385.
        let params = [0.0, 1.0, 0.0, 2f32.ln()];
        let expected = -0.5 - 2f32.ln() - 2.0 * 0.918_938_5;
        assert!((d.log_prob(&params, &[1.0, 1.0]) - expected).abs() < 1e-6);
        // A density above 1 has a positive log: narrow Gaussian at its mean.
        let narrow = [0.0, -3.0];
        assert!(ActionDistribution::DiagGaussian { action_dim: 1 }.log_prob(&narrow, &[0.0]) > 0.0);
        // Entropy: sum of 1/2 + c + log_std.
        assert!((d.entropy(&params) - (1.0 + 2.0 * 0.918_938_5 + 2f32.ln())).abs() < 1e-6);
        let mut a = [9.0, 9.0];
        d.greedy(&params, &mut a);
        assert_eq!(a, [0.0, 1.0]);
    }

    #[test]
    fn gaussian_samples_have_the_right_moments() {
        use rand::SeedableRng;
        let d = ActionDistribution::DiagGaussian { action_dim: 1 };
        let params = [2.0, 0.5f32.ln()];
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let n = 100_000;
        let mut a = [0.0];
        let (mut sum, mut sq) = (0f64, 0f64);
        for _ in 0..n {
            let lp = d.sample(&params, &mut rng, &mut a);
            assert!((lp - d.log_prob(&params, &a)).abs() < 1e-5);
            sum += a[0] as f64;
            sq += (a[0] as f64 - 2.0).powi(2);
        }
        // Mean 2, standard deviation 0.5: standard errors 0.0016 and 0.0011.
        assert!((sum / n as f64 - 2.0).abs() < 0.01, "{}", sum / n as f64);
        assert!(((sq / n as f64).sqrt() - 0.5).abs() < 0.01);
    }

    #[test]
    fn greedy_takes_first_max() {
        assert_eq!(greedy(&[0.5, 0.5]), 0);
        assert_eq!(greedy(&[0.1, 0.7, 0.2]), 1);
    }
}
