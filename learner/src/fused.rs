//! The closed-form gradient step of [`crate::analytic`] for the CPU, one network at a time:
//! the actor and the critic are separate networks whose gradients meet only in the global
//! norm of gradient clipping, so each is a [`Net`] of its own (three matmuls forward, five
//! backward, its part of the loss, its part of the squared norm, its Adam), and a step can
//! run the critic's half on a second thread beside the actor's (`with_critic_thread`). The
//! loss, the activations' backward pass, gradient clipping and Adam are plain loops over the
//! tensors' memory, and every work buffer is made once per minibatch size. It covers both
//! action distributions: the categorical policy's logits and the diagonal Gaussian's mean
//! are the actor head's outputs, and the Gaussian's state-independent `log_std` is one more
//! parameter tensor of the actor (its gradient summed over the minibatch, Adam over it too).
//!
//! Why: at the fast preset's sizes a step of [`crate::analytic::AnalyticGrad`] is about 75
//! libtorch calls of a few microseconds each, and its matmuls are a third of its time (the
//! Gaussian policy, which the unfused closed form does not cover, takes autograd: more
//! still). Here a network's half of a step is 10 libtorch calls (8 matmuls and 2 in-place
//! activations); what the other calls did costs a few microseconds as loops over a few
//! thousand floats. On two threads the halves overlap: a learner's update is most of a
//! run's time, and the second core is otherwise idle while the actors wait for weights.
//!
//! The second thread and the hand-over between the two are [`critic_thread`]'s. A step
//! given a flag to yield to ([`FusedStep::yield_second_core_while`]: the background
//! evaluator playing its episodes) runs both halves on the calling thread while the flag is
//! set, so that the two threads of the update do not take the evaluator's core.
//!
//! The halves do the same arithmetic in the same order on one thread or two, and the norm
//! is the actor's squared norm plus the critic's, so a run's numbers do not depend on the
//! number of threads (tested bit for bit).
//!
//! The network's parameters stay where they are, in the policy's flat buffer in
//! [`proxima_policy::PolicyArch::layout`] order (what the actors, checkpoints and PyTorch
//! see); each [`Net`] keeps a copy of its parameters as matrices (`[out, in]` per layer),
//! which its Adam step writes together with the flat buffer, and gradients shaped alike.
//! Adam's moments stay in [`FlatAdam`] in layout order. The arithmetic is the closed
//! form's; sums run in another order, so results agree to float rounding (tested against
//! autograd).

use crate::analytic::{Minibatch, Term};
use crate::config::{PpoConfig, Reduction, ValueLossKind};
use crate::distribution::HALF_LN_2PI;
use crate::network::Policy;
use crate::optim::FlatAdam;
use proxima_policy::{ActionDistribution, Activation, OBS_NORM_CLIP, OBS_NORM_EPSILON};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use tch::{Device, Kind, Tensor};

mod critic_thread;
use critic_thread::{take_job, wait_for, CriticJob, CriticThread};

/// One parameter tensor of a [`Net`]: `len` floats at `flat` in the policy's buffer, all
/// of `tensor` (an index into [`Net::weights`] and [`Net::grads`]).
#[derive(Clone, Copy, Debug)]
struct Segment {
    tensor: usize,
    flat: usize,
    len: usize,
}

/// Layer indices into [`Net::weights`]: `[w1, b1, w2, b2, w3, b3]`, then the Gaussian's
/// `log_std` `[a]` (the actor's, not in the matmuls) where the policy has one.
const W1: usize = 0;
const B1: usize = 1;
const W2: usize = 2;
const B2: usize = 3;
const W3: usize = 4;
const B3: usize = 5;
const LOG_STD: usize = 6;

/// The work buffers of one network for one minibatch size `b`.
struct NetWork {
    b: usize,
    /// `[b, obs_dim]` the (normalised) observations: one tensor shared by both networks.
    x: Tensor,
    h1: Tensor,
    h2: Tensor,
    /// `[b, heads]`: the actor's logits or mean, the critic's value.
    out: Tensor,
    /// Gradients of `out`, `h2`, `h1` (the last two overwritten by the pre-activation ones).
    dout: Tensor,
    dh2: Tensor,
    dh1: Tensor,
    /// Transposed views.
    dout_t: Tensor,
    dh2_t: Tensor,
    dh1_t: Tensor,
}

impl NetWork {
    fn new(x: &Tensor, hidden: usize, heads: usize) -> Self {
        let opts = (Kind::Float, Device::Cpu);
        let b = x.size()[0];
        let (h, a) = (hidden as i64, heads as i64);
        let dout = Tensor::zeros([b, a], opts);
        let dh2 = Tensor::zeros([b, h], opts);
        let dh1 = Tensor::zeros([b, h], opts);
        Self {
            b: b as usize,
            x: x.shallow_clone(),
            h1: Tensor::zeros([b, h], opts),
            h2: Tensor::zeros([b, h], opts),
            out: Tensor::zeros([b, a], opts),
            dout_t: dout.tr(),
            dh2_t: dh2.tr(),
            dh1_t: dh1.tr(),
            dout,
            dh2,
            dh1,
        }
    }
}

