//! Actor throughput: environment steps per second of one actor's collection loop.
//!
//! What is timed is [`Collector::collect`] (the loop of the `actor` process: E CartPole-v1
//! environments, one batched forward pass per step, host-side sampling, every section
//! written into a rollout buffer) into an [`OwnedRollout`] of T steps, with the `fast`
//! preset's network (4-64-64-2 actor and 4-64-64-1 critic, tanh) evaluated by
//! [`HostPolicy`], as the actor process does; the in-process case also runs the learner's
//! libtorch [`Policy`] for comparison. Not timed: weights
//! pick-up and publishing (see the transport benchmarks). One repeat runs whole rollouts
//! until at least `seconds` have passed; its rate is steps / elapsed.
//!
//! The multi-process case starts this binary's hidden `actor-worker` subcommand P times at
//! once; the workers build everything, warm up, then sleep until a common CLOCK_MONOTONIC
//! start so their repeats overlap; the aggregate of repeat k is the sum of the workers'
//! rates of repeat k.

use crate::report::Row;
use crate::stats;
use anyhow::{bail, Context, Result};
use proxima_learner::Policy;
use proxima_learner::PpoConfig;
use proxima_policy::HostPolicy;
use proxima_rollout::{distribution_for, Collector, OwnedRollout};
use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Instant;

const SECTION: &str = "actor";
const ENV_ID: &str = "CartPole-v1";

/// What to measure.
#[derive(Debug, Clone)]
pub struct ActorBenchOptions {
    /// Environment counts E.
    pub envs: Vec<usize>,
    /// T, steps per rollout (the fast preset's 64).
    pub num_steps: usize,
    pub repeats: usize,
    /// Minimum seconds of one repeat.
    pub seconds: f64,
    /// OS processes of the aggregate case (0 or 1: skip it).
    pub processes: usize,
    /// This benchmark binary (spawned with `actor-worker`).
    pub self_exe: PathBuf,
    pub torch_threads: i32,
}

/// What acts in the collector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Acting {
    /// [`HostPolicy`], the plain-Rust evaluator the `actor` process acts with.
    Host,
    /// The learner's libtorch [`Policy`] (one forward pass per step through libtorch).
    Torch,
}

/// Rates (env steps/s) of `repeats` repeats of collecting with `num_envs` envs. With
/// `start_at_ns`, waits (after building and one warm-up rollout) until that CLOCK_MONOTONIC
/// time; returns whether it was already past (`late`).
pub fn collect_rates(
    acting: Acting,
    num_envs: usize,
    num_steps: usize,
    repeats: usize,
    seconds: f64,
    seed: u64,
    start_at_ns: Option<u64>,
) -> Result<(Vec<f64>, bool)> {
    let env = proxima_envs::make(ENV_ID)?;
    let obs_dim = env.spec().observation_space.dim();
    let dist = distribution_for(&env.spec().action_space);
    // The fast preset's network with its initial (orthogonal) weights, in both evaluators.
    tch::manual_seed(seed as i64);
    let arch = PpoConfig::fast().policy_arch(obs_dim, dist);
    let torch = Policy::new(&arch, tch::Device::Cpu)?;
    let mut host = HostPolicy::new(&arch)?;
    host.load_flat(&torch.to_flat_vec()?)?;
    let mut collector = Collector::new(ENV_ID, num_envs, dist, seed, false)?;
    let layout = proxima_protocol::RolloutLayout::new(
        num_steps as u32,
        num_envs as u32,
        obs_dim as u32,
        dist.action_dim() as u32,
    )?;
    let mut rollout = OwnedRollout::new(layout);
    let mut collect = |rollout: &mut OwnedRollout| match acting {
        Acting::Host => collector.collect(&mut host, num_steps, &mut rollout.sections_mut()),
        Acting::Torch => collector.collect(&torch, num_steps, &mut rollout.sections_mut()),
    };
    // Warm-up: first calls allocate caches.
    collect(&mut rollout)?;
    let late = match start_at_ns {
        Some(t) => {
            let late = stats::mono_ns() > t;
            stats::sleep_until_ns(t);
            late
        }
        None => false,
    };
    let mut rates = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let start = Instant::now();
        let mut steps = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            collect(&mut rollout)?;
            steps += (num_steps * num_envs) as u64;
        }
        rates.push(steps as f64 / start.elapsed().as_secs_f64());
    }
    Ok((rates, late))
}

