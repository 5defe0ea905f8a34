//! The FLOP floor of one gradient step: the matrix products the fast preset's network needs
//! for one minibatch, forward and backward, done as bare libtorch matmuls into buffers
//! allocated beforehand, on this process's libtorch threads (one by default). Nothing else
//! of a step (activations, the loss, the optimizer, call overheads beyond the matmuls' own)
//! is in it, so no learner written on these calls can go faster than it at these shapes.
//!
//! Per linear layer `y = x W^T + b` (`W` `[out, in]`): the forward product `x W^T`, the
//! weight gradient `dy^T x`, and, for every layer but the first, the input gradient `dy W`:
//! 16 sgemm calls for the separate actor and critic of three layers each. The learner's
//! samples/s is then set against the floor's (minibatch / floor seconds per step) at the
//! same minibatch size, as a fraction, in the same run, the two alternating; the learner on
//! one update thread (what the floor's one core can be set against), and on two (the
//! critic's half on a second thread, what `--update-threads auto` runs outside a judgement)
//! against the same one-core floor.
//!
//! The profile rows split one of proxima's gradient steps the same way: the closed-form loss
//! and gradient alone, clipping and Adam alone, on the same minibatch.

use crate::learner::{bench_config, measure_proxima, synthetic_batch};
use crate::report::Row;
use crate::stats;
use anyhow::Result;
use proxima_learner::analytic::{AnalyticGrad, Minibatch};
use proxima_learner::fused::FusedStep;
use proxima_learner::optim::{clip_grad_norm, FlatAdam};
use proxima_learner::Policy;
use proxima_policy::{ActionDistribution, PolicyArch};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

const SECTION: &str = "floor";
const OBS_DIM: usize = 4;
const NUM_ACTIONS: usize = 2;

/// What to measure.
#[derive(Debug, Clone)]
pub struct FloorOptions {
    /// Minibatch sizes.
    pub minibatches: Vec<usize>,
    /// Samples of the learner's batch (as the learner section).
    pub samples: usize,
    pub epochs: u32,
    pub repeats: usize,
    /// Minimum seconds of one repeat.
    pub seconds: f64,
}

/// One linear layer's operands for a minibatch of `b`: input, weight, output, the output's
/// gradient, the weight's gradient and (past the first layer) the input's gradient.
struct LayerMats {
    x: Tensor,
    w: Tensor,
    y: Tensor,
    dy: Tensor,
    dw: Tensor,
    dx: Option<Tensor>,
}

/// The `(in, out)` widths of every linear layer of `arch` (separate actor and critic, or a
/// shared backbone with two heads), in layout order.
pub fn linear_shapes(arch: &PolicyArch) -> Vec<(usize, usize, bool)> {
    arch.layout()
        .iter()
        .filter(|p| p.name.ends_with(".weight"))
        .map(|p| {
            let first = p.name.contains("layer1");
            (p.shape[1], p.shape[0], first)
        })
        .collect()
}

/// Multiply-adds of one sample's forward and backward pass, times two: FLOPs per sample.
pub fn flops_per_sample(arch: &PolicyArch) -> f64 {
    linear_shapes(arch)
        .iter()
        .map(|&(i, o, first)| {
            let products = if first { 2.0 } else { 3.0 };
            2.0 * (i * o) as f64 * products
        })
        .sum()
}

/// The floor's step: every product of forward and backward, each into its buffer.
fn floor_step(layers: &[LayerMats]) {
    for l in layers {
        let _ = l.x.mm_out(&l.y, &l.w.tr());
    }
    for l in layers.iter().rev() {
        let _ = l.dy.tr().mm_out(&l.dw, &l.x);
        if let Some(dx) = &l.dx {
            let _ = l.dy.mm_out(dx, &l.w);
        }
    }
}

/// Seconds per call of `f`, run for at least `seconds` (at least once), per repeat.
fn per_call(seconds: f64, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut calls = 0u64;
    while calls == 0 || start.elapsed().as_secs_f64() < seconds {
        f();
        calls += 1;
    }
    start.elapsed().as_secs_f64() / calls as f64
}

