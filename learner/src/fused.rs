//! The closed-form gradient step of [`crate::analytic`] with the actor and the critic side
//! by side, for the CPU: each layer of both networks is one batched matmul (batch 2), the
//! loss, the activations' backward pass, gradient clipping and Adam are plain loops over the
//! tensors' memory, and every work buffer is made once per minibatch size. It covers both
//! action distributions: the categorical policy's logits and the diagonal Gaussian's mean
//! are the actor head's outputs, and the Gaussian's state-independent `log_std` is one more
//! parameter tensor of its own (its gradient summed over the minibatch, Adam over it too).
//!
//! Why: at the fast preset's sizes a step of [`crate::analytic::AnalyticGrad`] is about 75
//! libtorch calls of a few microseconds each, and its matmuls are a third of its time (the
//! Gaussian policy, which the unfused closed form does not cover, takes autograd: more
//! still). Here a step is 10 libtorch calls (8 batched matmuls and 2 in-place activations);
//! what the other calls did costs a few microseconds as loops over a few thousand floats.
//!
//! The network's parameters stay where they are, in the policy's flat buffer in
//! [`proxima_policy::PolicyArch::layout`] order (what the actors, checkpoints and PyTorch
//! see); this module keeps a copy of them arranged for the batched matmuls (`[2, out, in]`
//! per layer, the critic's head padded to the actor's head with zero rows), which its Adam
//! step writes together with the flat buffer, and gradients in that arrangement. Adam's
//! moments stay in [`FlatAdam`] in layout order. The arithmetic is the closed form's;
//! sums run in another order, so results agree to float rounding (tested against autograd).

use crate::analytic::{Minibatch, Term};
use crate::config::{PpoConfig, Reduction, ValueLossKind};
use crate::distribution::HALF_LN_2PI;
use crate::network::Policy;
use crate::optim::FlatAdam;
use proxima_policy::{ActionDistribution, Activation, OBS_NORM_CLIP, OBS_NORM_EPSILON};
use tch::{Device, Kind, Tensor};

/// One parameter tensor's place in both arrangements: `len` floats at `flat` in the
/// policy's buffer and at `fused` in `tensor` (an index into [`FusedStep::weights`] and
/// [`FusedStep::grads`]).
#[derive(Clone, Copy, Debug)]
struct Segment {
    tensor: usize,
    fused: usize,
    flat: usize,
    len: usize,
}

/// The work buffers of one minibatch size `b`: `[2, b, ·]`, network first (actor 0,
/// critic 1).
struct Work {
    b: usize,
    /// `[b, obs_dim]` the (normalised) observations, and the same expanded to `[2, b, obs_dim]`.
    x: Tensor,
    x2: Tensor,
    h1: Tensor,
    h2: Tensor,
    /// `[2, b, a]`: the actor's logits, the critic's value in column 0 (other columns 0).
    out: Tensor,
    /// Gradients of `out`, `h2`, `h1` (the last two overwritten by the pre-activation ones).
    dout: Tensor,
    dh2: Tensor,
    dh1: Tensor,
    /// Transposed views `[2, ·, b]`.
    dout_t: Tensor,
    dh2_t: Tensor,
    dh1_t: Tensor,
}

impl Work {
    fn new(b: usize, obs_dim: usize, hidden: usize, heads: usize) -> Self {
        let opts = (Kind::Float, Device::Cpu);
        let (b, d, h, a) = (b as i64, obs_dim as i64, hidden as i64, heads as i64);
        let x = Tensor::zeros([b, d], opts);
        let x2 = x.expand([2, b, d], false);
        let dout = Tensor::zeros([2, b, a], opts);
        let dh2 = Tensor::zeros([2, b, h], opts);
        let dh1 = Tensor::zeros([2, b, h], opts);
        Self {
            b: b as usize,
            x2,
            x,
            h1: Tensor::zeros([2, b, h], opts),
            h2: Tensor::zeros([2, b, h], opts),
            out: Tensor::zeros([2, b, a], opts),
            dout_t: dout.transpose(1, 2),
            dh2_t: dh2.transpose(1, 2),
            dh1_t: dh1.transpose(1, 2),
            dout,
            dh2,
            dh1,
        }
    }
}

/// Layer indices into [`FusedStep::weights`]: `[w1, b1, w2, b2, w3, b3]`, then the
/// Gaussian's `log_std` `[a]` (actor only, not in the matmuls) where the policy has one.
const W1: usize = 0;
const B1: usize = 1;
const W2: usize = 2;
const B2: usize = 3;
const W3: usize = 4;
const B3: usize = 5;
const LOG_STD: usize = 6;

