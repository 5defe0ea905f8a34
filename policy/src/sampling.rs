//! Categorical action distribution on host slices of logits.
//!
//! Actors sample on the host: after one batched forward pass the logits are already in a
//! host buffer, and for a handful of actions a few float operations per environment are far
//! cheaper than more libtorch calls. The learner computes the same quantities with libtorch
//! inside the update (`log_softmax`, gather, entropy).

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
    fn greedy_takes_first_max() {
        assert_eq!(greedy(&[0.5, 0.5]), 0);
        assert_eq!(greedy(&[0.1, 0.7, 0.2]), 1);
    }
}
