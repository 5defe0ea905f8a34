//! One PPO update: `ppo_steps` epochs over minibatches of the batch, read top to bottom.

use crate::analytic::{self, AnalyticGrad, Minibatch, Term};
use crate::batch::Batch;
use crate::config::{AdvantageNorm, PpoConfig};
use crate::distribution;
use crate::fused::FusedStep;
use crate::loss;
use crate::network::Policy;
use crate::optim::{clip_grad_norm, flat_grad, FlatAdam};
use crate::reward_scale::RewardScaler;
use proxima_policy::ActionDistribution;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;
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
    /// Global gradient norm before clipping, mean over the steps taken.
    pub grad_norm: f64,
    pub learning_rate: f64,
    /// Epochs run (fewer than ppo_steps after an early stop at target_kl).
    pub epochs: u32,
    pub gradient_steps: u32,
    /// Gradient steps of `gradient_steps` skipped because their gradient was not finite.
    #[serde(default)]
    pub skipped_steps: u32,
}

/// The tensors one epoch reads, gathered together and split into minibatches together:
/// their positions in the update's `epoch_data`.
#[derive(Clone, Copy)]
enum Column {
    Obs,
    Actions,
    BehaviorLogProbs,
    Returns,
    OldValues,
    Advantages,
}

/// The threads of each gradient step, as `--update-threads` gives them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum UpdateThreads {
    /// The calling thread alone.
    One = 0,
    /// The critic's half of each fused step on a thread of its own (the same numbers, bit
    /// for bit).
    Two = 1,
    /// Two, except while the background evaluator plays (see
    /// [`PpoUpdater::yield_second_core_while`]): the learner's default.
    Auto = 2,
}

impl std::str::FromStr for UpdateThreads {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "1" => Ok(Self::One),
            "2" => Ok(Self::Two),
            "auto" => Ok(Self::Auto),
            _ => Err(format!("'{s}' is not 1, 2 or auto")),
        }
    }
}

/// The threads of a new [`PpoUpdater`]'s gradient steps ([`UpdateThreads::One`] until
/// [`set_default_update_threads`]): a setting of the process, as libtorch's thread count is.
static DEFAULT_UPDATE_THREADS: AtomicU8 = AtomicU8::new(0);

/// Sets the threads of every [`PpoUpdater`] made from now on.
pub fn set_default_update_threads(threads: UpdateThreads) {
    DEFAULT_UPDATE_THREADS.store(threads as u8, Ordering::Relaxed);
}

/// See [`set_default_update_threads`].
pub fn default_update_threads() -> UpdateThreads {
    // Indexed by the discriminants, the only values ever stored.
    const BY_CODE: [UpdateThreads; 3] =
        [UpdateThreads::One, UpdateThreads::Two, UpdateThreads::Auto];
    BY_CODE[DEFAULT_UPDATE_THREADS.load(Ordering::Relaxed) as usize]
}

/// The policy, its optimizer and the generator of minibatch order: everything an update changes.
pub struct PpoUpdater {
    pub policy: Policy,
    pub adam: FlatAdam,
    rng: rand::rngs::StdRng,
    /// The closed-form gradient ([`crate::analytic`]) where it covers the network; autograd
    /// otherwise.
    analytic: Option<AnalyticGrad>,
    /// The closed form with actor and critic fused and the optimizer as loops
    /// ([`crate::fused`]) where it covers the network; it then replaces `analytic`.
    fused: Option<FusedStep>,
    /// The statistics rewards are scaled by, when the configuration normalises rewards.
    pub reward_scaler: Option<RewardScaler>,
}

