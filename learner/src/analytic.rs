//! The PPO loss's gradient written out in closed form: the network's forward pass, the
//! derivative of the loss with respect to the logits and values, and the backward pass of
//! each linear layer, as plain libtorch calls with no autograd graph.
//!
//! Why: for CartPole-sized networks a gradient step is a few dozen tiny tensor operations,
//! and autograd roughly doubles the cost of each (graph nodes, saved tensors, the backward
//! engine) on top of the operations the backward pass itself adds. Written out, the policy
//! gradient of the clipped surrogate is one mask and a product
//! (`d loss / d logits = scale · r·A · [rA <= clip(r)A] · (softmax - onehot)`), and each
//! layer's backward pass is two matrix products and a column sum that write straight into
//! the flat gradient buffer, which is then the optimizer's input without a flatten.
//!
//! [`crate::update`] uses this path for every categorical network without dropout that
//! [`crate::fused`] (the same arithmetic with actor and critic fused, on the CPU) does not
//! cover: a shared backbone, a CUDA device; the autograd path
//! stays the specification (the tests below hold the two equal for every option) and
//! covers dropout and the Gaussian policies [`crate::fused`] does not (a shared backbone,
//! CUDA).

use crate::config::{PpoConfig, Reduction, ValueLossKind};
use crate::loss;
use crate::network::Policy;
use proxima_policy::{Activation, LayerIndices};
use tch::{Kind, Tensor};

/// One minibatch as the loss sees it: `obs` `[B, obs_dim]`, `actions` `[B]` (int64) or
/// `[B, action_dim]` (f32), `actions_onehot` `[B, A]` (f32; for the closed form of a
/// categorical policy only), the rest `[B]`.
pub struct Minibatch {
    pub obs: Tensor,
    pub actions: Tensor,
    pub actions_onehot: Option<Tensor>,
    pub behavior_log_probs: Tensor,
    pub advantages: Tensor,
    pub returns: Tensor,
    pub old_values: Tensor,
}

/// The loss terms of a minibatch, by their position in [`loss_terms`]' tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Term {
    /// The policy loss (surrogate and entropy bonus, negated), as reduced.
    PolicyLoss,
    /// The value loss, as reduced, before `value_coefficient`.
    ValueLoss,
    /// The mean entropy.
    Entropy,
    /// The approximate KL(old || new).
    ApproxKl,
    /// The fraction of ratios outside the clip range.
    ClipFraction,
}

impl Term {
    /// Number of terms.
    pub const COUNT: usize = 5;
}

/// The minibatch's loss terms, for the metrics: `[Term::COUNT]` in the order of [`Term`].
pub fn loss_terms(
    cfg: &PpoConfig,
    surrogate: &Tensor,
    entropy: &Tensor,
    value_loss: &Tensor,
    log_ratio: &Tensor,
    ratio: &Tensor,
) -> Tensor {
    let mut objective = loss::reduce(surrogate, cfg.policy_loss_reduction);
    if cfg.entropy_coefficient > 0.0 {
        objective += loss::reduce(entropy, cfg.policy_loss_reduction) * cfg.entropy_coefficient;
    }
    Tensor::stack(
        &[
            -objective,
            loss::reduce(value_loss, cfg.value_loss_reduction),
            entropy.mean(Kind::Float),
            loss::approx_kl(log_ratio),
            loss::clip_fraction(ratio, cfg.epsilon),
        ],
        0,
    )
}

/// The closed-form gradient of one network: views of its parameters and of a flat gradient
/// buffer laid out like them.
pub struct AnalyticGrad {
    activation: Activation,
    /// Where each layer sits in the parameter order.
    layers: LayerIndices,
    /// `[P]`, rewritten whole by every [`AnalyticGrad::loss_and_grad`].
    grad: Tensor,
    /// The parameters, layout order, shaped (views of the policy's flat buffer).
    params: Vec<Tensor>,
    /// The weights transposed (`[in, out]` views), at the weights' indices; biases repeat.
    params_t: Vec<Tensor>,
    /// Views of `grad`, layout order, shaped.
    grads: Vec<Tensor>,
}

impl AnalyticGrad {
    /// Whether the closed form covers this network: a categorical policy without dropout.
    /// Dropout and the Gaussian policy of continuous actions take the autograd gradient
    /// ([`crate::update::autograd_loss_and_grad`]).
    pub fn supports(policy: &Policy) -> bool {
        policy.arch().dropout == 0.0 && policy.arch().action.is_discrete()
    }