fn arch() -> PolicyArch {
    proxima_learner::PpoConfig::fast().policy_arch(
        OBS_DIM,
        ActionDistribution::Categorical {
            num_actions: NUM_ACTIONS,
        },
    )
}

/// Seconds of one floor step at minibatch `b`, per repeat.
pub fn floor_seconds(b: usize, repeats: usize, seconds: f64) -> Vec<f64> {
    let opts = (Kind::Float, Device::Cpu);
    tch::manual_seed(7);
    let layers: Vec<LayerMats> = linear_shapes(&arch())
        .into_iter()
        .map(|(i, o, first)| LayerMats {
            x: Tensor::randn([b as i64, i as i64], opts),
            w: Tensor::randn([o as i64, i as i64], opts) * 0.1,
            y: Tensor::zeros([b as i64, o as i64], opts),
            dy: Tensor::randn([b as i64, o as i64], opts),
            dw: Tensor::zeros([o as i64, i as i64], opts),
            dx: (!first).then(|| Tensor::zeros([b as i64, i as i64], opts)),
        })
        .collect();
    floor_step(&layers);
    (0..repeats)
        .map(|_| per_call(seconds, || floor_step(&layers)))
        .collect()
}

/// Seconds per repeat, for one minibatch of `b`: the unfused closed-form loss and gradient,
/// its clipping plus Adam, and the same two of the fused step.
fn profile_step(b: usize, repeats: usize, seconds: f64) -> Result<[Vec<f64>; 4]> {
    let cfg = bench_config(b, b, 1);
    tch::manual_seed(1);
    let policy = Policy::new(&arch(), Device::Cpu)?;
    let batch = synthetic_batch(&policy, b, 2);
    let mb = Minibatch {
        actions_onehot: Some(
            batch
                .actions
                .one_hot(NUM_ACTIONS as i64)
                .to_kind(Kind::Float),
        ),
        obs: batch.obs,
        actions: batch.actions,
        behavior_log_probs: batch.behavior_log_probs,
        advantages: batch.advantages,
        returns: batch.returns,
        old_values: batch.values,
    };
    let mut analytic = AnalyticGrad::new(&policy);
    let mut fused = FusedStep::new(&policy);
    let mut fused_adam = FlatAdam::new(policy.flat(), cfg.adam_epsilon);
    let mb_fused = Minibatch {
        actions_onehot: None,
        obs: mb.obs.shallow_clone(),
        actions: mb.actions.shallow_clone(),
        behavior_log_probs: mb.behavior_log_probs.shallow_clone(),
        advantages: mb.advantages.shallow_clone(),
        returns: mb.returns.shallow_clone(),
        old_values: mb.old_values.shallow_clone(),
    };
    fused.loss_and_grad(&mb_fused, &cfg, false, policy.flat());
    let mut adam = FlatAdam::new(policy.flat(), cfg.adam_epsilon);
    let (grad, _) = analytic.loss_and_grad(&mb, &cfg, false);
    let grad = grad.copy();
    let [mut loss, mut optim, mut fused_loss, mut fused_optim] =
        std::array::from_fn(|_| Vec::new());
    for _ in 0..repeats {
        loss.push(per_call(seconds, || {
            let _ = analytic.loss_and_grad(&mb, &cfg, false);
        }));
        // A tiny learning rate: the parameters barely move over the repeats.
        optim.push(per_call(seconds, || {
            clip_grad_norm(&grad, cfg.max_grad_norm);
            adam.step(policy.flat(), &grad, 1e-9);
        }));
        fused_loss.push(per_call(seconds, || {
            fused.loss_and_grad(&mb_fused, &cfg, false, policy.flat());
        }));
        fused_optim.push(per_call(seconds, || {
            fused.clip_and_adam(&mut fused_adam, policy.flat(), cfg.max_grad_norm, 1e-9);
        }));
    }
    Ok([loss, optim, fused_loss, fused_optim])
}