impl PpoUpdater {
    pub fn new(policy: Policy, cfg: &PpoConfig) -> Self {
        let adam = FlatAdam::new(policy.flat(), cfg.adam_epsilon);
        let rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x5eed_0f_u64.rotate_left(17));
        let fused = FusedStep::supports(&policy).then(|| FusedStep::new(&policy));
        let fused = match default_update_threads() {
            UpdateThreads::One => fused,
            UpdateThreads::Two | UpdateThreads::Auto => fused.map(FusedStep::with_critic_thread),
        };
        let analytic = (fused.is_none() && AnalyticGrad::supports(&policy))
            .then(|| AnalyticGrad::new(&policy));
        Self {
            policy,
            adam,
            rng,
            analytic,
            fused,
            reward_scaler: cfg.normalize_rewards.then(RewardScaler::default),
        }
    }

    /// The same updater with the autograd gradient whatever the network (the specification
    /// the closed form is tested against).
    pub fn with_autograd(mut self) -> Self {
        self.analytic = None;
        self.fused = None;
        self
    }

    /// The same updater without the fused step: the unfused closed form
    /// ([`crate::analytic`], one libtorch call per operation, the libtorch Adam) where that
    /// covers the network, autograd otherwise (the Gaussian policy): what the fused step is
    /// measured and tested against.
    pub fn without_fusion(mut self) -> Self {
        if self.fused.take().is_some() && AnalyticGrad::supports(&self.policy) {
            self.analytic = Some(AnalyticGrad::new(&self.policy));
        }
        self
    }

    /// Whether gradients are taken in closed form rather than by autograd.
    pub fn uses_analytic_gradient(&self) -> bool {
        self.analytic.is_some() || self.fused.is_some()
    }

    /// The same updater with the critic's half of every fused step on a second thread
    /// (`threads` 2; 1 keeps one): the same numbers, bit for bit, in less time where a core
    /// is free. Without the fused step it changes nothing.
    pub fn with_update_threads(mut self, threads: usize) -> Self {
        self.fused = self.fused.take().map(|f| match threads {
            0 | 1 => f.on_one_thread(),
            _ => f.with_critic_thread(),
        });
        self
    }

    /// Gradient steps on two threads only while `flag` is clear (the background evaluator's
    /// "playing" flag: [`UpdateThreads::Auto`]); a step that finds it set runs on the
    /// calling thread alone, with the same numbers. Without a second thread it changes
    /// nothing.
    pub fn yield_second_core_while(&mut self, flag: Arc<AtomicBool>) {
        if let Some(fused) = &mut self.fused {
            fused.yield_second_core_while(flag);
        }
    }

    /// Threads a gradient step runs on.
    pub fn update_threads(&self) -> usize {
        self.fused.as_ref().map_or(1, FusedStep::threads)
    }

    /// The fused step, where gradient steps are fused.
    pub fn fused_step(&self) -> Option<&FusedStep> {
        self.fused.as_ref()
    }

    /// Whether gradient steps are the fused ones of [`crate::fused`].
    pub fn uses_fused_step(&self) -> bool {
        self.fused.is_some()
    }

    /// One gradient step on `minibatch`: the loss's gradient, clipping, and (when the
    /// gradient norm is finite) Adam at `lr`. Returns the norm before clipping and the loss
    /// terms when `measure`.
    fn gradient_step(
        &mut self,
        minibatch: &Minibatch,
        cfg: &PpoConfig,
        measure: bool,
        lr: f64,
    ) -> (f64, Option<Tensor>) {
        if let Some(fused) = &mut self.fused {
            let flat = self.policy.flat();
            return fused.step(
                minibatch,
                cfg,
                measure,
                &mut self.adam,
                flat,
                cfg.max_grad_norm,
                lr,
            );
        }
        let (grad, terms) = match &mut self.analytic {
            Some(analytic) => analytic.loss_and_grad(minibatch, cfg, measure),
            None => autograd_loss_and_grad(&self.policy, minibatch, cfg, measure),
        };
        let norm = if cfg.max_grad_norm > 0.0 {
            clip_grad_norm(&grad, cfg.max_grad_norm)
        } else {
            grad.norm().double_value(&[])
        };
        // A gradient that is not finite (an absurd value that got past validation, an
        // overflow) would poison every weight through Adam's moments: no step.
        if norm.is_finite() {
            self.adam.step(self.policy.flat(), &grad, lr);
        }
        (norm, terms)
    }

    /// Runs the epochs of one update on `batch` at learning rate `lr`.
    pub fn update(&mut self, batch: &Batch, cfg: &PpoConfig, lr: f64) -> UpdateMetrics {
        let n = batch.len;
        let mb = (cfg.batch_size as usize).min(n).max(1);
        let mut advantages = batch.advantages.shallow_clone();
        if cfg.normalize_advantages == AdvantageNorm::Batch && n > 1 {
            advantages = normalized(&advantages);
        }
        let dist = self.policy.arch().action;
        if let Some(fused) = &mut self.fused {
            // The parameters may have changed since the last update (a load, a resume).
            fused.load_weights(self.policy.flat());
        }
        let mut order: Vec<i64> = (0..n as i64).collect();
        // Sums over gradient steps of [policy loss, value loss, entropy, approx KL, clip fraction].
        let mut sums = Tensor::zeros([Term::COUNT as i64], (Kind::Float, self.policy.device()));
        let mut grad_norm_sum = 0.0;
        let mut steps = 0u32;
        let mut skipped = 0u32;
        let mut epochs = 0u32;
        let mut measured = 0u32;
        for epoch in 0..cfg.ppo_steps {
            // The diagnostics cost a dozen small libtorch calls per step: they are taken
            // over the last epoch only, or every epoch when target_kl needs the KL.
            let measure = cfg.target_kl > 0.0 || epoch + 1 == cfg.ppo_steps;
            if cfg.shuffle {
                order.shuffle(&mut self.rng);
            }
            // One gather of the whole batch per epoch, one split into minibatch views.
            let epoch_data = [
                &batch.obs,
                &batch.actions,
                &batch.behavior_log_probs,
                &batch.returns,
                &batch.values,
                &advantages,
            ]; // in the order of `Column`
            let mut epoch_data = if cfg.shuffle {
                let perm = Tensor::from_slice(&order).to_device(self.policy.device());
                epoch_data.map(|t| t.index_select(0, &perm))
            } else {
                epoch_data.map(|t| t.shallow_clone())
            };
            // Per-minibatch advantage normalisation for all minibatches of the epoch at once
            // when they are equal in size (one set of calls instead of one per minibatch).
            let whole_minibatches =
                cfg.normalize_advantages == AdvantageNorm::Minibatch && n % mb == 0 && mb > 1;
            if whole_minibatches {
                let a = epoch_data[Column::Advantages as usize].view([(n / mb) as i64, mb as i64]);
                let mean = a.mean_dim(1, true, Kind::Float);
                let std = a.std_dim(1, true, true);
                epoch_data[Column::Advantages as usize] =
                    ((a - mean) / (std + 1e-8)).view([n as i64]);
            }
            // The closed form reads categorical actions one-hot.
            let onehot = match (dist, &self.analytic) {
                (ActionDistribution::Categorical { num_actions }, Some(_)) => Some(
                    epoch_data[Column::Actions as usize]
                        .one_hot(num_actions as i64)
                        .to_kind(Kind::Float),
                ),
                _ => None,
            };
            let split = |t: &Tensor| t.split(mb as i64, 0).into_iter();
            let mut parts = epoch_data.each_ref().map(split);
            let mut onehot_parts = onehot.as_ref().map(split);
            let mut epoch_kl = 0.0;
            let mut epoch_steps = 0;
            while let Some(obs) = parts[Column::Obs as usize].next() {
                let mut next = |c: Column| parts[c as usize].next().expect("split alike");
                let mut minibatch = Minibatch {
                    obs,
                    actions: next(Column::Actions),
                    behavior_log_probs: next(Column::BehaviorLogProbs),
                    returns: next(Column::Returns),
                    old_values: next(Column::OldValues),
                    advantages: next(Column::Advantages),
                    actions_onehot: onehot_parts
                        .as_mut()
                        .map(|p| p.next().expect("split alike")),
                };
                if cfg.normalize_advantages == AdvantageNorm::Minibatch
                    && !whole_minibatches
                    && minibatch.advantages.size()[0] > 1
                {
                    minibatch.advantages = normalized(&minibatch.advantages);
                }
                let (norm, terms) = self.gradient_step(&minibatch, cfg, measure, lr);
                // A step whose gradient was not finite was not taken: it is counted, and
                // the update goes on.
                if !norm.is_finite() {
                    skipped += 1;
                    steps += 1;
                    epoch_steps += 1;
                    continue;
                }
                grad_norm_sum += norm;
                if let Some(terms) = terms {
                    if cfg.target_kl > 0.0 {
                        epoch_kl += terms.double_value(&[Term::ApproxKl as i64]);
                    }
                    sums += terms;
                    measured += 1;
                }
                steps += 1;
                epoch_steps += 1;
            }
            epochs += 1;
            if cfg.target_kl > 0.0 && epoch_kl / epoch_steps as f64 > cfg.target_kl {
                break;
            }
        }
        if let Some(fused) = &self.fused {
            // The critic's thread may still be taking the last step's Adam.
            fused.settle();
        }
        let mut s = [0f32; Term::COUNT];
        sums.copy_data(&mut s, Term::COUNT);
        let k = measured.max(1) as f64;
        UpdateMetrics {
            policy_loss: s[Term::PolicyLoss as usize] as f64 / k,
            value_loss: s[Term::ValueLoss as usize] as f64 / k,
            entropy: s[Term::Entropy as usize] as f64 / k,
            approx_kl: s[Term::ApproxKl as usize] as f64 / k,
            clip_fraction: s[Term::ClipFraction as usize] as f64 / k,
            explained_variance: batch.explained_variance,
            grad_norm: grad_norm_sum / (steps - skipped).max(1) as f64,
            learning_rate: lr,
            epochs,
            gradient_steps: steps,
            skipped_steps: skipped,
        }
    }
}

