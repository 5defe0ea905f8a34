//! One PPO update: `ppo_steps` epochs over minibatches of the batch, read top to bottom.

use crate::batch::Batch;
use crate::config::{AdvantageNorm, PpoConfig};
use crate::loss;
use crate::network::Policy;
use crate::optim::{clip_grad_norm, flat_grad, FlatAdam};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// What one update measured: losses, entropy, KL and clip fraction averaged over the
/// gradient steps of its last epoch (of every epoch when `target_kl` is set), the gradient
/// norm over all of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateMetrics {
    /// Minibatch policy loss (surrogate and entropy bonus, negated), as reduced.
    pub policy_loss: f64,
    /// Minibatch value loss, as reduced (before value_coefficient).
    pub value_loss: f64,
    /// Mean entropy of the policy on the minibatches, nats.
    pub entropy: f64,
    /// Mean approximate KL(old || new).
    pub approx_kl: f64,
    /// Mean fraction of ratios outside the clip range.
    pub clip_fraction: f64,
    /// Explained variance of the pre-update values on the returns.
    pub explained_variance: f64,
    /// Global gradient norm before clipping, mean over steps.
    pub grad_norm: f64,
    pub learning_rate: f64,
    /// Epochs run (fewer than ppo_steps after an early stop at target_kl).
    pub epochs: u32,
    pub gradient_steps: u32,
}

/// The policy, its optimizer and the generator of minibatch order: everything an update changes.
pub struct PpoUpdater {
    pub policy: Policy,
    pub adam: FlatAdam,
    rng: rand::rngs::StdRng,
}

