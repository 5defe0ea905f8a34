//! The action distributions in libtorch, for the update: the same math as
//! `proxima_policy::distribution` on the host, on minibatch tensors.
//!
//! Parameters are what [`crate::network::Policy::forward`] gives, `[B, param_dim]`; actions
//! are int64 indices `[B]` for a categorical policy and f32 `[B, action_dim]` for a Gaussian.

use crate::loss;
use proxima_policy::ActionDistribution;
use tch::{Kind, Tensor};

/// `ln(2 pi) / 2`.
pub(crate) const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// `log pi(a | s)` `[B]` and the entropy `[B]` of each row's distribution.
pub fn log_prob_and_entropy(
    dist: ActionDistribution,
    params: &Tensor,
    actions: &Tensor,
) -> (Tensor, Tensor) {
    match dist {
        ActionDistribution::Categorical { .. } => loss::log_prob_and_entropy(params, actions),
        ActionDistribution::DiagGaussian { action_dim } => {
            let (mean, log_std) = split(params, action_dim);
            let entropy = (log_std.shallow_clone() + (0.5 + HALF_LN_2PI)).sum_dim_intlist(
                -1,
                false,
                Kind::Float,
            );
            (gaussian_log_prob(&mean, &log_std, actions), entropy)
        }
    }
}

/// `log pi(a | s)` `[B]` alone.
pub fn log_prob(dist: ActionDistribution, params: &Tensor, actions: &Tensor) -> Tensor {
    match dist {
        ActionDistribution::Categorical { .. } => loss::log_prob(params, actions),
        ActionDistribution::DiagGaussian { action_dim } => {
            let (mean, log_std) = split(params, action_dim);
            gaussian_log_prob(&mean, &log_std, actions)
        }
    }
}

/// `(mean, log_std)`, each `[B, D]`, of Gaussian parameters `[B, 2D]`.
fn split(params: &Tensor, d: usize) -> (Tensor, Tensor) {
    (
        params.narrow(1, 0, d as i64),
        params.narrow(1, d as i64, d as i64),
    )
}

/// `sum_i [-(a_i - m_i)^2 / (2 s_i^2) - log s_i - ln(2 pi) / 2]`, `s = exp(log_std)`.
fn gaussian_log_prob(mean: &Tensor, log_std: &Tensor, actions: &Tensor) -> Tensor {
    let z = (actions - mean) * (-log_std).exp();
    (z.square() * -0.5 - log_std - HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The libtorch Gaussian agrees with the host one (and so with the hand-worked values
    /// of `proxima_policy::distribution`'s tests) row by row.
    #[test]
    fn gaussian_matches_the_host_distribution() {
        let dist = ActionDistribution::DiagGaussian { action_dim: 2 };
        let rows: [[f32; 4]; 3] = [
            [0.0, 1.0, 0.0, 2f32.ln()],
            [-0.5, 0.3, -1.2, 0.4],
            [2.0, -2.0, 0.7, -0.1],
        ];
        let actions: [[f32; 2]; 3] = [[1.0, 1.0], [0.1, -0.9], [2.5, -1.0]];
        let params = Tensor::from_slice(rows.as_flattened()).view([3, 4]);
        let a = Tensor::from_slice(actions.as_flattened()).view([3, 2]);
        let (lp, ent) = log_prob_and_entropy(dist, &params, &a);
        for r in 0..3 {
            let host_lp = dist.log_prob(&rows[r], &actions[r]);
            let host_ent = dist.entropy(&rows[r]);
            assert!((lp.double_value(&[r as i64]) as f32 - host_lp).abs() < 1e-5);
            assert!((ent.double_value(&[r as i64]) as f32 - host_ent).abs() < 1e-5);
        }
        assert_eq!(lp.size(), [3]);
        let _ = Device::Cpu;
    }

    #[test]
    fn categorical_is_the_loss_module_s() {
        let dist = ActionDistribution::Categorical { num_actions: 2 };
        let logits = Tensor::from_slice(&[0.0f32, 3f32.ln()]).view([1, 2]);
        let a = Tensor::from_slice(&[1i64]);
        let lp = log_prob(dist, &logits, &a).double_value(&[0]);
        assert!((lp - 0.75f64.ln()).abs() < 1e-6);
    }
}