/// The fused gradient step of one network (see the module comment).
pub struct FusedStep {
    activation: Activation,
    obs_dim: usize,
    hidden: usize,
    /// The actor head's width (the categorical policy's actions, the Gaussian's action
    /// dimensions), which the critic's is padded to.
    actions: usize,
    /// Whether the policy is the diagonal Gaussian (else categorical).
    gaussian: bool,
    /// Flat-buffer offsets of `obs_rms.mean` and `.var`, when the policy normalises.
    obs_rms: Option<(usize, usize)>,
    /// `[2, h, d]`, `[2, 1, h]`, `[2, h, h]`, `[2, 1, h]`, `[2, a, h]`, `[2, 1, a]`, and
    /// for the Gaussian `log_std` `[a]`.
    weights: Vec<Tensor>,
    /// `weights[W1..=B3]` transposed `[2, in, out]` (views), at the weights' indices.
    weights_t: [Tensor; 6],
    /// Gradients, shaped and arranged as `weights`.
    grads: Vec<Tensor>,
    segments: Vec<Segment>,
    /// One per minibatch size met (an epoch has at most two: full and the remainder).
    work: Vec<Work>,
}

/// `t`'s floats (a contiguous f32 CPU tensor).
fn floats(t: &Tensor) -> &[f32] {
    debug_assert!(t.is_contiguous() && t.kind() == Kind::Float && t.device() == Device::Cpu);
    // SAFETY: a contiguous f32 CPU tensor holds numel floats from data_ptr; the slice lives
    // no longer than the borrow of the tensor.
    unsafe { std::slice::from_raw_parts(t.data_ptr() as *const f32, t.numel()) }
}

/// `t`'s floats, writable. The caller holds no other slice of the same memory.
#[allow(clippy::mut_from_ref)]
fn floats_mut(t: &Tensor) -> &mut [f32] {
    debug_assert!(t.is_contiguous() && t.kind() == Kind::Float && t.device() == Device::Cpu);
    // SAFETY: as `floats`; every caller in this module takes one slice per tensor at a time.
    unsafe { std::slice::from_raw_parts_mut(t.data_ptr() as *mut f32, t.numel()) }
}

/// A minibatch column as floats (made contiguous where it is not).
fn column(t: &Tensor) -> Tensor {
    if t.is_contiguous() {
        t.shallow_clone()
    } else {
        t.contiguous()
    }
}

impl FusedStep {
    /// Whether this step covers `policy`: a categorical or diagonal Gaussian policy with a
    /// separate actor and critic, no dropout, on the CPU (everything else keeps
    /// [`crate::analytic`] or autograd).
    pub fn supports(policy: &Policy) -> bool {
        let arch = policy.arch();
        arch.dropout == 0.0 && !arch.shared_backbone && policy.device() == Device::Cpu
    }

    /// The step for `policy` (one that [`FusedStep::supports`]), its weights copied in.
    pub fn new(policy: &Policy) -> Self {
        let arch = policy.arch();
        let gaussian = matches!(arch.action, ActionDistribution::DiagGaussian { .. });
        let heads = arch.action.head_outputs();
        let (d, h, a) = (arch.obs_dim as i64, arch.hidden as i64, heads as i64);
        let opts = (Kind::Float, Device::Cpu);
        let shapes: [[i64; 3]; 6] = [
            [2, h, d],
            [2, 1, h],
            [2, h, h],
            [2, 1, h],
            [2, a, h],
            [2, 1, a],
        ];
        let tensors = || -> Vec<Tensor> {
            let mut v: Vec<Tensor> = shapes.iter().map(|s| Tensor::zeros(s, opts)).collect();
            if gaussian {
                v.push(Tensor::zeros([a], opts));
            }
            v
        };
        let (weights, grads) = (tensors(), tensors());
        let weights_t = std::array::from_fn(|i| {
            if i % 2 == 0 {
                weights[i].transpose(1, 2)
            } else {
                weights[i].shallow_clone()
            }
        });
        let layout = policy.layout();
        let idx = arch.layer_indices();
        let mut segments = Vec::new();
        for (net, trunk) in [idx.actor, idx.critic].into_iter().enumerate() {
            for (layer, &w) in trunk.iter().enumerate() {
                for (part, entry) in [(0, w), (1, w + 1)] {
                    let tensor = 2 * layer + part;
                    let per_net = (shapes[tensor][1] * shapes[tensor][2]) as usize;
                    segments.push(Segment {
                        tensor,
                        fused: net * per_net,
                        flat: layout[entry].offset,
                        len: layout[entry].len,
                    });
                }
            }
        }
        if let Some(i) = idx.log_std {
            segments.push(Segment {
                tensor: LOG_STD,
                fused: 0,
                flat: layout[i].offset,
                len: layout[i].len,
            });
        }
        let obs_rms = idx
            .obs_rms
            .map(|i| (layout[i].offset, layout[i + 1].offset));
        let mut step = Self {
            activation: arch.activation,
            obs_dim: arch.obs_dim,
            hidden: arch.hidden,
            actions: heads,
            gaussian,
            obs_rms,
            weights,
            weights_t,
            grads,
            segments,
            work: Vec::new(),
        };
        step.load_weights(policy.flat());
        step
    }

