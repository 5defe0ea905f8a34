//! Learner throughput: samples per second through the PPO update, proxima's
//! [`PpoUpdater::update`] beside the plain [`ReferencePpo`] of this crate, timed in the same
//! run with alternating order.
//!
//! The batch is synthetic (`samples` rows of CartPole-sized observations from a fixed seed,
//! random actions, behavior log-probabilities from the initial policy so ratios start at 1,
//! normal advantages and returns); the configuration is the `fast` preset with
//! `batch_size` set to each minibatch size and `ppo_steps` epochs. Samples/s counts
//! `epochs × samples` per update (each sample goes through one forward and backward pass per
//! epoch). One repeat runs whole updates for at least `seconds`; the ratio row is the median
//! of the per-repeat ratios proxima / reference.

use crate::reference::ReferencePpo;
use crate::report::Row;
use crate::stats;
use anyhow::{bail, Result};
use proxima_learner::batch::Batch;
use proxima_learner::loss::log_prob_and_entropy;
use proxima_learner::update::PpoUpdater;
use proxima_learner::Policy;
use proxima_learner::PpoConfig;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

const SECTION: &str = "learner";
const OBS_DIM: usize = 4;
const NUM_ACTIONS: usize = 2;

/// What to measure.
#[derive(Debug, Clone)]
pub struct LearnerBenchOptions {
    /// Minibatch sizes (`batch_size`).
    pub minibatches: Vec<usize>,
    /// Samples in the batch of one update.
    pub samples: usize,
    /// Epochs per update (`ppo_steps`).
    pub epochs: u32,
    pub repeats: usize,
    /// Minimum seconds of one repeat.
    pub seconds: f64,
}

/// The fast preset with this benchmark's minibatch size, epochs and batch size.
pub fn bench_config(minibatch: usize, samples: usize, epochs: u32) -> PpoConfig {
    let mut cfg = PpoConfig::fast();
    cfg.batch_size = minibatch as u32;
    cfg.ppo_steps = epochs;
    cfg.batch_steps = samples as u32;
    cfg
}

/// A synthetic batch of `n` samples for `policy` (seeded by `seed`).
pub fn synthetic_batch(policy: &Policy, n: usize, seed: i64) -> Batch {
    tch::manual_seed(seed);
    let opts = (Kind::Float, Device::Cpu);
    let obs = Tensor::randn([n as i64, OBS_DIM as i64], opts) * 0.5;
    let actions = Tensor::randint(NUM_ACTIONS as i64, [n as i64], (Kind::Int64, Device::Cpu));
    let behavior_log_probs = tch::no_grad(|| {
        let (logits, _) = policy.forward(&obs, false);
        log_prob_and_entropy(&logits, &actions).0
    });
    Batch {
        obs,
        actions,
        behavior_log_probs,
        advantages: Tensor::randn([n as i64], opts),
        returns: Tensor::randn([n as i64], opts) * 10.0 + 20.0,
        values: Tensor::randn([n as i64], opts) * 10.0 + 20.0,
        explained_variance: 0.0,
        len: n,
    }
}

/// Samples/s of whole updates run for at least `seconds` (at least one update).
fn timed(seconds: f64, samples_per_update: f64, mut update: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut updates = 0u64;
    while updates == 0 || start.elapsed().as_secs_f64() < seconds {
        update();
        updates += 1;
    }
    updates as f64 * samples_per_update / start.elapsed().as_secs_f64()
}

/// Per-repeat samples/s of one minibatch size: proxima, proxima without the fused step
/// (the unfused closed form, [`PpoUpdater::without_fusion`]), the reference, and proxima
/// with the critic's half of each step on a second thread.
pub struct Measured {
    pub proxima: Vec<f64>,
    pub unfused: Vec<f64>,
    pub reference: Vec<f64>,
    pub two_threads: Vec<f64>,
}