/// What the loss needs of the configuration, for a minibatch of `b` samples.
#[derive(Clone, Copy)]
struct LossScalars {
    epsilon: f32,
    /// The policy loss's factor per sample (1/b for the mean, 1 for the sum).
    policy_scale: f32,
    entropy_on: bool,
    entropy_scale: f32,
    value_loss: ValueLossKind,
    clip_value_loss: bool,
    /// `d loss / d value` per unit of the value's error (or its clamp, for smooth L1).
    value_scale: f32,
}

impl LossScalars {
    fn new(cfg: &PpoConfig, b: usize) -> Self {
        let per_sample = |r: Reduction| match r {
            Reduction::Mean => 1.0 / b as f64,
            Reduction::Sum => 1.0,
        };
        let policy_scale = per_sample(cfg.policy_loss_reduction);
        let slope = match cfg.value_loss {
            ValueLossKind::Mse => 2.0,
            ValueLossKind::SmoothL1 => 1.0,
        };
        Self {
            epsilon: cfg.epsilon as f32,
            policy_scale: policy_scale as f32,
            entropy_on: cfg.entropy_coefficient > 0.0,
            entropy_scale: (cfg.entropy_coefficient * policy_scale) as f32,
            value_loss: cfg.value_loss,
            clip_value_loss: cfg.clip_value_loss,
            value_scale: (slope * per_sample(cfg.value_loss_reduction) * cfg.value_coefficient)
                as f32,
        }
    }

    /// One sample's value loss.
    fn per_value(&self, v: f32, r: f32) -> f32 {
        let e = v - r;
        match self.value_loss {
            ValueLossKind::Mse => e * e,
            ValueLossKind::SmoothL1 => {
                if e.abs() < 1.0 {
                    0.5 * e * e
                } else {
                    e.abs() - 0.5
                }
            }
        }
    }
}

/// Sums over a minibatch of the policy's loss terms: surrogate, entropy, approximate KL,
/// clipped samples.
type PolicySums = [f64; 4];

/// The loss terms `[Term::COUNT]` as [`crate::analytic::loss_terms`] from the sums of both
/// networks' terms over a minibatch of `b`.
fn loss_terms(cfg: &PpoConfig, policy: PolicySums, value_loss_sum: f64, b: usize) -> Tensor {
    let reduce = |sum: f64, r: Reduction| match r {
        Reduction::Mean => sum / b as f64,
        Reduction::Sum => sum,
    };
    let mut objective = reduce(policy[0], cfg.policy_loss_reduction);
    if cfg.entropy_coefficient > 0.0 {
        objective += reduce(policy[1], cfg.policy_loss_reduction) * cfg.entropy_coefficient;
    }
    let n = b as f64;
    let mut t = [0f32; Term::COUNT];
    t[Term::PolicyLoss as usize] = -objective as f32;
    t[Term::ValueLoss as usize] = reduce(value_loss_sum, cfg.value_loss_reduction) as f32;
    t[Term::Entropy as usize] = (policy[1] / n) as f32;
    t[Term::ApproxKl as usize] = (policy[2] / n) as f32;
    t[Term::ClipFraction as usize] = (policy[3] / n) as f32;
    Tensor::from_slice(&t)
}

/// Floats of a buffer lent to the critic's thread for one step (a minibatch column, the
/// policy's flat buffer, Adam's moments): the step that lends them does not return before
/// that thread is done reading the columns, and the end of an update waits for its Adam
/// ([`FusedStep::settle`]); the two threads write disjoint ranges of the buffers.
#[derive(Clone, Copy)]
struct Lent {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: see the type's comment: a `Lent` is only dereferenced while its buffer is alive
// and no other thread touches the same floats.
unsafe impl Send for Lent {}

impl Lent {
    fn of(t: &Tensor) -> Self {
        debug_assert!(t.is_contiguous() && t.kind() == Kind::Float && t.device() == Device::Cpu);
        Self {
            ptr: t.data_ptr() as *mut f32,
            len: t.numel(),
        }
    }

    /// Floats `[start, start + len)`.
    ///
    /// # Safety
    /// The buffer is alive and no one else reads or writes that range meanwhile.
    #[allow(clippy::mut_from_ref)]
    unsafe fn range(&self, start: usize, len: usize) -> &mut [f32] {
        assert!(start + len <= self.len, "a lent range out of its buffer");
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), len) }
    }
}

/// One Adam step as both networks take it: the clip factor of the global norm and Adam's
/// coefficients at this step, on the flat buffer and the moments.
#[derive(Clone, Copy)]
struct AdamStep {
    scale: f32,
    w1: f32,
    b2: f32,
    c2: f32,
    sqrt_bias2: f32,
    eps: f32,
    step: f32,
    flat: Lent,
    exp_avg: Lent,
    exp_avg_sq: Lent,
}