    /// Views into `policy`'s flat buffer. The views stay valid because every parameter
    /// update (Adam, `load_flat`) writes the buffer in place.
    pub fn new(policy: &Policy) -> Self {
        let flat = policy.flat();
        let grad = flat.zeros_like();
        let shaped = |t: &Tensor| -> Vec<Tensor> {
            policy
                .layout()
                .iter()
                .map(|p| {
                    let shape: Vec<i64> = p.shape.iter().map(|&d| d as i64).collect();
                    t.narrow(0, p.offset as i64, p.len as i64)
                        .view(shape.as_slice())
                })
                .collect()
        };
        let params = shaped(flat);
        let params_t = params
            .iter()
            .map(|p| {
                if p.dim() == 2 {
                    p.tr()
                } else {
                    p.shallow_clone()
                }
            })
            .collect();
        let grads = shaped(&grad);
        Self {
            activation: policy.arch().activation,
            layers: policy.arch().layer_indices(),
            grad,
            params,
            params_t,
            grads,
        }
    }

    /// As [`Policy::normalized_obs`], from the views of the buffer.
    fn normalized_obs(&self, obs: &Tensor) -> Tensor {
        match self.layers.obs_rms {
            None => obs.shallow_clone(),
            Some(i) => ((obs - &self.params[i])
                / (&self.params[i + 1] + proxima_policy::OBS_NORM_EPSILON).sqrt())
            .clamp(
                -proxima_policy::OBS_NORM_CLIP,
                proxima_policy::OBS_NORM_CLIP,
            ),
        }
    }

    fn activate(&self, mut z: Tensor) -> Tensor {
        match self.activation {
            Activation::Tanh => z.tanh_(),
            Activation::Relu => z.relu_(),
        }
    }

    /// `d loss / d z` from `d loss / d h` for `h = activation(z)`, from the output `h`.
    fn activation_backward(&self, grad: &Tensor, out: &Tensor) -> Tensor {
        match self.activation {
            Activation::Tanh => Tensor::tanh_backward(grad, out),
            // relu(z) > 0 exactly where z > 0.
            Activation::Relu => out.threshold_backward(grad, 0.0),
        }
    }

    /// Linear layer `weight` (index `w`, bias `w + 1`): `x W^T + b`.
    fn linear(&self, x: &Tensor, w: usize) -> Tensor {
        self.params[w + 1].addmm(x, &self.params_t[w])
    }

    /// Backward pass of linear layer `w` with input `x` and output gradient `dy` `[B, out]`:
    /// writes `dW = dy^T x` and `db = sum_B dy` into the gradient buffer; returns `dx`
    /// when asked.
    fn linear_backward(&self, dy: &Tensor, x: &Tensor, w: usize, want_dx: bool) -> Option<Tensor> {
        let _ = dy.tr().mm_out(&self.grads[w], x);
        let _ = dy.sum_intlist_out(&self.grads[w + 1], [0i64].as_slice(), false, Kind::Float);
        want_dx.then(|| dy.mm(&self.params[w]))
    }

    /// The hidden layers of `trunk` (its first two entries) from `x`: returns `(h1, h2)`.
    fn hidden(&self, x: &Tensor, trunk: [usize; 3]) -> (Tensor, Tensor) {
        let h1 = self.activate(self.linear(x, trunk[0]));
        let h2 = self.activate(self.linear(&h1, trunk[1]));
        (h1, h2)
    }

    /// Backward pass of [`AnalyticGrad::hidden`] from `d loss / d h2`.
    fn hidden_backward(
        &self,
        dh2: &Tensor,
        x: &Tensor,
        h1: &Tensor,
        h2: &Tensor,
        trunk: [usize; 3],
    ) {
        let dz2 = self.activation_backward(dh2, h2);
        let dh1 = self
            .linear_backward(&dz2, h1, trunk[1], true)
            .expect("asked for dx");
        let dz1 = self.activation_backward(&dh1, h1);
        self.linear_backward(&dz1, x, trunk[0], false);
    }