    /// Copies the parameters from the policy's flat buffer (after anything but this
    /// module's Adam changed them: a load, a resume).
    pub fn load_weights(&mut self, flat: &Tensor) {
        let src = floats(flat);
        for s in &self.segments {
            floats_mut(&self.weights[s.tensor])[s.fused..s.fused + s.len]
                .copy_from_slice(&src[s.flat..s.flat + s.len]);
        }
    }

    fn work_index(&mut self, b: usize) -> usize {
        match self.work.iter().position(|w| w.b == b) {
            Some(i) => i,
            None => {
                self.work
                    .push(Work::new(b, self.obs_dim, self.hidden, self.actions));
                self.work.len() - 1
            }
        }
    }

    fn activate(&self, t: &mut Tensor) {
        let _ = match self.activation {
            Activation::Tanh => t.tanh_(),
            Activation::Relu => t.relu_(),
        };
    }

    /// `dh` (overwritten with `d loss / d z`) from the activation's output `h`, and the bias
    /// gradient `[2, 1, width]` (the sum over the minibatch).
    fn activation_backward(&self, dh: &Tensor, h: &Tensor, bias_grad: &Tensor, b: usize) {
        let (dh, h, gb) = (floats_mut(dh), floats(h), floats_mut(bias_grad));
        let w = self.hidden;
        gb.fill(0.0);
        for net in 0..2 {
            let gb = &mut gb[net * w..(net + 1) * w];
            for row in 0..b {
                let at = (net * b + row) * w;
                let (dz, h) = (&mut dh[at..at + w], &h[at..at + w]);
                match self.activation {
                    Activation::Tanh => {
                        for j in 0..w {
                            dz[j] *= 1.0 - h[j] * h[j];
                        }
                    }
                    Activation::Relu => {
                        for j in 0..w {
                            if h[j] <= 0.0 {
                                dz[j] = 0.0;
                            }
                        }
                    }
                }
                for j in 0..w {
                    gb[j] += dz[j];
                }
            }
        }
    }

    /// The gradient of the PPO loss on `mb` into this step's gradient buffers (the policy's
    /// parameters are read from this step's copy, its observation statistics from `flat`);
    /// with `measure`, the loss terms `[Term::COUNT]` as [`crate::analytic::loss_terms`].
    pub fn loss_and_grad(
        &mut self,
        mb: &Minibatch,
        cfg: &PpoConfig,
        measure: bool,
        flat: &Tensor,
    ) -> Option<Tensor> {
        let _guard = tch::no_grad_guard();
        let b = mb.obs.size()[0] as usize;
        let k = self.work_index(b);
        let w = &self.work[k];
        let (d, a) = (self.obs_dim, self.actions);

        // Observations into the work buffer, normalised as Policy::normalized_obs.
        {
            let (x, obs) = (floats_mut(&w.x), column(&mb.obs));
            let obs = floats(&obs);
            match self.obs_rms {
                None => x.copy_from_slice(&obs[..b * d]),
                Some((mean, var)) => {
                    let p = floats(flat);
                    for (i, (x, o)) in x.iter_mut().zip(obs).enumerate() {
                        let j = i % d;
                        let std = (p[var + j] + OBS_NORM_EPSILON as f32).sqrt();
                        *x = ((o - p[mean + j]) / std)
                            .clamp(-OBS_NORM_CLIP as f32, OBS_NORM_CLIP as f32);
                    }
                }
            }
        }

        // Forward: three batched matmuls, both networks at once.
        let wt = &self.weights_t;
        let _ = self.weights[B1].baddbmm_out(&w.h1, &w.x2, &wt[W1]);
        self.activate(&mut w.h1.shallow_clone());
        let _ = self.weights[B2].baddbmm_out(&w.h2, &w.h1, &wt[W2]);
        self.activate(&mut w.h2.shallow_clone());
        let _ = self.weights[B3].baddbmm_out(&w.out, &w.h2, &wt[W3]);

        // The loss and its gradient with respect to the head (logits or the Gaussian's mean),
        // the log-std and the value, row by row.
        let terms = self.loss_rows(w, mb, cfg, measure, b, a);

        // Backward: five batched matmuls; activations and bias sums as loops.
        let g = &self.grads;
        let _ = w.dout_t.bmm_out(&g[W3], &w.h2);
        let _ = w.dout.bmm_out(&w.dh2, &self.weights[W3]);
        self.activation_backward(&w.dh2, &w.h2, &g[B2], b);
        let _ = w.dh2_t.bmm_out(&g[W2], &w.h1);
        let _ = w.dh2.bmm_out(&w.dh1, &self.weights[W2]);
        self.activation_backward(&w.dh1, &w.h1, &g[B1], b);
        let _ = w.dh1_t.bmm_out(&g[W1], &w.x2);
        terms.map(|t| Tensor::from_slice(&t))
    }

