//! Adam on the flat parameter buffer, global gradient-norm clipping and the learning-rate
//! schedule.
//!
//! Why a hand-written Adam: with all parameters in one flat tensor, one Adam step is seven
//! in-place libtorch calls whatever the number of layers, where the stock optimizer makes
//! several calls per parameter tensor. It follows PyTorch's `torch.optim.Adam` exactly
//! (tested against tch's stock Adam below).

use tch::Tensor;

/// Adam state for one flat parameter tensor.
pub struct FlatAdam {
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    /// Steps taken so far (bias correction uses it).
    pub step: u64,
    /// First moment `[P]`.
    pub exp_avg: Tensor,
    /// Second moment `[P]`.
    pub exp_avg_sq: Tensor,
}

impl FlatAdam {
    /// Zero moments for `params` (`[P]`), PyTorch's default betas (0.9, 0.999).
    pub fn new(params: &Tensor, epsilon: f64) -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            epsilon,
            step: 0,
            exp_avg: params.zeros_like(),
            exp_avg_sq: params.zeros_like(),
        }
    }

    /// One Adam step in place on `params` with gradient `grad` (both `[P]`):
    /// `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
    /// `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
    pub fn step(&mut self, params: &Tensor, grad: &Tensor, lr: f64) {
        let _guard = tch::no_grad_guard();
        self.step += 1;
        let t = self.step as i32;
        let bias1 = 1.0 - self.beta1.powi(t);
        let bias2 = 1.0 - self.beta2.powi(t);
        let _ = self.exp_avg.lerp_(grad, 1.0 - self.beta1);
        let _ = self.exp_avg_sq.g_mul_scalar_(self.beta2);
        let _ = self.exp_avg_sq.addcmul_(grad, &(grad * (1.0 - self.beta2)));
        let denom = self.exp_avg_sq.sqrt() / bias2.sqrt() + self.epsilon;
        let _ = params
            .shallow_clone()
            .addcdiv_(&(&self.exp_avg * (-lr / bias1)), &denom);
    }
}

/// Scales `grad` in place so that its L2 norm is at most `max_norm` (as
/// `torch.nn.utils.clip_grad_norm_` over all parameters: factor `max_norm / (norm + 1e-6)`
/// when that is below 1). Returns the norm before clipping.
pub fn clip_grad_norm(grad: &Tensor, max_norm: f64) -> f64 {
    let norm = grad.norm().double_value(&[]);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let _ = grad.shallow_clone().g_mul_scalar_(coef);
    }
    norm
}

/// Linear annealing: `lr * (1 - progress)`, with `progress` = steps done / horizon clamped
/// to [0, 1].
pub fn annealed_lr(base: f64, env_steps: u64, horizon: u64) -> f64 {
    if horizon == 0 {
        return base;
    }
    let progress = (env_steps as f64 / horizon as f64).clamp(0.0, 1.0);
    base * (1.0 - progress)
}

/// Flattens and concatenates gradients `[P]` in parameter order (one libtorch call).
pub fn flat_grad(grads: &[Tensor]) -> Tensor {
    Tensor::flatten_dense_tensors(grads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::OptimizerConfig;
    use tch::Kind;

    /// First step, by hand: m = 0.1 g, v = 0.001 g^2, bias corrections 0.1 and 0.001, so
    /// p -= lr * g / (|g| + eps) = lr * sign(g) (up to eps).
    #[test]
    fn first_adam_step_by_hand() {
        let p = Tensor::from_slice(&[1.0f32, -1.0, 0.5]);
        let g = Tensor::from_slice(&[0.3f32, -2.0, 0.0]);
        let mut adam = FlatAdam::new(&p, 1e-8);
        adam.step(&p, &g, 0.1);
        let mut out = [0f32; 3];
        p.copy_data(&mut out, 3);
        assert!(
            (out[0] - 0.9).abs() < 1e-6 && (out[1] + 0.9).abs() < 1e-6 && out[2] == 0.5,
            "{out:?}"
        );
    }

    /// Several steps against tch's stock Adam (libtorch's torch.optim.Adam) on the same
    /// quadratic: the parameters agree to float precision.
    #[test]
    fn matches_stock_adam() {
        let vs = tch::nn::VarStore::new(tch::Device::Cpu);
        let w = vs
            .root()
            .var_copy("w", &Tensor::from_slice(&[1.0f32, -2.0, 3.0, 0.5]));
        let mut stock = tch::nn::Adam::default().eps(1e-5).build(&vs, 0.01).unwrap();
        let mine = Tensor::from_slice(&[1.0f32, -2.0, 3.0, 0.5]);
        let mut adam = FlatAdam::new(&mine, 1e-5);
        let target = Tensor::from_slice(&[0.0f32, 1.0, -1.0, 2.0]);
        for _ in 0..25 {
            stock.zero_grad();
            let loss = (&w - &target).square().sum(Kind::Float) * (&w).sum(Kind::Float).cos();
            loss.backward();
            stock.step();
            let leaf = mine.detach().set_requires_grad(true);
            let loss2 =
                (&leaf - &target).square().sum(Kind::Float) * (&leaf).sum(Kind::Float).cos();
            let g = Tensor::run_backward(&[loss2], &[&leaf], false, false);
            adam.step(&mine, &g[0], 0.01);
        }
        assert!(
            w.detach().allclose(&mine, 1e-5, 1e-6, false),
            "{w:?} vs {mine:?}"
        );
    }

    /// Norm 5 ([3, 4]) clipped to 1 -> [0.6, 0.8]; a norm under the limit is untouched.
    #[test]
    fn clip_grad_norm_by_hand() {
        let g = Tensor::from_slice(&[3.0f32, 4.0]);
        let n = clip_grad_norm(&g, 1.0);
        assert!((n - 5.0).abs() < 1e-6);
        let mut out = [0f32; 2];
        g.copy_data(&mut out, 2);
        assert!((out[0] - 0.6).abs() < 1e-5 && (out[1] - 0.8).abs() < 1e-5);
        let h = Tensor::from_slice(&[0.3f32, 0.4]);
        clip_grad_norm(&h, 1.0);
        h.copy_data(&mut out, 2);
        assert_eq!(out, [0.3, 0.4]);
    }

    #[test]
    fn annealing_by_hand() {
        assert_eq!(annealed_lr(1.0, 0, 100), 1.0);
        assert_eq!(annealed_lr(1.0, 25, 100), 0.75);
        assert_eq!(annealed_lr(1.0, 500, 100), 0.0);
        assert_eq!(annealed_lr(1.0, 50, 0), 1.0);
    }
}
