//! A plain reference implementation of proxima's PPO update, written the way a tch user
//! would write it first: per-layer `nn::Linear` layers in a `VarStore`, `nn::seq`, tch's stock
//! `nn::Adam`, `loss.backward()` and the optimizer's global `clip_grad_norm`.
//!
//! It does the same arithmetic as [`proxima_learner::update::PpoUpdater::update`]: the same
//! networks (two separate trunks, hidden sizes and activation from the config), the same
//! minibatch order rules (a fresh permutation per epoch when `shuffle`), advantage
//! normalisation, clipped surrogate, entropy, value loss, reductions and coefficients, the
//! same global gradient-norm clip, Adam with the same betas and epsilon, and the same
//! per-step diagnostics (approximate KL, clip fraction, the five running sums). Only the
//! parameter storage (one tensor per layer instead of one flat buffer), the optimizer
//! (stock, several calls per parameter tensor) and the gradient plumbing differ: that is what
//! the learner benchmark compares. A test checks that both give the same parameters.

use anyhow::{bail, Result};
use proxima_learner::batch::Batch;
use proxima_learner::config::{AdvantageNorm, Reduction, ValueLossKind};
use proxima_learner::PpoConfig;
use proxima_policy::Activation;
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// The reference actor-critic and its optimizer.
pub struct ReferencePpo {
    /// Variables `actor.layer{1,2,3}.{weight,bias}` and `critic.layer{1,2,3}.{weight,bias}`:
    /// the names and shapes of proxima's parameter layout.
    pub vs: nn::VarStore,
    actor: nn::Sequential,
    critic: nn::Sequential,
    opt: nn::Optimizer,
}

fn trunk(p: nn::Path, obs_dim: i64, hidden: i64, out: i64, act: Activation) -> nn::Sequential {
    let lin = Default::default;
    let f = move |x: &Tensor| match act {
        Activation::Tanh => x.tanh(),
        Activation::Relu => x.relu(),
    };
    nn::seq()
        .add(nn::linear(&p / "layer1", obs_dim, hidden, lin()))
        .add_fn(f)
        .add(nn::linear(&p / "layer2", hidden, hidden, lin()))
        .add_fn(f)
        .add(nn::linear(&p / "layer3", hidden, out, lin()))
}

fn reduce(t: &Tensor, r: Reduction) -> Tensor {
    match r {
        Reduction::Sum => t.sum(Kind::Float),
        Reduction::Mean => t.mean(Kind::Float),
    }
}

fn normalized(x: &Tensor) -> Tensor {
    (x - x.mean(Kind::Float)) / (x.std(true) + 1e-8)
}

impl ReferencePpo {
    /// A freshly initialised network (tch's default init) on the CPU. Refuses what it does
    /// not implement: dropout and a shared backbone.
    pub fn new(cfg: &PpoConfig, obs_dim: usize, num_actions: usize) -> Result<Self> {
        if cfg.dropout > 0.0 || cfg.shared_backbone {
            bail!("the reference update covers separate trunks without dropout only");
        }
        let vs = nn::VarStore::new(Device::Cpu);
        let (d, h, a) = (
            obs_dim as i64,
            cfg.hidden_dimensions as i64,
            num_actions as i64,
        );
        let actor = trunk(vs.root() / "actor", d, h, a, cfg.activation);
        let critic = trunk(vs.root() / "critic", d, h, 1, cfg.activation);
        let opt = nn::Adam::default()
            .eps(cfg.adam_epsilon)
            .build(&vs, cfg.learning_rate)?;
        Ok(Self {
            vs,
            actor,
            critic,
            opt,
        })
    }