/// [`Measured`] for one minibatch size, the four taking turns.
pub fn measure(
    minibatch: usize,
    samples: usize,
    epochs: u32,
    repeats: usize,
    seconds: f64,
) -> Result<Measured> {
    let cfg = bench_config(minibatch, samples, epochs);
    tch::manual_seed(1);
    let policy = Policy::new(
        &cfg.policy_arch(
            OBS_DIM,
            proxima_policy::ActionDistribution::Categorical {
                num_actions: NUM_ACTIONS,
            },
        ),
        Device::Cpu,
    )?;
    let batch = synthetic_batch(&policy, samples, 2);
    let twin = || -> Result<Policy> {
        let mut twin = Policy::new(policy.arch(), Device::Cpu)?;
        twin.load_flat(&policy.to_flat_vec()?)?;
        Ok(twin)
    };
    let mut unfused = PpoUpdater::new(twin()?, &cfg).without_fusion();
    let mut two = PpoUpdater::new(twin()?, &cfg).with_update_threads(2);
    let mut proxima = PpoUpdater::new(policy, &cfg).with_update_threads(1);
    let mut reference = ReferencePpo::new(&cfg, OBS_DIM, NUM_ACTIONS)?;
    let lr = cfg.learning_rate;
    let per_update = (epochs as usize * samples) as f64;
    // Warm-up, and the check that both take the same number of gradient steps.
    let p_steps = proxima.update(&batch, &cfg, lr).gradient_steps;
    let r_steps = reference.update(&batch, &cfg, lr);
    unfused.update(&batch, &cfg, lr);
    two.update(&batch, &cfg, lr);
    if p_steps != r_steps {
        bail!("proxima took {p_steps} gradient steps per update, the reference {r_steps}");
    }
    let mut m = Measured {
        proxima: Vec::new(),
        unfused: Vec::new(),
        reference: Vec::new(),
        two_threads: Vec::new(),
    };
    for k in 0..repeats {
        // Rotate which goes first, so a slow phase of the machine hits all alike.
        for turn in (0..4).map(|i| (k + i) % 4) {
            match turn {
                0 => m.proxima.push(timed(seconds, per_update, || {
                    proxima.update(&batch, &cfg, lr);
                })),
                1 => m.unfused.push(timed(seconds, per_update, || {
                    unfused.update(&batch, &cfg, lr);
                })),
                2 => m.reference.push(timed(seconds, per_update, || {
                    reference.update(&batch, &cfg, lr);
                })),
                _ => m.two_threads.push(timed(seconds, per_update, || {
                    two.update(&batch, &cfg, lr);
                })),
            }
        }
    }
    Ok(m)
}

/// Per-repeat samples/s of proxima's update alone, for one minibatch size, its gradient
/// steps on `threads` update threads (1 or 2).
pub fn measure_proxima(
    minibatch: usize,
    samples: usize,
    epochs: u32,
    repeats: usize,
    seconds: f64,
    threads: usize,
) -> Result<Vec<f64>> {
    let cfg = bench_config(minibatch, samples, epochs);
    tch::manual_seed(1);
    let policy = Policy::new(
        &cfg.policy_arch(
            OBS_DIM,
            proxima_policy::ActionDistribution::Categorical {
                num_actions: NUM_ACTIONS,
            },
        ),
        Device::Cpu,
    )?;
    let batch = synthetic_batch(&policy, samples, 2);
    let mut proxima = PpoUpdater::new(policy, &cfg).with_update_threads(threads);
    let lr = cfg.learning_rate;
    let per_update = (epochs as usize * samples) as f64;
    proxima.update(&batch, &cfg, lr);
    Ok((0..repeats)
        .map(|_| {
            timed(seconds, per_update, || {
                proxima.update(&batch, &cfg, lr);
            })
        })
        .collect())
}

/// Runs every minibatch size and returns the rows.
pub fn run(opts: &LearnerBenchOptions, progress: &dyn Fn(&str)) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for &mb in &opts.minibatches {
        let Measured {
            proxima: p,
            unfused: u,
            reference: r,
            two_threads: t,
        } = measure(mb, opts.samples, opts.epochs, opts.repeats, opts.seconds)?;
        let ratios: Vec<f64> = p.iter().zip(&r).map(|(a, b)| a / b).collect();
        let fusion: Vec<f64> = p.iter().zip(&u).map(|(a, b)| a / b).collect();
        let threading: Vec<f64> = t.iter().zip(&p).map(|(a, b)| a / b).collect();
        let case = format!("minibatch {mb}");
        progress(&format!(
            "learner: {case}: proxima {:.0}, reference {:.0} samples/s",
            stats::median(&p),
            stats::median(&r)
        ));
        rows.push(Row::from_samples(SECTION, &case, "proxima", "samples/s", p));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "proxima unfused (closed form, libtorch Adam)",
            "samples/s",
            u,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "reference (tch nn + stock Adam)",
            "samples/s",
            r,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "proxima / reference",
            "ratio",
            ratios,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "proxima / unfused",
            "ratio",
            fusion,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "proxima, critic's half on a 2nd thread",
            "samples/s",
            t,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "2 update threads / 1",
            "ratio",
            threading,
        ));
    }
    Ok(rows)
}