impl AdamStep {
    /// The step after a gradient of `norm` (finite), clipped to `max_norm` (none when 0) at
    /// `lr`; counts the step in `adam`.
    fn next(adam: &mut FlatAdam, flat: &Tensor, norm: f64, max_norm: f64, lr: f64) -> Self {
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
        Self {
            scale,
            w1: (1.0 - adam.beta1) as f32,
            b2: adam.beta2 as f32,
            c2: (1.0 - adam.beta2) as f32,
            sqrt_bias2: bias2.sqrt() as f32,
            eps: adam.epsilon as f32,
            step: (-lr / bias1) as f32,
            flat: Lent::of(flat),
            exp_avg: Lent::of(&adam.exp_avg),
            exp_avg_sq: Lent::of(&adam.exp_avg_sq),
        }
    }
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

/// One network of the policy, the actor or the critic: its copy of the parameters, its
/// gradients, its work buffers.
struct Net {
    activation: Activation,
    hidden: usize,
    /// The head's width: the actor's outputs (the categorical policy's actions, the
    /// Gaussian's action dimensions), 1 for the critic.
    heads: usize,
    /// Whether this is the diagonal Gaussian policy's actor (it has `log_std`).
    gaussian: bool,
    /// `[h, d]`, `[1, h]`, `[h, h]`, `[1, h]`, `[heads, h]`, `[1, heads]`, and for the
    /// Gaussian's actor `log_std` `[heads]`.
    weights: Vec<Tensor>,
    /// `weights[W1..=B3]`, the matrices transposed `[in, out]` (views), at the weights' indices.
    weights_t: [Tensor; 6],
    /// Gradients, shaped as `weights`.
    grads: Vec<Tensor>,
    segments: Vec<Segment>,
    /// One per minibatch size met (an epoch has at most two: full and the remainder).
    work: Vec<NetWork>,
}

impl Net {
    /// The actor (`critic` false) or the critic of `policy`.
    fn new(policy: &Policy, critic: bool) -> Self {
        let arch = policy.arch();
        let gaussian = !critic && matches!(arch.action, ActionDistribution::DiagGaussian { .. });
        let heads = if critic {
            1
        } else {
            arch.action.head_outputs()
        };
        let (d, h, a) = (arch.obs_dim as i64, arch.hidden as i64, heads as i64);
        let opts = (Kind::Float, Device::Cpu);
        let shapes: [&[i64]; 6] = [&[h, d], &[1, h], &[h, h], &[1, h], &[a, h], &[1, a]];
        let tensors = || -> Vec<Tensor> {
            let mut v: Vec<Tensor> = shapes.iter().map(|s| Tensor::zeros(*s, opts)).collect();
            if gaussian {
                v.push(Tensor::zeros([a], opts));
            }
            v
        };
        let (weights, grads) = (tensors(), tensors());
        let weights_t = std::array::from_fn(|i| {
            if i % 2 == 0 {
                weights[i].tr()
            } else {
                weights[i].shallow_clone()
            }
        });
        let layout = policy.layout();
        let idx = arch.layer_indices();
        let trunk = if critic { idx.critic } else { idx.actor };
        let mut segments = Vec::new();
        for (layer, &w) in trunk.iter().enumerate() {
            for (part, entry) in [(0, w), (1, w + 1)] {
                let tensor = 2 * layer + part;
                assert_eq!(layout[entry].len, weights[tensor].numel());
                segments.push(Segment {
                    tensor,
                    flat: layout[entry].offset,
                    len: layout[entry].len,
                });
            }
        }
        if let (Some(i), true) = (idx.log_std, gaussian) {
            segments.push(Segment {
                tensor: LOG_STD,
                flat: layout[i].offset,
                len: layout[i].len,
            });
        }
        Self {
            activation: arch.activation,
            hidden: arch.hidden,
            heads,
            gaussian,
            weights,
            weights_t,
            grads,
            segments,
            work: Vec::new(),
        }
    }

    /// Copies this network's parameters from the policy's flat buffer.
    fn load_weights(&mut self, src: &[f32]) {
        for s in &self.segments {
            floats_mut(&self.weights[s.tensor]).copy_from_slice(&src[s.flat..s.flat + s.len]);
        }
    }

    /// This network's gradient into its places of a flat `[P]` buffer.
    fn write_grad(&self, out: &mut [f32]) {
        for s in &self.segments {
            out[s.flat..s.flat + s.len].copy_from_slice(floats(&self.grads[s.tensor]));
        }
    }

    /// Makes the work buffers for the minibatch size of `x` (a size met for the first time).
    fn add_work(&mut self, x: &Tensor) {
        self.work.push(NetWork::new(x, self.hidden, self.heads));
    }

    fn work(&self, b: usize) -> &NetWork {
        self.work
            .iter()
            .find(|w| w.b == b)
            .expect("work buffers are made before a step")
    }