    /// The loss's gradient with respect to `out` into `dout`, the head biases' gradient and
    /// the Gaussian's `log_std` gradient (the closed form of [`crate::analytic`], per row;
    /// for the Gaussian, `d log pi / d mean = z / s` and `d log pi / d log_std = z^2 - 1`
    /// with `z = (x - mean) / s`, `s = exp(log_std)`, and the entropy
    /// `sum log_std + a (1/2 + ln(2 pi)/2)`, whose gradient is 1 per component and row);
    /// the loss terms when `measure`.
    fn loss_rows(
        &self,
        w: &Work,
        mb: &Minibatch,
        cfg: &PpoConfig,
        measure: bool,
        b: usize,
        a: usize,
    ) -> Option<[f32; Term::COUNT]> {
        let per_sample = |r: Reduction| match r {
            Reduction::Mean => 1.0 / b as f64,
            Reduction::Sum => 1.0,
        };
        let (out, dout, gb3) = (
            floats(&w.out),
            floats_mut(&w.dout),
            floats_mut(&self.grads[B3]),
        );
        let (blp, adv, ret, old) = (
            column(&mb.behavior_log_probs),
            column(&mb.advantages),
            column(&mb.returns),
            column(&mb.old_values),
        );
        let (blp, adv, ret, old) = (floats(&blp), floats(&adv), floats(&ret), floats(&old));
        let actions = column(&mb.actions);
        // Categorical actions are int64 indices `[b]`, Gaussian ones f32 `[b, a]`.
        let (indices, continuous): (&[i64], &[f32]) = if self.gaussian {
            assert_eq!(actions.kind(), Kind::Float, "Gaussian actions are f32");
            assert_eq!(
                actions.numel(),
                b * a,
                "Gaussian actions are [b, action_dim]"
            );
            (&[], floats(&actions))
        } else {
            assert_eq!(actions.kind(), Kind::Int64, "categorical actions are int64");
            assert_eq!(actions.numel(), b, "categorical actions are [b]");
            // SAFETY: a contiguous int64 CPU tensor of b elements (checked above).
            let i = unsafe { std::slice::from_raw_parts(actions.data_ptr() as *const i64, b) };
            (i, &[])
        };
        // The Gaussian's log-std terms, the same on every row: `1 / s` and the entropy; and
        // the log-std gradient's sum over rows (in f64: b terms of either sign).
        let (mut inv_std, mut gaussian_entropy) = (vec![0f32; a], 0f32);
        let mut g_log_std = vec![0f64; a];
        let log_std: &[f32] = if self.gaussian {
            floats(&self.weights[LOG_STD])
        } else {
            &[]
        };
        for (inv, &ls) in inv_std.iter_mut().zip(log_std) {
            *inv = (-ls).exp();
            gaussian_entropy += ls + (0.5 + HALF_LN_2PI) as f32;
        }
        let eps = cfg.epsilon as f32;
        let policy_scale = per_sample(cfg.policy_loss_reduction);
        let minus_scale = policy_scale as f32;
        let entropy_on = cfg.entropy_coefficient > 0.0;
        let entropy_scale = (cfg.entropy_coefficient * policy_scale) as f32;
        let slope = match cfg.value_loss {
            ValueLossKind::Mse => 2.0,
            ValueLossKind::SmoothL1 => 1.0,
        };
        let value_scale =
            (slope * per_sample(cfg.value_loss_reduction) * cfg.value_coefficient) as f32;
        let per_value = |v: f32, r: f32| -> f32 {
            let e = v - r;
            match cfg.value_loss {
                ValueLossKind::Mse => e * e,
                ValueLossKind::SmoothL1 => {
                    if e.abs() < 1.0 {
                        0.5 * e * e
                    } else {
                        e.abs() - 0.5
                    }
                }
            }
        };
        // Sums of the terms, when measuring: surrogate, entropy, value loss, KL, clipped.
        let mut sums = [0f64; 5];
        // Per row: the categorical log-probabilities, or the Gaussian's z.
        let mut scratch = vec![0f32; a];
        let (mut gb_actor, mut gb_value) = (vec![0f32; a], 0f32);
        for row in 0..b {
            let head = &out[row * a..(row + 1) * a];
            let (new_log_prob, entropy) = if self.gaussian {
                let x = &continuous[row * a..(row + 1) * a];
                // Term by term in the order of `crate::distribution` (the ratio amplifies
                // rounding, and the surrogate's sum cancels).
                let mut log_prob = 0f32;
                for j in 0..a {
                    let z = (x[j] - head[j]) * inv_std[j];
                    scratch[j] = z;
                    log_prob += z * z * -0.5 - log_std[j] - HALF_LN_2PI as f32;
                }
                (log_prob, gaussian_entropy)
            } else {
                let max = head.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse = max + head.iter().map(|l| (l - max).exp()).sum::<f32>().ln();
                let mut entropy = 0f32;
                for j in 0..a {
                    scratch[j] = head[j] - lse;
                    entropy -= scratch[j].exp() * scratch[j];
                }
                (scratch[indices[row] as usize], entropy)
            };
            let log_ratio = new_log_prob - blp[row];
            let ratio = log_ratio.exp();
            let unclipped = ratio * adv[row];
            let clipped = ratio.clamp(1.0 - eps, 1.0 + eps) * adv[row];
            // d loss / d log pi(a|s) is -g.
            let g = if unclipped <= clipped {
                unclipped * minus_scale
            } else {
                0.0
            };
            let dl = &mut dout[row * a..(row + 1) * a];
            if self.gaussian {
                for j in 0..a {
                    let z = scratch[j];
                    dl[j] = -g * z * inv_std[j];
                    g_log_std[j] -= (g * (z * z - 1.0)) as f64;
                    gb_actor[j] += dl[j];
                }
            } else {
                let taken = indices[row] as usize;
                for j in 0..a {
                    let p = scratch[j].exp();
                    let onehot = if j == taken { 1.0 } else { 0.0 };
                    dl[j] = (p - onehot) * g;
                    if entropy_on {
                        dl[j] += p * ((scratch[j] + entropy) * entropy_scale);
                    }
                    gb_actor[j] += dl[j];
                }
            }

            let v = out[(b + row) * a];
            let error = v - ret[row];
            let mut dv = match cfg.value_loss {
                ValueLossKind::Mse => error,
                ValueLossKind::SmoothL1 => error.clamp(-1.0, 1.0),
            };
            let mut value_loss = 0f32;
            if cfg.clip_value_loss || measure {
                value_loss = per_value(v, ret[row]);
            }
            if cfg.clip_value_loss {
                let delta = v - old[row];
                let clipped_v = old[row] + delta.clamp(-eps, eps);
                let per_clipped = per_value(clipped_v, ret[row]);
                // The clipped side has zero gradient only where its clamp is active; where
                // it is not, both sides are l(v) up to rounding, with the same gradient
                // (a comparison of the two would be decided by rounding).
                if delta.abs() > eps && value_loss < per_clipped {
                    dv = 0.0;
                }
                value_loss = value_loss.max(per_clipped);
            }
            let dvalue = dv * value_scale;
            dout[(b + row) * a] = dvalue;
            gb_value += dvalue;

            if measure {
                sums[0] += unclipped.min(clipped) as f64;
                sums[1] += entropy as f64;
                sums[2] += value_loss as f64;
                sums[3] += (log_ratio.exp() - 1.0 - log_ratio) as f64;
                sums[4] += ((ratio - 1.0).abs() > eps) as u8 as f64;
            }
        }
        gb3[..a].copy_from_slice(&gb_actor);
        gb3[a] = gb_value;
        if self.gaussian {
            // The entropy bonus's gradient, 1 per component and row, scaled.
            let bonus = if entropy_on {
                entropy_scale as f64 * b as f64
            } else {
                0.0
            };
            for (g, &sum) in floats_mut(&self.grads[LOG_STD]).iter_mut().zip(&g_log_std) {
                *g = (sum - bonus) as f32;
            }
        }
        measure.then(|| {
            let reduce = |sum: f64, r: Reduction| match r {
                Reduction::Mean => sum / b as f64,
                Reduction::Sum => sum,
            };
            let mut objective = reduce(sums[0], cfg.policy_loss_reduction);
            if entropy_on {
                objective += reduce(sums[1], cfg.policy_loss_reduction) * cfg.entropy_coefficient;
            }
            let n = b as f64;
            let mut t = [0f32; Term::COUNT];
            t[Term::PolicyLoss as usize] = -objective as f32;
            t[Term::ValueLoss as usize] = reduce(sums[2], cfg.value_loss_reduction) as f32;
            t[Term::Entropy as usize] = (sums[1] / n) as f32;
            t[Term::ApproxKl as usize] = (sums[3] / n) as f32;
            t[Term::ClipFraction as usize] = (sums[4] / n) as f32;
            t
        })
    }