    /// One update: `ppo_steps` epochs of minibatch steps on `batch` at learning rate `lr`.
    /// Returns the number of gradient steps.
    pub fn update(&mut self, batch: &Batch, cfg: &PpoConfig, lr: f64) -> u32 {
        self.opt.set_lr(lr);
        let n = batch.len;
        let mb = (cfg.batch_size as usize).min(n).max(1);
        let mut advantages = batch.advantages.shallow_clone();
        if cfg.normalize_advantages == AdvantageNorm::Batch && n > 1 {
            advantages = normalized(&advantages);
        }
        let eps = cfg.epsilon;
        let mut sums = Tensor::zeros([5], (Kind::Float, Device::Cpu));
        let mut steps = 0u32;
        for _epoch in 0..cfg.ppo_steps {
            let perm = cfg
                .shuffle
                .then(|| Tensor::randperm(n as i64, (Kind::Int64, Device::Cpu)));
            let mut epoch_kl = Tensor::zeros([], (Kind::Float, Device::Cpu));
            let mut epoch_steps = 0;
            for start in (0..n).step_by(mb) {
                let len = mb.min(n - start);
                let pick = |t: &Tensor| match &perm {
                    Some(p) => t.index_select(0, &p.narrow(0, start as i64, len as i64)),
                    None => t.narrow(0, start as i64, len as i64),
                };
                let obs = pick(&batch.obs);
                let actions = pick(&batch.actions);
                let old_log_probs = pick(&batch.behavior_log_probs);
                let returns = pick(&batch.returns);
                let old_values = pick(&batch.values);
                let mut adv = pick(&advantages);
                if cfg.normalize_advantages == AdvantageNorm::Minibatch && len > 1 {
                    adv = normalized(&adv);
                }

                let logits = self.actor.forward(&obs);
                let values = self.critic.forward(&obs).squeeze_dim(-1);
                let log_p = logits.log_softmax(-1, Kind::Float);
                let new_log_probs = log_p.gather(1, &actions.unsqueeze(1), false).squeeze_dim(1);
                let entropy = -(log_p.exp() * &log_p).sum_dim_intlist(-1, false, Kind::Float);
                let log_ratio = &new_log_probs - &old_log_probs;
                let ratio = log_ratio.exp();
                let surrogate =
                    (&ratio * &adv).minimum(&(ratio.clamp(1.0 - eps, 1.0 + eps) * &adv));
                let policy_loss = -(reduce(&surrogate, cfg.policy_loss_reduction)
                    + reduce(&entropy, cfg.policy_loss_reduction) * cfg.entropy_coefficient);
                let per_sample = |v: &Tensor| match cfg.value_loss {
                    ValueLossKind::Mse => (v - &returns).square(),
                    ValueLossKind::SmoothL1 => {
                        v.smooth_l1_loss(&returns, tch::Reduction::None, 1.0)
                    }
                };
                let mut value_loss = per_sample(&values);
                if cfg.clip_value_loss {
                    let clipped = &old_values + (&values - &old_values).clamp(-eps, eps);
                    value_loss = value_loss.maximum(&per_sample(&clipped));
                }
                let value_loss = reduce(&value_loss, cfg.value_loss_reduction);
                let loss = &policy_loss + &value_loss * cfg.value_coefficient;

                self.opt.zero_grad();
                loss.backward();
                if cfg.max_grad_norm > 0.0 {
                    self.opt.clip_grad_norm(cfg.max_grad_norm);
                }
                self.opt.step();

                tch::no_grad(|| {
                    let kl = (log_ratio.exp() - 1.0 - &log_ratio).mean(Kind::Float);
                    epoch_kl += &kl;
                    let clip_fraction = (&ratio - 1.0)
                        .abs()
                        .gt(eps)
                        .to_kind(Kind::Float)
                        .mean(Kind::Float);
                    sums += Tensor::stack(
                        &[
                            policy_loss.detach(),
                            value_loss.detach(),
                            entropy.mean(Kind::Float),
                            kl,
                            clip_fraction,
                        ],
                        0,
                    );
                });
                steps += 1;
                epoch_steps += 1;
            }
            if cfg.target_kl > 0.0
                && epoch_kl.double_value(&[]) / epoch_steps as f64 > cfg.target_kl
            {
                break;
            }
        }
        let mut s = [0f32; 5];
        sums.copy_data(&mut s, 5);
        steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proxima_learner::update::PpoUpdater;
    use proxima_learner::Policy;

    /// From the same weights, on the same batch in the same (unshuffled) order, one update of
    /// the reference and one of proxima give the same parameters: the two do the same
    /// arithmetic.
    #[test]
    fn same_update_as_proxima() {
        let mut cfg = crate::learner::bench_config(64, 256, 2);
        cfg.shuffle = false;
        tch::manual_seed(5);
        let arch = cfg.policy_arch(
            4,
            proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
        );
        let policy = Policy::new(&arch, Device::Cpu).unwrap();
        let batch = crate::learner::synthetic_batch(&policy, 256, 6);
        let mut reference = ReferencePpo::new(&cfg, 4, 2).unwrap();
        let vars = reference.vs.variables();
        assert_eq!(vars.len(), policy.layout().len());
        tch::no_grad(|| {
            for (info, p) in policy.layout().iter().zip(policy.parameters()) {
                let mut v = vars[&info.name].shallow_clone();
                v.copy_(p);
            }
        });
        let before = vars["actor.layer1.weight"].detach().copy();
        let mut proxima = PpoUpdater::new(policy, &cfg);
        let steps = proxima
            .update(&batch, &cfg, cfg.learning_rate)
            .gradient_steps;
        assert_eq!(reference.update(&batch, &cfg, cfg.learning_rate), steps);
        assert_eq!(steps, 8);
        for (info, p) in proxima
            .policy
            .layout()
            .iter()
            .zip(proxima.policy.parameters())
        {
            let r = &vars[&info.name];
            let diff = (r - p).abs().max().double_value(&[]);
            assert!(diff < 1e-5, "{}: max difference {diff}", info.name);
        }
        // And the update moved them (the comparison is not vacuous).
        let moved = (&vars["actor.layer1.weight"] - &before)
            .abs()
            .max()
            .double_value(&[]);
        assert!(moved > 1e-4, "{moved}");
    }
}