    /// The gradient of the PPO loss on `mb` (the same loss as [`crate::update`]'s autograd
    /// path), written into and returned as the flat `[P]` gradient; with `measure`, also
    /// the loss terms of [`loss_terms`].
    pub fn loss_and_grad(
        &mut self,
        mb: &Minibatch,
        cfg: &PpoConfig,
        measure: bool,
    ) -> (Tensor, Option<Tensor>) {
        let _guard = tch::no_grad_guard();
        let b = mb.obs.size()[0];
        let per_sample = |r: Reduction| match r {
            Reduction::Mean => 1.0 / b as f64,
            Reduction::Sum => 1.0,
        };
        // Forward (the observation statistics are constants here: no gradient to them).
        let x = &self.normalized_obs(&mb.obs);
        let idx = self.layers;
        let actor = self.hidden(x, idx.actor);
        let logits = self.linear(&actor.1, idx.actor[2]);
        let critic = (!idx.shared()).then(|| self.hidden(x, idx.critic));
        let value_out = self.linear(&critic.as_ref().unwrap_or(&actor).1, idx.critic[2]);
        let actions_onehot = mb
            .actions_onehot
            .as_ref()
            .expect("the closed form is used for categorical policies, with one-hot actions");
        let values = value_out.view([b]);

        // Policy loss -reduce(min(rA, clip(r)A)) - c reduce(H): its gradient with respect
        // to log pi(a|s) is -scale rA where rA is the smaller side (the clipped side has
        // zero gradient when it is the smaller), and d log pi(a|s) / d logits = onehot - p.
        let log_p = logits.log_softmax(-1, Kind::Float);
        let p = log_p.exp();
        let new_log_probs = (&log_p * actions_onehot).sum_dim_intlist(-1, false, Kind::Float);
        let log_ratio = new_log_probs - &mb.behavior_log_probs;
        let ratio = log_ratio.exp();
        let unclipped = &ratio * &mb.advantages;
        let clipped = ratio.clamp(1.0 - cfg.epsilon, 1.0 + cfg.epsilon) * &mb.advantages;
        let unclipped_smaller = unclipped.le_tensor(&clipped);
        let policy_scale = per_sample(cfg.policy_loss_reduction);
        let minus_dloss_dlog_p = (&unclipped * &unclipped_smaller) * policy_scale;
        let mut dlogits = (&p - actions_onehot) * minus_dloss_dlog_p.unsqueeze(1);
        let entropy = (cfg.entropy_coefficient > 0.0 || measure)
            .then(|| -(&p * &log_p).sum_dim_intlist(-1, false, Kind::Float));
        if cfg.entropy_coefficient > 0.0 {
            // dH / d logits_j = -p_j (log p_j + H); the loss carries -c H.
            let entropy = entropy.as_ref().expect("computed above");
            let t = (&log_p + entropy.unsqueeze(1)) * (cfg.entropy_coefficient * policy_scale);
            let _ = dlogits.addcmul_(&p, &t);
        }

        // Value loss c_v reduce(l(v, R)), l = (v - R)^2 or smooth L1, optionally
        // max(l(v), l(v_old + clip(v - v_old))): the clipped side, when strictly larger, has
        // its clamp active and so zero gradient.
        let error = &values - &mb.returns;
        // d l / d v: 2 (v - R), or (v - R) clamped to [-1, 1]; the 2 joins the scale below.
        let (mut dvalues, slope) = match cfg.value_loss {
            ValueLossKind::Mse => (error, 2.0),
            ValueLossKind::SmoothL1 => (error.clamp(-1.0, 1.0), 1.0),
        };
        let mut value_loss_per_sample = None;
        if cfg.clip_value_loss {
            let per = loss::value_loss(&values, &mb.returns, &mb.old_values, cfg.value_loss, None);
            let clipped_values =
                &mb.old_values + (&values - &mb.old_values).clamp(-cfg.epsilon, cfg.epsilon);
            let per_clipped = loss::value_loss(
                &clipped_values,
                &mb.returns,
                &mb.old_values,
                cfg.value_loss,
                None,
            );
            dvalues = dvalues * per.ge_tensor(&per_clipped);
            value_loss_per_sample = Some(per.maximum(&per_clipped));
        }
        let value_scale = slope * per_sample(cfg.value_loss_reduction) * cfg.value_coefficient;
        let dvalues = (dvalues * value_scale).unsqueeze(1);

        // Backward.
        let (actor_head, critic_head) = (idx.actor[2], idx.critic[2]);
        match &critic {
            None => {
                self.linear_backward(&dlogits, &actor.1, actor_head, false);
                self.linear_backward(&dvalues, &actor.1, critic_head, false);
                let mut dh = dlogits.mm(&self.params[actor_head]);
                let _ = dh.addmm_(&dvalues, &self.params[critic_head]);
                self.hidden_backward(&dh, x, &actor.0, &actor.1, idx.actor);
            }
            Some(critic) => {
                let dha = self
                    .linear_backward(&dlogits, &actor.1, actor_head, true)
                    .expect("dx");
                self.hidden_backward(&dha, x, &actor.0, &actor.1, idx.actor);
                let dhc = self
                    .linear_backward(&dvalues, &critic.1, critic_head, true)
                    .expect("dx");
                self.hidden_backward(&dhc, x, &critic.0, &critic.1, idx.critic);
            }
        }

        let terms = measure.then(|| {
            let value_loss = value_loss_per_sample.unwrap_or_else(|| {
                loss::value_loss(&values, &mb.returns, &mb.old_values, cfg.value_loss, None)
            });
            loss_terms(
                cfg,
                &unclipped.minimum(&clipped),
                entropy.as_ref().expect("computed when measuring"),
                &value_loss,
                &log_ratio,
                &ratio,
            )
        });
        (self.grad.shallow_clone(), terms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::Batch;
    use crate::update::{autograd_loss_and_grad, PpoUpdater};
    use proxima_policy::ActionDistribution;
    use tch::Device;

    const OBS: i64 = 4;
    const ACTIONS: i64 = 3;
    const CATEGORICAL: ActionDistribution = ActionDistribution::Categorical {
        num_actions: ACTIONS as usize,
    };

    /// A minibatch of `b` random samples whose behavior log-probabilities are the policy's
    /// own, perturbed by up to ±0.6 so that ratios land on both sides of the clip range, and
    /// old values near the predictions so that the value clip bites on some samples.
    fn minibatch(policy: &Policy, b: i64, seed: i64) -> Minibatch {
        tch::manual_seed(seed);
        let opts = (Kind::Float, Device::Cpu);
        let obs = Tensor::randn([b, OBS], opts);
        let actions = Tensor::randint(ACTIONS, [b], (Kind::Int64, Device::Cpu));
        let (logits, values) = tch::no_grad(|| policy.forward(&obs, false));
        let own = loss::log_prob(&logits, &actions);
        Minibatch {
            behavior_log_probs: own + (Tensor::rand([b], opts) - 0.5) * 1.2,
            actions_onehot: Some(actions.one_hot(ACTIONS).to_kind(Kind::Float)),
            actions,
            advantages: Tensor::randn([b], opts),
            returns: Tensor::randn([b], opts) * 2.0,
            old_values: values + Tensor::randn([b], opts) * 0.3,
            obs,
        }
    }

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    /// Every combination of the options the closed form covers, against autograd on the
    /// same minibatch: the gradients agree to float rounding, and so do the loss terms.
    #[test]
    fn gradient_matches_autograd_for_every_option() {
        let _rng = crate::test_rng::exclusive();
        let mut cases = 0;
        for shared in [false, true] {
            for activation in [Activation::Tanh, Activation::Relu] {
                for value_loss in [ValueLossKind::Mse, ValueLossKind::SmoothL1] {
                    for clip_value_loss in [false, true] {
                        for entropy_coefficient in [0.0, 0.01] {
                            for reduction in [Reduction::Mean, Reduction::Sum] {
                                let mut cfg = PpoConfig::fast();
                                cfg.shared_backbone = shared;
                                cfg.activation = activation;
                                cfg.hidden_dimensions = 16;
                                cfg.value_loss = value_loss;
                                cfg.clip_value_loss = clip_value_loss;
                                cfg.entropy_coefficient = entropy_coefficient;
                                cfg.policy_loss_reduction = reduction;
                                cfg.value_loss_reduction = reduction;
                                cfg.value_coefficient = 0.7;
                                tch::manual_seed(cases);
                                let policy = Policy::new(
                                    &cfg.policy_arch(OBS as usize, CATEGORICAL),
                                    Device::Cpu,
                                )
                                .unwrap();
                                let mb = minibatch(&policy, 37, 100 + cases);
                                let mut analytic = AnalyticGrad::new(&policy);
                                let (g, terms) = analytic.loss_and_grad(&mb, &cfg, true);
                                let (g_ref, terms_ref) =
                                    autograd_loss_and_grad(&policy, &mb, &cfg, true);
                                let what = format!(
                                    "shared {shared} {activation:?} {value_loss:?} clip \
                                     {clip_value_loss} entropy {entropy_coefficient} {reduction:?}"
                                );
                                let scale = max_abs(&g_ref);
                                assert!(scale > 1e-3, "{what}: degenerate gradient");
                                let err = max_abs(&(&g - &g_ref)) / scale;
                                assert!(err < 1e-5, "{what}: gradient off by {err:e} relative");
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
        assert_eq!(cases, 64);
    }

    /// The test data exercises what the closed form special-cases: ratios clipped on both
    /// sides, and clipped values that win the value loss's maximum.
    #[test]
    fn test_minibatch_exercises_both_clips() {
        let _rng = crate::test_rng::exclusive();
        let cfg = PpoConfig::fast();
        tch::manual_seed(0);
        let policy = Policy::new(&cfg.policy_arch(OBS as usize, CATEGORICAL), Device::Cpu).unwrap();
        let mb = minibatch(&policy, 200, 7);
        let (logits, values) = tch::no_grad(|| policy.forward(&mb.obs, false));
        let ratio = (loss::log_prob(&logits, &mb.actions) - &mb.behavior_log_probs).exp();
        let above = ratio
            .gt(1.0 + cfg.epsilon)
            .sum(Kind::Int64)
            .int64_value(&[]);
        let below = ratio
            .lt(1.0 - cfg.epsilon)
            .sum(Kind::Int64)
            .int64_value(&[]);
        let clipped_values =
            &mb.old_values + (&values - &mb.old_values).clamp(-cfg.epsilon, cfg.epsilon);
        let l = |v: &Tensor| (v - &mb.returns).square();
        let clipped_wins = l(&clipped_values).gt_tensor(&l(&values)).sum(Kind::Int64);
        assert!(above > 10 && below > 10, "above {above}, below {below}");
        assert!(clipped_wins.int64_value(&[]) > 10);
    }

    /// Whole updates (epochs shuffled or in order, minibatch advantage normalisation with
    /// equal minibatches and with a shorter last one, gradient clipping, Adam) with the
    /// closed form and with autograd end at the same parameters.
    #[test]
    fn update_matches_autograd_update() {
        let _rng = crate::test_rng::exclusive();
        for (samples, shuffle) in [(256, true), (250, false)] {
            let mut cfg = PpoConfig::fast();
            cfg.batch_size = 64;
            cfg.shuffle = shuffle;
            cfg.entropy_coefficient = 0.01;
            tch::manual_seed(3);
            let arch = cfg.policy_arch(OBS as usize, CATEGORICAL);
            let policy = Policy::new(&arch, Device::Cpu).unwrap();
            let mut twin = Policy::new(&arch, Device::Cpu).unwrap();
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
            let mut fast = PpoUpdater::new(policy, &cfg);
            let mut spec = PpoUpdater::new(twin, &cfg).with_autograd();
            assert!(fast.uses_analytic_gradient() && !spec.uses_analytic_gradient());
            let start = fast.policy.flat().copy();
            for _ in 0..3 {
                let m = fast.update(&batch, &cfg, 1e-3);
                let m_ref = spec.update(&batch, &cfg, 1e-3);
                assert_eq!(m.gradient_steps, m_ref.gradient_steps);
                assert_eq!(m.gradient_steps, cfg.ppo_steps * 4);
                assert!(
                    (m.policy_loss - m_ref.policy_loss).abs() < 1e-4,
                    "{samples}: {m:?} vs {m_ref:?}"
                );
                assert!((m.grad_norm - m_ref.grad_norm).abs() < 1e-4 * m_ref.grad_norm);
            }
            let (a, b) = (fast.policy.flat(), spec.policy.flat());
            let moved = max_abs(&(a - &start));
            assert!(moved > 1e-3, "{samples}: the updates moved nothing");
            assert!(
                max_abs(&(a - b)) < 1e-3 * moved,
                "{samples}: parameters drifted apart"
            );
        }
    }

    /// Dropout stays with autograd.
    #[test]
    fn dropout_uses_autograd() {
        let _rng = crate::test_rng::exclusive();
        let mut cfg = PpoConfig::fast();
        cfg.dropout = 0.1;
        let policy = Policy::new(&cfg.policy_arch(4, CATEGORICAL), Device::Cpu).unwrap();
        assert!(!PpoUpdater::new(policy, &cfg).uses_analytic_gradient());
        // A Gaussian policy (continuous actions) takes the fused step where that covers it
        // (separate networks on the CPU), autograd otherwise: the unfused closed form is
        // categorical only.
        let mut cfg = PpoConfig::fast();
        let gaussian = ActionDistribution::DiagGaussian { action_dim: 2 };
        let policy = Policy::new(&cfg.policy_arch(4, gaussian), Device::Cpu).unwrap();
        let updater = PpoUpdater::new(policy, &cfg);
        assert!(updater.uses_fused_step());
        assert!(!updater.without_fusion().uses_analytic_gradient());
        cfg.shared_backbone = true;
        let policy = Policy::new(&cfg.policy_arch(4, gaussian), Device::Cpu).unwrap();
        assert!(!PpoUpdater::new(policy, &cfg).uses_analytic_gradient());
    }
}