/// The loss of one minibatch and its flat gradient `[P]` by autograd, with the loss terms
/// of [`analytic::loss_terms`] when `measure`.
pub fn autograd_loss_and_grad(
    policy: &Policy,
    mb: &Minibatch,
    cfg: &PpoConfig,
    measure: bool,
) -> (Tensor, Option<Tensor>) {
    let dist = policy.arch().action;
    let (params, values) = policy.forward(&mb.obs, true);
    // Without an entropy bonus the entropy stays out of the graph (it is only a diagnostic
    // then).
    let with_entropy = cfg.entropy_coefficient > 0.0;
    let (new_logp, entropy) = if with_entropy || measure {
        let (lp, ent) = distribution::log_prob_and_entropy(dist, &params, &mb.actions);
        (lp, Some(if with_entropy { ent } else { ent.detach() }))
    } else {
        (distribution::log_prob(dist, &params, &mb.actions), None)
    };
    let log_ratio = &new_logp - &mb.behavior_log_probs;
    let ratio = log_ratio.exp();
    let surrogate = loss::clipped_surrogate(&ratio, &mb.advantages, cfg.epsilon);
    let mut objective = loss::reduce(&surrogate, cfg.policy_loss_reduction);
    if let (true, Some(e)) = (with_entropy, &entropy) {
        objective =
            objective + loss::reduce(e, cfg.policy_loss_reduction) * cfg.entropy_coefficient;
    }
    let clip_value = cfg.clip_value_loss.then_some(cfg.epsilon);
    let value_loss = loss::value_loss(
        &values,
        &mb.returns,
        &mb.old_values,
        cfg.value_loss,
        clip_value,
    );
    let total =
        -objective + loss::reduce(&value_loss, cfg.value_loss_reduction) * cfg.value_coefficient;
    let grads = Tensor::run_backward(&[&total], policy.parameters(), false, false);
    let terms = measure.then(|| {
        tch::no_grad(|| {
            analytic::loss_terms(
                cfg,
                &surrogate.detach(),
                &entropy.as_ref().expect("computed when measuring").detach(),
                &value_loss.detach(),
                &log_ratio.detach(),
                &ratio.detach(),
            )
        })
    });
    // The observation statistics at the end of the buffer are not trained: zero gradient.
    let mut grad = flat_grad(&grads);
    let untrained = policy.num_params() - policy.arch().num_trainable();
    if untrained > 0 {
        grad = Tensor::cat(
            &[
                grad,
                Tensor::zeros([untrained as i64], (Kind::Float, policy.device())),
            ],
            0,
        );
    }
    (grad, terms)
}

/// `(x - mean) / (std + 1e-8)` with the unbiased std, as PPO implementations normalise advantages.
fn normalized(x: &Tensor) -> Tensor {
    (x - x.mean(Kind::Float)) / (x.std(true) + 1e-8)
}