    /// Global gradient-norm clipping to `max_norm` (none when 0) and one Adam step at `lr`
    /// on the policy's flat buffer and this step's copy of it, as
    /// [`crate::optim::clip_grad_norm`] then [`FlatAdam::step`]. Returns the norm before
    /// clipping; a norm that is not finite takes no step (the caller skips it).
    pub fn clip_and_adam(
        &mut self,
        adam: &mut FlatAdam,
        flat: &Tensor,
        max_norm: f64,
        lr: f64,
    ) -> f64 {
        let grads: Vec<&[f32]> = self.grads.iter().map(floats).collect();
        // Eight partial sums, so that the loop vectorises (one running sum cannot: each add
        // waits for the last).
        let mut lanes = [0f64; 8];
        for s in &self.segments {
            let g = &grads[s.tensor][s.fused..s.fused + s.len];
            let mut chunks = g.chunks_exact(8);
            for c in &mut chunks {
                for (l, &x) in lanes.iter_mut().zip(c) {
                    *l += (x as f64) * (x as f64);
                }
            }
            for (l, &x) in lanes.iter_mut().zip(chunks.remainder()) {
                *l += (x as f64) * (x as f64);
            }
        }
        let norm = lanes.iter().sum::<f64>().sqrt();
        if !norm.is_finite() {
            return norm;
        }
        let coef = max_norm / (norm + 1e-6);
        let scale = if max_norm > 0.0 && coef < 1.0 {
            coef as f32
        } else {
            1.0
        };
        adam.step += 1;
        let t = adam.step as i32;
        let bias1 = 1.0 - adam.beta1.powi(t);
        let bias2 = 1.0 - adam.beta2.powi(t);
        let (w1, b2, c2) = (
            (1.0 - adam.beta1) as f32,
            adam.beta2 as f32,
            (1.0 - adam.beta2) as f32,
        );
        let (sqrt_bias2, eps, step) = (
            bias2.sqrt() as f32,
            adam.epsilon as f32,
            (-lr / bias1) as f32,
        );
        let (m, v, p) = (
            floats_mut(&adam.exp_avg),
            floats_mut(&adam.exp_avg_sq),
            floats_mut(flat),
        );
        for s in &self.segments {
            let g = &grads[s.tensor][s.fused..s.fused + s.len];
            let fused = &mut floats_mut(&self.weights[s.tensor])[s.fused..s.fused + s.len];
            let range = s.flat..s.flat + s.len;
            let (m, v, p) = (&mut m[range.clone()], &mut v[range.clone()], &mut p[range]);
            // Zipped slices: no bounds checks, so the loop vectorises.
            let all = g.iter().zip(m.iter_mut()).zip(v.iter_mut());
            for (((&g, m), v), (p, fused)) in all.zip(p.iter_mut().zip(fused.iter_mut())) {
                let g = g * scale;
                *m += w1 * (g - *m);
                *v = *v * b2 + g * (g * c2);
                let denom = v.sqrt() / sqrt_bias2 + eps;
                *p += (*m * step) / denom;
                *fused = *p;
            }
        }
        norm
    }