/// Runs every minibatch size and returns the rows.
pub fn run(opts: &FloorOptions, progress: &dyn Fn(&str)) -> Result<Vec<Row>> {
    let arch = arch();
    let flops = flops_per_sample(&arch);
    let mut rows = vec![Row::value(
        SECTION,
        "fast preset network",
        "FLOPs per sample (forward + backward)",
        "FLOP",
        flops,
    )];
    for &mb in &opts.minibatches {
        let case = format!("minibatch {mb}");
        // Alternate floor and learner repeat by repeat, so a slow phase hits both.
        let (mut floor_rates, mut learner_rates, mut fractions) =
            (Vec::new(), Vec::new(), Vec::new());
        let mut two_thread_fractions = Vec::new();
        let learner_on = |threads| -> Result<f64> {
            Ok(stats::median(&measure_proxima(
                mb,
                opts.samples.max(mb),
                opts.epochs,
                1,
                opts.seconds,
                threads,
            )?))
        };
        for _ in 0..opts.repeats {
            let floor = mb as f64 / floor_seconds(mb, 1, opts.seconds)[0];
            let learner = learner_on(1)?;
            let two_threads = learner_on(2)?;
            floor_rates.push(floor);
            learner_rates.push(learner);
            fractions.push(learner / floor);
            two_thread_fractions.push(two_threads / floor);
        }
        let [loss, optim, fused_loss, fused_optim] = profile_step(mb, opts.repeats, opts.seconds)?;
        let floor_us: Vec<f64> = floor_rates.iter().map(|r| mb as f64 / r * 1e6).collect();
        let step_us: Vec<f64> = learner_rates.iter().map(|r| mb as f64 / r * 1e6).collect();
        progress(&format!(
            "floor: {case}: floor {:.0} samples/s ({:.1} GFLOP/s), learner {:.0} ({:.0} % of it)",
            stats::median(&floor_rates),
            stats::median(&floor_rates) * flops / 1e9,
            stats::median(&learner_rates),
            100.0 * stats::median(&fractions)
        ));
        let gflops = floor_rates.iter().map(|r| r * flops / 1e9).collect();
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "floor (16 bare matmuls)",
            "samples/s",
            floor_rates,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "floor sgemm rate",
            "GFLOP/s",
            gflops,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "learner (PpoUpdater::update)",
            "samples/s",
            learner_rates,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "learner / floor",
            "ratio",
            fractions,
        ));
        // The learner's default (--update-threads auto) outside a judgement: two threads,
        // against one core's floor (so it may pass 1).
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "learner on 2 update threads / one core's floor",
            "ratio",
            two_thread_fractions,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "floor per gradient step",
            "µs",
            floor_us,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "learner per gradient step (whole update / steps)",
            "µs",
            step_us,
        ));
        let us = |v: Vec<f64>| v.into_iter().map(|s| s * 1e6).collect::<Vec<_>>();
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "  unfused: closed-form loss + gradient",
            "µs",
            us(loss),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "  unfused: clip + Adam (libtorch)",
            "µs",
            us(optim),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "  fused: loss + gradient (10 libtorch calls)",
            "µs",
            us(fused_loss),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "  fused: clip + Adam (loops)",
            "µs",
            us(fused_optim),
        ));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast preset's network at CartPole's sizes: 4-64-64-2 and 4-64-64-1; forward and
    /// weight gradient for all six layers, input gradient for the four past the first.
    #[test]
    fn flops_of_the_fast_preset() {
        let shapes = linear_shapes(&arch());
        assert_eq!(shapes.len(), 6);
        let macs = 4 * 64 + 64 * 64 + 64 * 2 + 4 * 64 + 64 * 64 + 64;
        let input_grads = 64 * 64 + 64 * 2 + 64 * 64 + 64;
        assert_eq!(
            flops_per_sample(&arch()),
            (2 * (2 * macs + input_grads)) as f64
        );
    }
}
