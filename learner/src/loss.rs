//! The PPO loss terms, each a small function on libtorch tensors of one minibatch `[B]`.

use crate::config::{Reduction, ValueLossKind};
use tch::{Kind, Tensor};

/// `r = exp(log pi_new(a|s) - log pi_old(a|s))`, the probability ratio `[B]`.
pub fn policy_ratio(new_log_probs: &Tensor, old_log_probs: &Tensor) -> Tensor {
    (new_log_probs - old_log_probs).exp()
}

/// Clipped surrogate objective per sample (to be maximised):
/// `L = min(r * A, clip(r, 1 - epsilon, 1 + epsilon) * A)`.
pub fn clipped_surrogate(ratio: &Tensor, advantages: &Tensor, epsilon: f64) -> Tensor {
    let unclipped = ratio * advantages;
    let clipped = ratio.clamp(1.0 - epsilon, 1.0 + epsilon) * advantages;
    unclipped.minimum(&clipped)
}

/// Log-probabilities of the taken actions, `log_softmax(logits)[a]`, and the entropy
/// `-sum_a p_a log p_a`, both `[B]`, from logits `[B, A]` and actions `[B]` (int64).
pub fn log_prob_and_entropy(logits: &Tensor, actions: &Tensor) -> (Tensor, Tensor) {
    let log_p = logits.log_softmax(-1, Kind::Float);
    let taken = log_p.gather(1, &actions.unsqueeze(1), false).squeeze_dim(1);
    let entropy = -(log_p.exp() * &log_p).sum_dim_intlist(-1, false, Kind::Float);
    (taken, entropy)
}

/// Log-probabilities of the taken actions alone, `log_softmax(logits)[a]` `[B]`.
pub fn log_prob(logits: &Tensor, actions: &Tensor) -> Tensor {
    logits
        .log_softmax(-1, Kind::Float)
        .gather(1, &actions.unsqueeze(1), false)
        .squeeze_dim(1)
}

/// Per-sample value loss `[B]` between prediction `v` and target return `R`:
/// smooth L1 (`0.5 x^2` if `|x| < 1`, else `|x| - 0.5`, with `x = v - R`) or squared error `x^2`.
/// With `clip = Some(eps)`, PPO's clipped value loss
/// `max(l(v, R), l(v_old + clip(v - v_old, -eps, eps), R))`.
pub fn value_loss(
    pred: &Tensor,
    target: &Tensor,
    old_values: &Tensor,
    kind: ValueLossKind,
    clip: Option<f64>,
) -> Tensor {
    let per_sample = |v: &Tensor| -> Tensor {
        match kind {
            ValueLossKind::SmoothL1 => v.smooth_l1_loss(target, tch::Reduction::None, 1.0),
            ValueLossKind::Mse => (v - target).square(),
        }
    };
    let unclipped = per_sample(pred);
    match clip {
        None => unclipped,
        Some(eps) => {
            let clipped = old_values + (pred - old_values).clamp(-eps, eps);
            unclipped.maximum(&per_sample(&clipped))
        }
    }
}

/// Sum or mean over the minibatch.
pub fn reduce(t: &Tensor, r: Reduction) -> Tensor {
    match r {
        Reduction::Sum => t.sum(Kind::Float),
        Reduction::Mean => t.mean(Kind::Float),
    }
}

/// Approximate KL divergence `E[(r - 1) - log r]` (Schulman's low-variance estimator).
pub fn approx_kl(log_ratio: &Tensor) -> Tensor {
    (log_ratio.exp() - 1.0 - log_ratio).mean(Kind::Float)
}

/// Fraction of samples whose ratio left `[1 - epsilon, 1 + epsilon]`.
pub fn clip_fraction(ratio: &Tensor, epsilon: f64) -> Tensor {
    (ratio - 1.0)
        .abs()
        .gt(epsilon)
        .to_kind(Kind::Float)
        .mean(Kind::Float)
}