impl PpoUpdater {
    pub fn new(policy: Policy, cfg: &PpoConfig) -> Self {
        let adam = FlatAdam::new(policy.flat(), cfg.adam_epsilon);
        let rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x5eed_0f_u64.rotate_left(17));
        Self { policy, adam, rng }
    }

    /// Runs the epochs of one update on `batch` at learning rate `lr`.
    pub fn update(&mut self, batch: &Batch, cfg: &PpoConfig, lr: f64) -> UpdateMetrics {
        let n = batch.len;
        let mb = (cfg.batch_size as usize).min(n).max(1);
        let mut advantages = batch.advantages.shallow_clone();
        if cfg.normalize_advantages == AdvantageNorm::Batch && n > 1 {
            advantages = normalized(&advantages);
        }
        let clip_value = cfg.clip_value_loss.then_some(cfg.epsilon);
        let mut order: Vec<i64> = (0..n as i64).collect();
        // Sums over gradient steps of [policy loss, value loss, entropy, approx KL, clip fraction].
        let mut sums = Tensor::zeros([5], (Kind::Float, self.policy.device()));
        let mut grad_norm_sum = 0.0;
        let mut steps = 0u32;
        let mut epochs = 0u32;
        let mut measured = 0u32;
        for epoch in 0..cfg.ppo_steps {
            // The diagnostics cost a dozen small libtorch calls per step: they are taken
            // over the last epoch only, or every epoch when target_kl needs the KL.
            let measure = cfg.target_kl > 0.0 || epoch + 1 == cfg.ppo_steps;
            if cfg.shuffle {
                order.shuffle(&mut self.rng);
            }
            // One gather of the whole batch per epoch; each minibatch is then a view.
            let shuffled = cfg.shuffle.then(|| {
                let perm = Tensor::from_slice(&order).to_device(self.policy.device());
                [
                    &batch.obs,
                    &batch.actions,
                    &batch.behavior_log_probs,
                    &batch.returns,
                    &batch.values,
                    &advantages,
                ]
                .map(|t| t.index_select(0, &perm))
            });
            let mut epoch_data: [&Tensor; 6] = match &shuffled {
                Some(s) => [&s[0], &s[1], &s[2], &s[3], &s[4], &s[5]],
                None => [
                    &batch.obs,
                    &batch.actions,
                    &batch.behavior_log_probs,
                    &batch.returns,
                    &batch.values,
                    &advantages,
                ],
            };
            // Per-minibatch advantage normalisation for all minibatches of the epoch at once
            // when they are equal in size (one set of calls instead of one per minibatch).
            let whole_minibatches =
                cfg.normalize_advantages == AdvantageNorm::Minibatch && n % mb == 0 && mb > 1;
            let epoch_adv = whole_minibatches.then(|| {
                let a = epoch_data[5].view([(n / mb) as i64, mb as i64]);
                let mean = a.mean_dim(1, true, Kind::Float);
                let std = a.std_dim(1, true, true);
                ((a - mean) / (std + 1e-8)).view([n as i64])
            });
            if let Some(a) = &epoch_adv {
                epoch_data[5] = a;
            }
            let mut epoch_kl = Tensor::zeros([], (Kind::Float, self.policy.device()));
            let mut epoch_steps = 0;
            for start in (0..n).step_by(mb) {
                let len = mb.min(n - start);
                let pick = |i: usize| epoch_data[i].narrow(0, start as i64, len as i64);
                let (mb_obs, mb_actions, mb_old_logp) = (pick(0), pick(1), pick(2));
                let (mb_returns, mb_old_values) = (pick(3), pick(4));
                let mut mb_adv = pick(5);
                if cfg.normalize_advantages == AdvantageNorm::Minibatch
                    && len > 1
                    && !whole_minibatches
                {
                    mb_adv = normalized(&mb_adv);
                }

                let (logits, values) = self.policy.forward(&mb_obs, true);
                // Without an entropy bonus the entropy stays out of the graph (it is only
                // a diagnostic then).
                let with_entropy = cfg.entropy_coefficient > 0.0;
                let (new_logp, entropy) = if with_entropy || measure {
                    let (lp, ent) = loss::log_prob_and_entropy(&logits, &mb_actions);
                    (lp, Some(if with_entropy { ent } else { ent.detach() }))
                } else {
                    (loss::log_prob(&logits, &mb_actions), None)
                };
                let log_ratio = &new_logp - &mb_old_logp;
                let ratio = log_ratio.exp();
                let surrogate = loss::clipped_surrogate(&ratio, &mb_adv, cfg.epsilon);
                let mut objective = loss::reduce(&surrogate, cfg.policy_loss_reduction);
                if let (true, Some(e)) = (with_entropy, &entropy) {
                    objective = objective
                        + loss::reduce(e, cfg.policy_loss_reduction) * cfg.entropy_coefficient;
                }
                let policy_loss = -objective;
                let value_loss = loss::reduce(
                    &loss::value_loss(
                        &values,
                        &mb_returns,
                        &mb_old_values,
                        cfg.value_loss,
                        clip_value,
                    ),
                    cfg.value_loss_reduction,
                );
                let total = &policy_loss + &value_loss * cfg.value_coefficient;

                let grads = Tensor::run_backward(&[&total], self.policy.parameters(), false, false);
                let grad = flat_grad(&grads);
                if cfg.max_grad_norm > 0.0 {
                    grad_norm_sum += clip_grad_norm(&grad, cfg.max_grad_norm);
                }
                self.adam.step(self.policy.flat(), &grad, lr);

                if measure {
                    tch::no_grad(|| {
                        let kl = loss::approx_kl(&log_ratio);
                        epoch_kl += &kl;
                        sums += Tensor::stack(
                            &[
                                policy_loss.detach(),
                                value_loss.detach(),
                                entropy
                                    .as_ref()
                                    .expect("computed when measuring")
                                    .mean(Kind::Float),
                                kl,
                                loss::clip_fraction(&ratio, cfg.epsilon),
                            ],
                            0,
                        );
                    });
                    measured += 1;
                }
                steps += 1;
                epoch_steps += 1;
            }
            epochs += 1;
            if cfg.target_kl > 0.0
                && epoch_kl.double_value(&[]) / epoch_steps as f64 > cfg.target_kl
            {
                break;
            }
        }
        let mut s = [0f32; 5];
        sums.copy_data(&mut s, 5);
        let k = measured.max(1) as f64;
        UpdateMetrics {
            policy_loss: s[0] as f64 / k,
            value_loss: s[1] as f64 / k,
            entropy: s[2] as f64 / k,
            approx_kl: s[3] as f64 / k,
            clip_fraction: s[4] as f64 / k,
            explained_variance: batch.explained_variance,
            grad_norm: if cfg.max_grad_norm > 0.0 {
                grad_norm_sum / steps.max(1) as f64
            } else {
                f64::NAN
            },
            learning_rate: lr,
            epochs,
            gradient_steps: steps,
        }
    }
}

/// `(x - mean) / (std + 1e-8)` with the unbiased std, as PPO implementations normalise advantages.
fn normalized(x: &Tensor) -> Tensor {
    (x - x.mean(Kind::Float)) / (x.std(true) + 1e-8)
}