    fn activate(&self, t: &Tensor) {
        let _ = match self.activation {
            Activation::Tanh => t.shallow_clone().tanh_(),
            Activation::Relu => t.shallow_clone().relu_(),
        };
    }

    /// Three matmuls: the head's outputs for the observations in `w.x`.
    fn forward(&self, w: &NetWork) {
        let wt = &self.weights_t;
        let _ = self.weights[B1].addmm_out(&w.h1, &w.x, &wt[W1]);
        self.activate(&w.h1);
        let _ = self.weights[B2].addmm_out(&w.h2, &w.h1, &wt[W2]);
        self.activate(&w.h2);
        let _ = self.weights[B3].addmm_out(&w.out, &w.h2, &wt[W3]);
    }

    /// Five matmuls, the activations and bias sums as loops: the gradients from `w.dout`
    /// (and the head bias's gradient, which the loss rows wrote).
    fn backward(&self, w: &NetWork) {
        let g = &self.grads;
        let _ = w.dout_t.mm_out(&g[W3], &w.h2);
        let _ = w.dout.mm_out(&w.dh2, &self.weights[W3]);
        self.activation_backward(&w.dh2, &w.h2, &g[B2], w.b);
        let _ = w.dh2_t.mm_out(&g[W2], &w.h1);
        let _ = w.dh2.mm_out(&w.dh1, &self.weights[W2]);
        self.activation_backward(&w.dh1, &w.h1, &g[B1], w.b);
        let _ = w.dh1_t.mm_out(&g[W1], &w.x);
    }