/// `1 - Var(R - v) / Var(R)`: how much of the returns' variance the value predictions
/// explain (1 = perfect, 0 = no better than a constant). NaN when the returns are constant.
pub fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len() as f64;
    if target.is_empty() {
        return f64::NAN;
    }
    let mean = |xs: &mut dyn Iterator<Item = f64>| xs.sum::<f64>() / n;
    let mt = mean(&mut target.iter().map(|&x| x as f64));
    let var_t = mean(&mut target.iter().map(|&x| (x as f64 - mt).powi(2)));
    let md = mean(&mut target.iter().zip(pred).map(|(&t, &p)| (t - p) as f64));
    let var_d = mean(
        &mut target
            .iter()
            .zip(pred)
            .map(|(&t, &p)| ((t - p) as f64 - md).powi(2)),
    );
    if var_t == 0.0 {
        f64::NAN
    } else {
        1.0 - var_d / var_t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }
    fn vals(x: &Tensor) -> Vec<f32> {
        let n = x.numel();
        let mut v = vec![0.0; n];
        x.contiguous().view([-1]).copy_data(&mut v, n);
        v
    }
    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    /// eps = 0.2. Positive advantage A = 2: r = 1.5 is clipped to 1.2 -> 2.4; r = 0.5 keeps
    /// 0.5 * 2 = 1.0 (min picks the unclipped, pessimistic side). Negative advantage A = -2:
    /// r = 0.5 is clipped to 0.8 -> -1.6 (min of -1.0 and -1.6); r = 1.5 keeps -3.0.
    /// Inside the range, r = 1.1 with A = 2 gives 2.2 on both sides.
    #[test]
    fn clipped_surrogate_both_sides_of_the_clip() {
        let ratio = t(&[1.5, 0.5, 0.5, 1.5, 1.1]);
        let adv = t(&[2.0, 2.0, -2.0, -2.0, 2.0]);
        let s = vals(&clipped_surrogate(&ratio, &adv, 0.2));
        assert!(close(&s, &[2.4, 1.0, -1.6, -3.0, 2.2]), "{s:?}");
    }

    #[test]
    fn ratio_by_hand() {
        let r = vals(&policy_ratio(
            &t(&[0.0, (0.5f32).ln()]),
            &t(&[(0.5f32).ln(), 0.0]),
        ));
        assert!(close(&r, &[2.0, 0.5]), "{r:?}");
    }

    #[test]
    fn log_prob_and_entropy_by_hand() {
        // logits [0, ln 3]: p = [0.25, 0.75]; entropy 0.562335
        let logits = t(&[0.0, 3f32.ln(), 0.0, 0.0]).view([2, 2]);
        let actions = Tensor::from_slice(&[1i64, 0]);
        let (lp, ent) = log_prob_and_entropy(&logits, &actions);
        assert!(close(&vals(&lp), &[0.75f32.ln(), 0.5f32.ln()]));
        assert!(close(&vals(&ent), &[0.562_335_1, 2f32.ln()]));
    }

    /// smooth L1: x = 0.5 -> 0.125; x = -3 -> 2.5. MSE: 0.25 and 9.
    #[test]
    fn value_losses_by_hand() {
        let pred = t(&[1.5, -2.0]);
        let target = t(&[1.0, 1.0]);
        let old = t(&[1.5, -2.0]);
        assert!(close(
            &vals(&value_loss(
                &pred,
                &target,
                &old,
                ValueLossKind::SmoothL1,
                None
            )),
            &[0.125, 2.5]
        ));
        assert!(close(
            &vals(&value_loss(&pred, &target, &old, ValueLossKind::Mse, None)),
            &[0.25, 9.0]
        ));
    }

    /// Clipped value loss with eps 0.2: old 0, pred 1, target 1: unclipped loss 0, clipped
    /// prediction 0.2 -> (0.8)^2 = 0.64; the max keeps 0.64. Old 0, pred 0.1, target 1:
    /// inside the clip both are 0.81.
    #[test]
    fn clipped_value_loss_by_hand() {
        let l = value_loss(
            &t(&[1.0, 0.1]),
            &t(&[1.0, 1.0]),
            &t(&[0.0, 0.0]),
            ValueLossKind::Mse,
            Some(0.2),
        );
        assert!(close(&vals(&l), &[0.64, 0.81]), "{:?}", vals(&l));
    }

    #[test]
    fn reductions_by_hand() {
        let x = t(&[1.0, 2.0, 3.0]);
        assert_eq!(reduce(&x, Reduction::Sum).double_value(&[]), 6.0);
        assert_eq!(reduce(&x, Reduction::Mean).double_value(&[]), 2.0);
    }

    /// log r = [ln 2, 0]: ((2 - 1) - ln 2 + 0) / 2 = 0.153426; clip fraction with eps 0.2: 1/2.
    #[test]
    fn kl_and_clip_fraction_by_hand() {
        let lr = t(&[2f32.ln(), 0.0]);
        assert!((approx_kl(&lr).double_value(&[]) - 0.153_426).abs() < 1e-5);
        assert_eq!(clip_fraction(&lr.exp(), 0.2).double_value(&[]), 0.5);
    }

    /// target [1, 2, 3]; pred [1, 2, 3] -> 1; pred [2, 2, 2] -> 0; pred [0, 2, 4]: residual
    /// [1, 0, -1], var 2/3 over var 2/3 -> 0.
    #[test]
    fn explained_variance_by_hand() {
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert!(explained_variance(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0]).abs() < 1e-12);
        assert!(explained_variance(&[0.0, 2.0, 4.0], &[1.0, 2.0, 3.0]).abs() < 1e-12);
    }
}