    /// The gradient of the last [`FusedStep::loss_and_grad`] as a flat `[P]` tensor in
    /// layout order (zero where the policy has untrained entries): for tests and checks.
    pub fn flat_grad(&self, num_params: usize) -> Tensor {
        let mut out = vec![0f32; num_params];
        for s in &self.segments {
            out[s.flat..s.flat + s.len]
                .copy_from_slice(&floats(&self.grads[s.tensor])[s.fused..s.fused + s.len]);
        }
        Tensor::from_slice(&out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::update::{autograd_loss_and_grad, PpoUpdater};

    const OBS: i64 = 4;
    const CATEGORICAL: ActionDistribution = ActionDistribution::Categorical { num_actions: 3 };
    const GAUSSIAN: ActionDistribution = ActionDistribution::DiagGaussian { action_dim: 2 };

    /// A minibatch of `b` random samples with behavior log-probabilities near the policy's
    /// own (ratios on both sides of the clip range) and old values near its predictions
    /// (the value clip bites on some). Gaussian actions are drawn around the mean at
    /// 1.5 standard deviations, so that `z^2 - 1` takes both signs.
    fn minibatch(policy: &Policy, b: i64, seed: i64) -> Minibatch {
        tch::manual_seed(seed);
        let opts = (Kind::Float, Device::Cpu);
        let obs = Tensor::randn([b, OBS], opts) * 2.0 + 0.5;
        let dist = policy.arch().action;
        let (params, values) = tch::no_grad(|| policy.forward(&obs, false));
        let actions = match dist {
            ActionDistribution::Categorical { num_actions } => {
                Tensor::randint(num_actions as i64, [b], (Kind::Int64, Device::Cpu))
            }
            ActionDistribution::DiagGaussian { action_dim } => {
                let d = action_dim as i64;
                let (mean, log_std) = (params.narrow(1, 0, d), params.narrow(1, d, d));
                mean + log_std.exp() * Tensor::randn([b, d], opts) * 1.5
            }
        };
        let own = crate::distribution::log_prob(dist, &params, &actions);
        Minibatch {
            behavior_log_probs: own + (Tensor::rand([b], opts) - 0.5) * 1.2,
            actions_onehot: None,
            actions,
            advantages: Tensor::randn([b], opts),
            returns: Tensor::randn([b], opts) * 2.0,
            old_values: values + Tensor::randn([b], opts) * 0.3,
            obs,
        }
    }

    /// A fresh policy for `cfg` on `dist`; a Gaussian one gets a log-std of different
    /// components (not the constant initial value), so that its gradient differs by
    /// component.
    fn policy(cfg: &PpoConfig, dist: ActionDistribution, seed: i64) -> Policy {
        tch::manual_seed(seed);
        let policy = Policy::new(&cfg.policy_arch(OBS as usize, dist), Device::Cpu).unwrap();
        if let Some(i) = policy.arch().layer_indices().log_std {
            let at = policy.layout()[i].clone();
            let _ = policy
                .flat()
                .narrow(0, at.offset as i64, at.len as i64)
                .copy_(&Tensor::from_slice(&[-0.4f32, 0.3]));
        }
        policy
    }

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    /// Every option the fused step covers, for both distributions, against autograd on the
    /// same minibatch (the specification): gradients and loss terms agree to float
    /// rounding; the Gaussian's log-std gradient (two floats among thousands) also on its
    /// own scale.
    #[test]
    fn gradient_matches_autograd_for_every_option() {
        let mut cases = 0;
        for dist in [CATEGORICAL, GAUSSIAN] {
            for normalize in [false, true] {
                for activation in [Activation::Tanh, Activation::Relu] {
                    for value_loss in [ValueLossKind::Mse, ValueLossKind::SmoothL1] {
                        for clip_value_loss in [false, true] {
                            for entropy_coefficient in [0.0, 0.01] {
                                for reduction in [Reduction::Mean, Reduction::Sum] {
                                    let mut cfg = PpoConfig::fast();
                                    cfg.normalize_observations = normalize;
                                    cfg.activation = activation;
                                    cfg.hidden_dimensions = 16;
                                    cfg.value_loss = value_loss;
                                    cfg.clip_value_loss = clip_value_loss;
                                    cfg.entropy_coefficient = entropy_coefficient;
                                    cfg.policy_loss_reduction = reduction;
                                    cfg.value_loss_reduction = reduction;
                                    cfg.value_coefficient = 0.7;
                                    let policy = policy(&cfg, dist, cases);
                                    if normalize {
                                        let seen =
                                            Tensor::randn([50, OBS], (Kind::Float, Device::Cpu))
                                                * 3.0
                                                + 1.0;
                                        policy.update_obs_statistics(&seen).unwrap();
                                    }
                                    assert!(FusedStep::supports(&policy));
                                    let mb = minibatch(&policy, 37, 100 + cases);
                                    let mut fused = FusedStep::new(&policy);
                                    let terms = fused.loss_and_grad(&mb, &cfg, true, policy.flat());
                                    let g = fused.flat_grad(policy.num_params());
                                    let (g_ref, terms_ref) =
                                        autograd_loss_and_grad(&policy, &mb, &cfg, true);
                                    let what = format!(
                                        "{dist} normalize {normalize} {activation:?} \
                                         {value_loss:?} clip {clip_value_loss} entropy \
                                         {entropy_coefficient} {reduction:?}"
                                    );
                                    let scale = max_abs(&g_ref);
                                    assert!(scale > 1e-3, "{what}: degenerate gradient");
                                    let err = max_abs(&(&g - &g_ref)) / scale;
                                    assert!(err < 1e-5, "{what}: gradient off by {err:e} relative");
                                    if let Some(i) = policy.arch().layer_indices().log_std {
                                        let at = &policy.layout()[i];
                                        let part = |t: &Tensor| {
                                            t.narrow(0, at.offset as i64, at.len as i64)
                                        };
                                        let scale = max_abs(&part(&g_ref));
                                        assert!(
                                            scale > 1e-3,
                                            "{what}: degenerate log-std gradient"
                                        );
                                        let err = max_abs(&(part(&g) - part(&g_ref))) / scale;
                                        assert!(
                                            err < 1e-5,
                                            "{what}: log-std gradient off by {err:e}"
                                        );
                                    }
                                    let (t, t_ref) = (terms.unwrap(), terms_ref.unwrap());
                                    assert!(
                                        t.allclose(&t_ref, 1e-5, 1e-6, false),
                                        "{what}: {t:?} vs {t_ref:?}"
                                    );
                                    cases += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(cases, 128);
    }

    /// Clipping and Adam as loops against `clip_grad_norm` and `FlatAdam::step` on the same
    /// gradient, over several steps, with the norm clipped and not, for both distributions
    /// (the Gaussian's log-std among the parameters): the parameters, the moments and the
    /// fused copy of the weights agree to float rounding.
    #[test]
    fn clip_and_adam_match_the_tensor_versions() {
        for dist in [CATEGORICAL, GAUSSIAN] {
            for max_norm in [0.05, 100.0, 0.0] {
                let cfg = PpoConfig::fast();
                let policy = policy(&cfg, dist, 4);
                let mut twin = Policy::new(policy.arch(), Device::Cpu).unwrap();
                twin.load_flat(&policy.to_flat_vec().unwrap()).unwrap();
                let mut fused = FusedStep::new(&policy);
                let mut adam = FlatAdam::new(policy.flat(), cfg.adam_epsilon);
                let mut adam_ref = FlatAdam::new(twin.flat(), cfg.adam_epsilon);
                let start = policy.to_flat_vec().unwrap();
                for k in 0..5 {
                    let mb = minibatch(&policy, 64, 20 + k);
                    fused.loss_and_grad(&mb, &cfg, false, policy.flat());
                    let grad = fused.flat_grad(policy.num_params());
                    let norm = fused.clip_and_adam(&mut adam, policy.flat(), max_norm, 1e-2);
                    let norm_ref = if max_norm > 0.0 {
                        crate::optim::clip_grad_norm(&grad, max_norm)
                    } else {
                        grad.norm().double_value(&[])
                    };
                    adam_ref.step(twin.flat(), &grad, 1e-2);
                    assert!(
                        (norm - norm_ref).abs() < 1e-5 * norm_ref,
                        "{dist}: {norm} vs {norm_ref}"
                    );
                    // The next step reads the copy its Adam wrote: the twin's weights.
                    twin.load_flat(&twin.to_flat_vec().unwrap()).unwrap();
                }
                let close = |a: &Tensor, b: &Tensor| max_abs(&(a - b)) < 1e-6;
                assert!(
                    close(policy.flat(), twin.flat()),
                    "{dist} max_norm {max_norm}"
                );
                assert!(close(&adam.exp_avg, &adam_ref.exp_avg));
                assert!(close(&adam.exp_avg_sq, &adam_ref.exp_avg_sq));
                assert_eq!(adam.step, adam_ref.step);
                if let Some(i) = policy.arch().layer_indices().log_std {
                    let at = &policy.layout()[i];
                    let moved = (at.offset..at.offset + at.len)
                        .map(|j| (policy.to_flat_vec().unwrap()[j] - start[j]).abs())
                        .fold(0f32, f32::max);
                    assert!(moved > 1e-3, "{dist}: Adam left the log-std where it was");
                }
                let mut reloaded = FusedStep::new(&policy);
                reloaded.load_weights(policy.flat());
                for (a, b) in fused.weights.iter().zip(&reloaded.weights) {
                    assert!(
                        a.equal(b),
                        "{dist}: the fused copy drifted from the flat buffer"
                    );
                }
            }
        }
    }

    /// Whole updates, fused and unfused (the unfused closed form for the categorical
    /// policy, autograd for the Gaussian, which that does not cover), from the same start on
    /// the same batch: the same number of steps, metrics and parameters to float rounding;
    /// an update after `load_flat` starts from the loaded weights.
    #[test]
    fn update_matches_the_unfused_update() {
        use crate::batch::Batch;
        for dist in [CATEGORICAL, GAUSSIAN] {
            for (samples, shuffle) in [(256, true), (250, false)] {
                let mut cfg = PpoConfig::fast();
                cfg.batch_size = 64;
                cfg.shuffle = shuffle;
                cfg.entropy_coefficient = 0.01;
                let policy = policy(&cfg, dist, 3);
                let mut twin = Policy::new(policy.arch(), Device::Cpu).unwrap();
                twin.load_flat(&policy.to_flat_vec().unwrap()).unwrap();
                let mb = minibatch(&policy, samples, 9);
                let batch = Batch {
                    obs: mb.obs,
                    actions: mb.actions,
                    behavior_log_probs: mb.behavior_log_probs,
                    advantages: mb.advantages,
                    returns: mb.returns,
                    values: mb.old_values,
                    explained_variance: 0.0,
                    len: samples as usize,
                };
                let mut fused = PpoUpdater::new(policy, &cfg);
                let mut plain = PpoUpdater::new(twin, &cfg).without_fusion();
                assert!(fused.uses_fused_step() && !plain.uses_fused_step());
                assert_eq!(plain.uses_analytic_gradient(), dist.is_discrete());
                let start = fused.policy.to_flat_vec().unwrap();
                for round in 0..3 {
                    if round == 2 {
                        // Both restart from the start's weights (as a resume would).
                        fused.policy.load_flat(&start).unwrap();
                        plain.policy.load_flat(&start).unwrap();
                    }
                    let m = fused.update(&batch, &cfg, 1e-3);
                    let m_ref = plain.update(&batch, &cfg, 1e-3);
                    assert_eq!(m.gradient_steps, m_ref.gradient_steps);
                    for (a, b) in [
                        (m.policy_loss, m_ref.policy_loss),
                        (m.value_loss, m_ref.value_loss),
                        (m.entropy, m_ref.entropy),
                        (m.approx_kl, m_ref.approx_kl),
                        (m.clip_fraction, m_ref.clip_fraction),
                        (m.grad_norm, m_ref.grad_norm),
                    ] {
                        assert!(
                            (a - b).abs() < 1e-4 * (1.0 + b.abs()),
                            "{dist} {samples}: {m:?} vs {m_ref:?}"
                        );
                    }
                }
                let (a, b) = (fused.policy.flat(), plain.policy.flat());
                let moved = max_abs(&(a - Tensor::from_slice(&start)));
                assert!(moved > 1e-3, "{dist} {samples}: the updates moved nothing");
                assert!(
                    max_abs(&(a - b)) < 1e-3 * moved,
                    "{dist} {samples}: parameters drifted apart"
                );
                if let Some(i) = fused.policy.arch().layer_indices().log_std {
                    let at = &fused.policy.layout()[i];
                    let part = |t: &Tensor| t.narrow(0, at.offset as i64, at.len as i64);
                    let moved = max_abs(&(part(a) - part(&Tensor::from_slice(&start))));
                    assert!(moved > 1e-4, "{dist} {samples}: the log-std did not move");
                    assert!(
                        max_abs(&(part(a) - part(b))) < 1e-3 * moved,
                        "{dist} {samples}: the log-stds drifted apart"
                    );
                }
            }
        }
    }
}