/// The `actor-worker` subcommand: [`collect_rates`], printed as one JSON line
/// `{"rates": [...], "late": false}` on stdout.
pub fn worker_main(
    acting: Acting,
    num_envs: usize,
    num_steps: usize,
    repeats: usize,
    seconds: f64,
    seed: u64,
    start_at_ns: u64,
) -> Result<()> {
    let (rates, late) = collect_rates(
        acting,
        num_envs,
        num_steps,
        repeats,
        seconds,
        seed,
        Some(start_at_ns),
    )?;
    println!("{}", serde_json::json!({ "rates": rates, "late": late }));
    Ok(())
}

/// Runs `processes` workers at once; returns the per-repeat sums of their rates.
fn aggregate_rates(opts: &ActorBenchOptions, num_envs: usize) -> Result<Vec<f64>> {
    // Enough lead for every worker to load libtorch, build and warm up (about 0.3 s here).
    let start_at = stats::mono_ns() + 2_000_000_000;
    let mut children = Vec::new();
    for k in 0..opts.processes {
        let child = Command::new(&opts.self_exe)
            .arg("--torch-threads")
            .arg(opts.torch_threads.to_string())
            .arg("actor-worker")
            .args(["--acting", "host"])
            .args(["--envs", &num_envs.to_string()])
            .args(["--steps", &opts.num_steps.to_string()])
            .args(["--repeats", &opts.repeats.to_string()])
            .args(["--seconds", &opts.seconds.to_string()])
            .args(["--seed", &(k as u64 + 1).to_string()])
            .args(["--start-at-ns", &start_at.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {} actor-worker", opts.self_exe.display()))?;
        children.push(child);
    }
    let mut sums = vec![0.0; opts.repeats];
    for mut child in children {
        let mut out = String::new();
        if let Some(mut s) = child.stdout.take() {
            s.read_to_string(&mut out)?;
        }
        let status = child.wait()?;
        if !status.success() {
            bail!("actor-worker failed ({status}); output: {out}");
        }
        let v: serde_json::Value = serde_json::from_str(out.trim())
            .with_context(|| format!("actor-worker printed {out:?}"))?;
        if v["late"].as_bool() == Some(true) {
            eprintln!("proxima-bench: an actor worker started late; its repeats overlap less");
        }
        let rates = v["rates"].as_array().context("actor-worker: no rates")?;
        if rates.len() != opts.repeats {
            bail!("actor-worker returned {} rates", rates.len());
        }
        for (s, r) in sums.iter_mut().zip(rates) {
            *s += r.as_f64().unwrap_or(f64::NAN);
        }
    }
    Ok(sums)
}

/// Runs every case and returns its rows.
pub fn run(opts: &ActorBenchOptions, progress: &dyn Fn(&str)) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for &e in &opts.envs {
        let case = format!("E = {e}, T = {}", opts.num_steps);
        let (single, _) = collect_rates(
            Acting::Host,
            e,
            opts.num_steps,
            opts.repeats,
            opts.seconds,
            1,
            None,
        )?;
        let (torch, _) = collect_rates(
            Acting::Torch,
            e,
            opts.num_steps,
            opts.repeats,
            opts.seconds,
            1,
            None,
        )?;
        progress(&format!(
            "actor: {case}: {:.0} steps/s in-process ({:.0} with the libtorch policy)",
            stats::median(&single),
            stats::median(&torch)
        ));
        let single_median = stats::median(&single);
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "1 process",
            "env steps/s",
            single,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "1 process, libtorch policy",
            "env steps/s",
            torch,
        ));
        if opts.processes >= 2 {
            let sums = aggregate_rates(opts, e)?;
            progress(&format!(
                "actor: {case}: {:.0} steps/s over {} processes",
                stats::median(&sums),
                opts.processes
            ));
            let ratio = stats::median(&sums) / single_median;
            rows.push(Row::from_samples(
                SECTION,
                &case,
                &format!("{} processes, sum", opts.processes),
                "env steps/s",
                sums,
            ));
            rows.push(Row::value(
                SECTION,
                &case,
                &format!("{} processes / 1", opts.processes),
                "ratio",
                ratio,
            ));
        }
    }
    Ok(rows)
}