    /// `dh` (overwritten with `d loss / d z`) from the activation's output `h`, and the bias
    /// gradient `[1, width]` (the sum over the minibatch).
    fn activation_backward(&self, dh: &Tensor, h: &Tensor, bias_grad: &Tensor, b: usize) {
        let (dh, h, gb) = (floats_mut(dh), floats(h), floats_mut(bias_grad));
        let w = self.hidden;
        gb.fill(0.0);
        for row in 0..b {
            let at = row * w;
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

    /// The actor's part of the loss on `mb`: its gradient with respect to the head (logits
    /// or the Gaussian's mean) into `dout`, the head bias's gradient and the Gaussian's
    /// `log_std` gradient, row by row (the closed form of [`crate::analytic`]; for the
    /// Gaussian, `d log pi / d mean = z / s` and `d log pi / d log_std = z^2 - 1` with
    /// `z = (x - mean) / s`, `s = exp(log_std)`, and the entropy
    /// `sum log_std + a (1/2 + ln(2 pi)/2)`, whose gradient is 1 per component and row);
    /// the sums of its terms when `measure`.
    fn policy_rows(
        &self,
        w: &NetWork,
        mb: &Minibatch,
        loss: &LossScalars,
        measure: bool,
    ) -> PolicySums {
        let (b, a) = (w.b, self.heads);
        let (out, dout, gb3) = (
            floats(&w.out),
            floats_mut(&w.dout),
            floats_mut(&self.grads[B3]),
        );
        let (blp, adv) = (column(&mb.behavior_log_probs), column(&mb.advantages));
        let (blp, adv) = (floats(&blp), floats(&adv));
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
        let (eps, minus_scale) = (loss.epsilon, loss.policy_scale);
        let (entropy_on, entropy_scale) = (loss.entropy_on, loss.entropy_scale);
        let mut sums = [0f64; 4];
        // Per row: the categorical log-probabilities, or the Gaussian's z.
        let mut scratch = vec![0f32; a];
        let mut gb_actor = vec![0f32; a];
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
            if measure {
                sums[0] += unclipped.min(clipped) as f64;
                sums[1] += entropy as f64;
                sums[2] += (log_ratio.exp() - 1.0 - log_ratio) as f64;
                sums[3] += ((ratio - 1.0).abs() > eps) as u8 as f64;
            }
        }
        gb3.copy_from_slice(&gb_actor);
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
        sums
    }

    /// The critic's part of the loss: its gradient with respect to the value into `dout`
    /// and the head bias's gradient, row by row, from the returns and the values of the
    /// rollout (`old`, for the clipped value loss); the sum of the value loss when
    /// `measure`.
    fn value_rows(
        &self,
        w: &NetWork,
        ret: &[f32],
        old: &[f32],
        loss: &LossScalars,
        measure: bool,
    ) -> f64 {
        let (values, dout) = (floats(&w.out), floats_mut(&w.dout));
        let eps = loss.epsilon;
        let mut gb_value = 0f32;
        let mut sum = 0f64;
        for row in 0..w.b {
            let v = values[row];
            let error = v - ret[row];
            let mut dv = match loss.value_loss {
                ValueLossKind::Mse => error,
                ValueLossKind::SmoothL1 => error.clamp(-1.0, 1.0),
            };
            let mut value_loss = 0f32;
            if loss.clip_value_loss || measure {
                value_loss = loss.per_value(v, ret[row]);
            }
            if loss.clip_value_loss {
                let delta = v - old[row];
                let clipped_v = old[row] + delta.clamp(-eps, eps);
                let per_clipped = loss.per_value(clipped_v, ret[row]);
                // The clipped side has zero gradient only where its clamp is active; where
                // it is not, both sides are l(v) up to rounding, with the same gradient
                // (a comparison of the two would be decided by rounding).
                if delta.abs() > eps && value_loss < per_clipped {
                    dv = 0.0;
                }
                value_loss = value_loss.max(per_clipped);
            }
            let dvalue = dv * loss.value_scale;
            dout[row] = dvalue;
            gb_value += dvalue;
            if measure {
                sum += value_loss as f64;
            }
        }
        floats_mut(&self.grads[B3])[0] = gb_value;
        sum
    }

    /// The actor's half of the gradient on `mb` (its observations loaded in the shared
    /// work buffer of size `b`): forward, the policy's rows, backward; the terms' sums.
    fn policy_half(
        &self,
        mb: &Minibatch,
        loss: &LossScalars,
        measure: bool,
        b: usize,
    ) -> PolicySums {
        let w = self.work(b);
        self.forward(w);
        let sums = self.policy_rows(w, mb, loss, measure);
        self.backward(w);
        sums
    }

    /// The critic's half, from the minibatch's returns and rollout values: the value
    /// loss's sum.
    fn value_half(
        &self,
        b: usize,
        ret: &[f32],
        old: &[f32],
        loss: &LossScalars,
        measure: bool,
    ) -> f64 {
        let w = self.work(b);
        self.forward(w);
        let sum = self.value_rows(w, ret, old, loss, measure);
        self.backward(w);
        sum
    }

    /// The squared norm of this network's gradient.
    fn squared_norm(&self) -> f64 {
        // Eight partial sums, so that the loop vectorises (one running sum cannot: each add
        // waits for the last).
        let mut lanes = [0f64; 8];
        for s in &self.segments {
            let g = floats(&self.grads[s.tensor]);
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
        lanes.iter().sum()
    }

    /// `s` on this network's parameters: the flat buffer's, this copy's, and their moments.
    fn adam(&self, s: &AdamStep) {
        let (scale, w1, b2, c2) = (s.scale, s.w1, s.b2, s.c2);
        let (sqrt_bias2, eps, step) = (s.sqrt_bias2, s.eps, s.step);
        for seg in &self.segments {
            let g = floats(&self.grads[seg.tensor]);
            let fused = floats_mut(&self.weights[seg.tensor]);
            // SAFETY: the buffers outlive the step (`Lent`), and a network's segments are its
            // own parameters: no other thread touches these ranges meanwhile.
            let (m, v, p) = unsafe {
                (
                    s.exp_avg.range(seg.flat, seg.len),
                    s.exp_avg_sq.range(seg.flat, seg.len),
                    s.flat.range(seg.flat, seg.len),
                )
            };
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
    }
}

/// The critic, locked (a thread that panicked holding it leaves it to no one).
fn lock(critic: &Mutex<Net>) -> MutexGuard<'_, Net> {
    critic
        .lock()
        .expect("the critic's update thread panicked during a step")
}

/// The fused gradient step of one policy (see the module comment).
pub struct FusedStep {
    obs_dim: usize,
    /// Flat-buffer offsets of `obs_rms.mean` and `.var`, when the policy normalises.
    obs_rms: Option<(usize, usize)>,
    /// `[b, obs_dim]` the (normalised) observations with their `b`, one per minibatch size met.
    inputs: Vec<(usize, Tensor)>,
    actor: Net,
    /// Behind a lock: the critic's thread holds it for the critic's half of a step.
    critic: Arc<Mutex<Net>>,
    critic_thread: Option<CriticThread>,
    /// While set, steps run on this thread alone (the second core is someone else's).
    yield_to: Option<Arc<AtomicBool>>,
    /// Steps whose critic half this thread took back from the critic's thread.
    taken_back: u64,
    /// Steps run on this thread alone because `yield_to` was set.
    yielded: u64,
}

impl FusedStep {
    /// Whether this step covers `policy`: a categorical or diagonal Gaussian policy with a
    /// separate actor and critic, no dropout, on the CPU (everything else keeps
    /// [`crate::analytic`] or autograd).
    pub fn supports(policy: &Policy) -> bool {
        let arch = policy.arch();
        arch.dropout == 0.0 && !arch.shared_backbone && policy.device() == Device::Cpu
    }

    /// The step for `policy` (one that [`FusedStep::supports`]), its weights copied in, on
    /// the calling thread alone.
    pub fn new(policy: &Policy) -> Self {
        let arch = policy.arch();
        let obs_rms = arch
            .layer_indices()
            .obs_rms
            .map(|i| (policy.layout()[i].offset, policy.layout()[i + 1].offset));
        let mut step = Self {
            obs_dim: arch.obs_dim,
            obs_rms,
            inputs: Vec::new(),
            actor: Net::new(policy, false),
            critic: Arc::new(Mutex::new(Net::new(policy, true))),
            critic_thread: None,
            yield_to: None,
            taken_back: 0,
            yielded: 0,
        };
        step.load_weights(policy.flat());
        step
    }

    /// The same step with the critic's half of every [`FusedStep::step`] on a thread of its
    /// own: the same numbers, bit for bit.
    pub fn with_critic_thread(mut self) -> Self {
        if self.critic_thread.is_none() {
            self.critic_thread = Some(CriticThread::start(self.critic.clone()));
        }
        self
    }

    /// The same step without the critic's thread (stopped when it had one).
    pub fn on_one_thread(mut self) -> Self {
        self.critic_thread = None;
        self
    }

    /// Steps on the critic's thread (where the step has one) only while `flag` is clear: a
    /// step that finds it set runs both halves here (the same numbers). The learner passes
    /// the background evaluator's "playing" flag, so that an update and a judgement do not
    /// compete for the second core.
    pub fn yield_second_core_while(&mut self, flag: Arc<AtomicBool>) {
        self.yield_to = Some(flag);
    }

    /// Steps so far run on the calling thread alone because the flag of
    /// [`FusedStep::yield_second_core_while`] was set.
    pub fn steps_yielded(&self) -> u64 {
        self.yielded
    }

    /// Threads a step runs on: 1, or 2 with the critic's thread.
    pub fn threads(&self) -> usize {
        1 + self.critic_thread.is_some() as usize
    }

    /// Steps so far whose critic half ran on the calling thread after all, the critic's
    /// thread not having started it by the end of the actor's half.
    pub fn steps_taken_back(&self) -> u64 {
        self.taken_back
    }

    /// Waits until the critic's thread has finished its last step (its Adam runs on after
    /// [`FusedStep::step`] returns): before anything reads the parameters or the moments.
    pub fn settle(&self) {
        drop(lock(&self.critic));
    }

    /// Copies the parameters from the policy's flat buffer (after anything but this
    /// module's Adam changed them: a load, a resume).
    pub fn load_weights(&mut self, flat: &Tensor) {
        let src = floats(flat);
        self.actor.load_weights(src);
        lock(&self.critic).load_weights(src);
    }

    /// Writes `mb`'s observations (normalised as `Policy::normalized_obs`) into the shared
    /// work buffer of its size, made with both networks' buffers on first use; the size.
    fn load_input(&mut self, mb: &Minibatch, flat: &Tensor) -> usize {
        let b = mb.obs.size()[0] as usize;
        let k = match self.inputs.iter().position(|(size, _)| *size == b) {
            Some(k) => k,
            None => {
                let x = Tensor::zeros([b as i64, self.obs_dim as i64], (Kind::Float, Device::Cpu));
                self.actor.add_work(&x);
                lock(&self.critic).add_work(&x);
                self.inputs.push((b, x));
                self.inputs.len() - 1
            }
        };
        let d = self.obs_dim;
        let (x, obs) = (floats_mut(&self.inputs[k].1), column(&mb.obs));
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
        b
    }

    /// The gradient of the PPO loss on `mb` into both networks' gradient buffers, on this
    /// thread (the policy's parameters are read from this step's copy, its observation
    /// statistics from `flat`); with `measure`, the loss terms `[Term::COUNT]` as
    /// [`crate::analytic::loss_terms`].
    pub fn loss_and_grad(
        &mut self,
        mb: &Minibatch,
        cfg: &PpoConfig,
        measure: bool,
        flat: &Tensor,
    ) -> Option<Tensor> {
        let _guard = tch::no_grad_guard();
        let b = self.load_input(mb, flat);
        let loss = LossScalars::new(cfg, b);
        let policy = self.actor.policy_half(mb, &loss, measure, b);
        let (ret, old) = (column(&mb.returns), column(&mb.old_values));
        let critic = lock(&self.critic);
        let value = critic.value_half(b, floats(&ret), floats(&old), &loss, measure);
        measure.then(|| loss_terms(cfg, policy, value, b))
    }

    /// Global gradient-norm clipping to `max_norm` (none when 0) and one Adam step at `lr`
    /// on the policy's flat buffer and this step's copy of it, as
    /// [`crate::optim::clip_grad_norm`] then [`FlatAdam::step`], on the gradients of the
    /// last [`FusedStep::loss_and_grad`], on this thread. Returns the norm before clipping;
    /// a norm that is not finite takes no step (the caller skips it).
    pub fn clip_and_adam(
        &mut self,
        adam: &mut FlatAdam,
        flat: &Tensor,
        max_norm: f64,
        lr: f64,
    ) -> f64 {
        let critic = lock(&self.critic);
        let norm = (self.actor.squared_norm() + critic.squared_norm()).sqrt();
        if norm.is_finite() {
            let step = AdamStep::next(adam, flat, norm, max_norm, lr);
            self.actor.adam(&step);
            critic.adam(&step);
        }
        norm
    }

    /// One whole gradient step on `mb`: [`FusedStep::loss_and_grad`] then
    /// [`FusedStep::clip_and_adam`], with the critic's half on its thread where the step
    /// has one (its Adam may still run when this returns: [`FusedStep::settle`]). Returns
    /// the norm before clipping and the loss terms when `measure`.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        mb: &Minibatch,
        cfg: &PpoConfig,
        measure: bool,
        adam: &mut FlatAdam,
        flat: &Tensor,
        max_norm: f64,
        lr: f64,
    ) -> (f64, Option<Tensor>) {
        let yields = self.critic_thread.is_some()
            && (self.yield_to.as_ref()).is_some_and(|f| f.load(Ordering::Acquire));
        if self.critic_thread.is_none() || yields {
            self.yielded += yields as u64;
            // The critic's Adam of the previous step may still run on its thread: the
            // critic's lock in both calls waits for it.
            let terms = self.loss_and_grad(mb, cfg, measure, flat);
            return (self.clip_and_adam(adam, flat, max_norm, lr), terms);
        }
        let _guard = tch::no_grad_guard();
        let b = self.load_input(mb, flat);
        let loss = LossScalars::new(cfg, b);
        // Kept alive until the critic's half has read them (its `CriticDone`).
        let (ret, old) = (column(&mb.returns), column(&mb.old_values));
        let thread = self.critic_thread.as_ref().expect("checked above");
        let gone = "the critic's update thread stopped";
        *thread.slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(CriticJob {
            b,
            returns: Lent::of(&ret),
            old_values: Lent::of(&old),
            loss,
            measure,
        });
        thread.posted.as_ref().expect(gone).send(()).expect(gone);
        let policy = self.actor.policy_half(mb, &loss, measure, b);
        let actor_squared = self.actor.squared_norm();
        // The critic's half: done by its thread, or here when that has not started it.
        let (critic, here) = match take_job(&thread.slot) {
            Some(job) => {
                self.taken_back += 1;
                let net = lock(&self.critic);
                (job.run(&net), Some(net))
            }
            None => (wait_for(&thread.done).expect(gone), None),
        };
        drop((ret, old));
        let norm = (actor_squared + critic.squared_norm).sqrt();
        let step = norm
            .is_finite()
            .then(|| AdamStep::next(adam, flat, norm, max_norm, lr));
        match &here {
            Some(net) => {
                if let Some(step) = &step {
                    net.adam(step);
                }
            }
            None => thread.adam.send(step).expect(gone),
        }
        if let Some(step) = &step {
            self.actor.adam(step);
        }
        let terms = measure.then(|| loss_terms(cfg, policy, critic.value_loss_sum, b));
        (norm, terms)
    }

    /// The gradient of the last step as a flat `[P]` tensor in layout order (zero where
    /// the policy has untrained entries): for tests and checks.
    pub fn flat_grad(&self, num_params: usize) -> Tensor {
        let mut out = vec![0f32; num_params];
        self.actor.write_grad(&mut out);
        lock(&self.critic).write_grad(&mut out);
        Tensor::from_slice(&out)
    }

    /// Holds the critic's thread off jobs (or lets it take them again): every step's critic
    /// half is then taken back (for tests).
    #[cfg(test)]
    fn hold_critic_thread(&self, held: bool) {
        let thread = self.critic_thread.as_ref().expect("a critic thread");
        thread.held.store(held, std::sync::atomic::Ordering::SeqCst);
    }

    /// Both networks' copies of the parameters, actor first (for tests).
    #[cfg(test)]
    fn weight_copies(&self) -> Vec<Tensor> {
        let critic = lock(&self.critic);
        self.actor
            .weights
            .iter()
            .chain(&critic.weights)
            .map(|t| t.copy())
            .collect()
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

    /// A batch of `samples` as [`minibatch`] makes them.
    fn batch(policy: &Policy, samples: i64, seed: i64) -> crate::batch::Batch {
        let mb = minibatch(policy, samples, seed);
        crate::batch::Batch {
            obs: mb.obs,
            actions: mb.actions,
            behavior_log_probs: mb.behavior_log_probs,
            advantages: mb.advantages,
            returns: mb.returns,
            values: mb.old_values,
            explained_variance: 0.0,
            len: samples as usize,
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
        let _rng = crate::test_rng::exclusive();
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
        let _rng = crate::test_rng::exclusive();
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
                for (a, b) in fused.weight_copies().iter().zip(&reloaded.weight_copies()) {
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
        let _rng = crate::test_rng::exclusive();
        for dist in [CATEGORICAL, GAUSSIAN] {
            for (samples, shuffle) in [(256, true), (250, false)] {
                let mut cfg = PpoConfig::fast();
                cfg.batch_size = 64;
                cfg.shuffle = shuffle;
                cfg.entropy_coefficient = 0.01;
                let policy = policy(&cfg, dist, 3);
                let mut twin = Policy::new(policy.arch(), Device::Cpu).unwrap();
                twin.load_flat(&policy.to_flat_vec().unwrap()).unwrap();
                let batch = batch(&policy, samples, 9);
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

    /// Gradient steps of one update of 250 samples at `cfg`'s epochs and minibatch 64 (no
    /// early stop).
    fn steps_per_update(cfg: &PpoConfig) -> u64 {
        cfg.ppo_steps as u64 * 4
    }

    /// Whole updates with the critic's half of every step on a thread of its own, taken
    /// back by the actor's thread, and on the caller's alone: the same metrics, parameters
    /// and moments, bit for bit, for both distributions, with the loss terms measured every
    /// epoch or only in the last, and minibatches of two sizes (250 = 3 x 64 + 58).
    #[test]
    fn updates_on_two_threads_are_the_updates_on_one_bit_for_bit() {
        let _rng = crate::test_rng::exclusive();
        for dist in [CATEGORICAL, GAUSSIAN] {
            for target_kl in [0.0, 10.0] {
                let mut cfg = PpoConfig::fast();
                cfg.batch_size = 64;
                cfg.entropy_coefficient = 0.01;
                cfg.target_kl = target_kl;
                let policy = policy(&cfg, dist, 5);
                let mut twin = Policy::new(policy.arch(), Device::Cpu).unwrap();
                twin.load_flat(&policy.to_flat_vec().unwrap()).unwrap();
                let batch = batch(&policy, 250, 11);
                let mut held = Policy::new(policy.arch(), Device::Cpu).unwrap();
                held.load_flat(&policy.to_flat_vec().unwrap()).unwrap();
                let mut one = PpoUpdater::new(policy, &cfg).with_update_threads(1);
                let mut two = PpoUpdater::new(twin, &cfg).with_update_threads(2);
                // Its critic thread held off every job of the first two updates: the
                // actor's thread takes each back, and then some of the third's or none.
                let mut back = PpoUpdater::new(held, &cfg).with_update_threads(2);
                // Yielding the second core in the first and last update (the flag an
                // evaluator sets while it plays), not in the second: the paths alternate.
                let mut yielder = Policy::new(one.policy.arch(), Device::Cpu).unwrap();
                yielder
                    .load_flat(&one.policy.to_flat_vec().unwrap())
                    .unwrap();
                let mut yielding = PpoUpdater::new(yielder, &cfg).with_update_threads(2);
                let evaluator_plays = Arc::new(AtomicBool::new(false));
                yielding.yield_second_core_while(evaluator_plays.clone());
                assert_eq!((one.update_threads(), two.update_threads()), (1, 2));
                let start = one.policy.to_flat_vec().unwrap();
                for round in 0..3 {
                    let held = back.fused_step().expect("the fused step");
                    held.hold_critic_thread(round < 2);
                    evaluator_plays.store(round != 1, Ordering::Release);
                    let a = one.update(&batch, &cfg, 1e-3);
                    let b = two.update(&batch, &cfg, 1e-3);
                    let c = back.update(&batch, &cfg, 1e-3);
                    let d = yielding.update(&batch, &cfg, 1e-3);
                    assert_eq!(format!("{a:?}"), format!("{b:?}"), "{dist} round {round}");
                    assert_eq!(format!("{a:?}"), format!("{c:?}"), "{dist} round {round}");
                    assert_eq!(format!("{a:?}"), format!("{d:?}"), "{dist} round {round}");
                }
                let taken_back = back.fused_step().unwrap().steps_taken_back();
                assert!(taken_back >= 2 * steps_per_update(&cfg), "{taken_back}");
                let yielded = yielding.fused_step().unwrap().steps_yielded();
                assert_eq!(yielded, 2 * steps_per_update(&cfg), "steps yielded");
                assert_eq!(two.fused_step().unwrap().steps_yielded(), 0);
                assert!(
                    one.policy.flat().equal(yielding.policy.flat()),
                    "{dist} target_kl {target_kl}: yielding"
                );
                assert!(
                    one.adam.exp_avg_sq.equal(&yielding.adam.exp_avg_sq),
                    "{dist} target_kl {target_kl}: yielding"
                );
                let what = format!("{dist} target_kl {target_kl}");
                let moved = max_abs(&(one.policy.flat() - Tensor::from_slice(&start)));
                assert!(moved > 1e-3, "{what}: the updates moved nothing");
                assert!(
                    one.policy.flat().equal(two.policy.flat()),
                    "{what}: parameters"
                );
                assert!(
                    one.adam.exp_avg.equal(&two.adam.exp_avg),
                    "{what}: first moments"
                );
                assert!(
                    one.adam.exp_avg_sq.equal(&two.adam.exp_avg_sq),
                    "{what}: second"
                );
                assert_eq!(one.adam.step, two.adam.step);
                assert!(
                    one.policy.flat().equal(back.policy.flat()),
                    "{what}: taken back"
                );
                assert!(
                    one.adam.exp_avg_sq.equal(&back.adam.exp_avg_sq),
                    "{what}: taken back"
                );
            }
        }
    }
}
