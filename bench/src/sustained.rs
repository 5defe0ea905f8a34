//! Sustained throughput: the real `launch --actors 2` on a step budget it cannot end before
//! (an unreachable threshold), and where the time of the run goes.
//!
//! For each environment, run k and update-thread setting T (`--sustained-update-threads`,
//! default 1 and auto, taking turns) it runs `launch --actors 2 --quiet --seed k --run-dir
//! <dir> --env-id X --max-env-steps N --reward-threshold 1e9 --update-threads T`, and with
//! `--sustained-baseline B` the same command of another build `B` (the `launch` of an older
//! commit, as `scripts/build-baseline` makes it; without `--update-threads`, which an older
//! build may not know) in the same turn, and reads back:
//! - env steps/s: `env_steps_run / wall_seconds` of `summary.json` (the learner's clock,
//!   from its start to its end) and over the whole command (spawn to exit);
//! - the learner's time: `summary.json`'s `timings` (updates, batch building, publishing,
//!   inline evaluation; the rest is waiting for rollouts or for the background evaluator's
//!   judgement, receiving and validating rollouts, logging), each as a fraction of
//!   `wall_seconds`; the CPU of the learner's other threads (the background evaluator) as
//!   a fraction of it too (with 2 update threads that includes the critic's half);
//! - the actors: CPU seconds of every process the command started (this process's
//!   `RUSAGE_CHILDREN` before and after, which counts the grandchildren `launch` waited for)
//!   less the learner's (its start-up included), over 2 × `wall_seconds`: the fraction of their time on a core; the
//!   rest is waiting for newer weights or for a core;
//! - the policy lag: the mean of `metrics.csv`'s `policy_lag` column over the updates, and
//!   the stale rollouts dropped;
//! - with 2 update threads, the gradient steps per update whose critic half the main thread
//!   took back (`timings.critic_halves_taken_back`: the second core was not free) or ran
//!   itself while the background evaluator played (`auto`), and the ratio of env steps/s
//!   of every other setting to 1 thread on the same seed;
//! - of a baseline build only env steps/s (its `summary.json` may lack `timings`), and the
//!   ratio of every setting of this build to it on the same seed: the before and after of
//!   one sitting.

use crate::report::Row;
use crate::time_to_solved::{log_tail, read_summary, timed_run};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const SECTION: &str = "sustained";

/// What to run.
#[derive(Debug, Clone)]
pub struct SustainedOptions {
    pub launch: PathBuf,
    pub envs: Vec<String>,
    /// Runs per environment (seeds 1..=runs).
    pub runs: u32,
    /// The step budget of each run.
    pub max_env_steps: u64,
    pub actors: u32,
    /// The learner's `--update-threads` of the runs (each seed runs with each in turn).
    pub update_threads: Vec<String>,
    /// Another build's `launch`, run on each seed in the same turn (without `--update-threads`).
    pub baseline: Option<PathBuf>,
    pub work_dir: PathBuf,
    pub run_timeout: Duration,
}

/// CPU seconds (user + system) of this process's waited-for descendants so far.
fn children_cpu_seconds() -> f64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) } != 0 {
        return f64::NAN;
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(u.ru_utime) + s(u.ru_stime)
}

/// Mean of the `policy_lag` column of `dir/metrics.csv` (NaN without rows).
fn mean_policy_lag(dir: &Path) -> f64 {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    let mut lines = text.lines();
    let Some(col) = lines
        .next()
        .and_then(|h| h.split(',').position(|c| c == "policy_lag"))
    else {
        return f64::NAN;
    };
    let lags: Vec<f64> = lines
        .filter_map(|row| row.split(',').nth(col)?.parse().ok())
        .collect();
    lags.iter().sum::<f64>() / lags.len() as f64
}

/// One run's figures, as the rows name them.
struct Measured {
    steps_per_s: f64,
    command_steps_per_s: f64,
    wall: f64,
    updates: f64,
    update: f64,
    batch: f64,
    publish: f64,
    inline_eval: f64,
    rest: f64,
    evaluator_cpu: f64,
    learner_cpu: f64,
    actors_on_cpu: f64,
    policy_lag: f64,
    stale: f64,
    /// Gradient steps whose critic half the main thread took back (2 update threads).
    taken_back: f64,
    /// Gradient steps run on the main thread while the background evaluator played (auto).
    yielded: f64,
}

/// Which build and setting a run is.
#[derive(Clone, Debug, PartialEq)]
enum Variant {
    /// This build's `launch --update-threads T`.
    Threads(String),
    /// The baseline build's `launch`.
    Baseline,
}

impl Variant {
    fn label(&self) -> String {
        match self {
            Variant::Threads(t) => format!("--update-threads {t}"),
            Variant::Baseline => "baseline build".into(),
        }
    }

    fn tag(&self) -> String {
        match self {
            Variant::Threads(t) => t.clone(),
            Variant::Baseline => "baseline".into(),
        }
    }
}

fn run_once(opts: &SustainedOptions, env: &str, seed: u32, variant: &Variant) -> Result<Measured> {
    let tag = variant.tag();
    let dir = opts.work_dir.join(format!("{env}-{seed}-{tag}"));
    let log = opts.work_dir.join(format!("{env}-{seed}-{tag}.log"));
    let log_file =
        std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let mut cmd = Command::new(match variant {
        Variant::Threads(_) => &opts.launch,
        Variant::Baseline => opts
            .baseline
            .as_ref()
            .expect("a baseline variant has its build"),
    });
    cmd.args(["--actors", &opts.actors.to_string(), "--quiet", "--seed"])
        .arg(seed.to_string())
        .arg("--run-dir")
        .arg(&dir)
        .args(["--env-id", env, "--max-env-steps"])
        .arg(opts.max_env_steps.to_string())
        .args(["--reward-threshold", "1e9"])
        .stdin(Stdio::null())
        .stdout(Stdio::from(log_file.try_clone()?))
        .stderr(Stdio::from(log_file));
    if let Variant::Threads(t) = variant {
        cmd.args(["--update-threads", t]);
    }
    let cpu_before = children_cpu_seconds();
    let (code, command_seconds) = timed_run(cmd, opts.run_timeout)?;
    let children_cpu = children_cpu_seconds() - cpu_before;
    let s = match read_summary(&dir) {
        // 3: stopped on the budget unsolved, what the unreachable threshold makes of every run.
        Ok(s) if matches!(code, Some(0) | Some(3)) => s,
        other => bail!(
            "{} --env-id {env} --seed {seed} failed (exit {code:?}{}); its last lines:\n{}",
            variant.label(),
            other.err().map(|e| format!(", {e:#}")).unwrap_or_default(),
            log_tail(&log)
        ),
    };
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let wall = f(&s["wall_seconds"]);
    let steps = match s.get("env_steps_run") {
        Some(v) => f(v),
        None => f(&s["env_steps"]),
    };
    let t = &s["timings"];
    if t.is_null() && *variant != Variant::Baseline {
        bail!(
            "{}/summary.json has no timings (a learner older than this benchmark?)",
            dir.display()
        );
    }
    let (update, batch, publish, inline_eval) = (
        f(&t["update_seconds"]),
        f(&t["batch_seconds"]),
        f(&t["publish_seconds"]),
        f(&t["inline_eval_seconds"]),
    );
    let (main_cpu, process_cpu, startup_cpu) = (
        f(&t["main_thread_cpu_seconds"]),
        f(&t["process_cpu_seconds"]),
        f(&t["startup_cpu_seconds"]),
    );
    Ok(Measured {
        steps_per_s: steps / wall,
        command_steps_per_s: steps / command_seconds,
        wall,
        updates: f(&s["updates_run"]),
        update: update / wall,
        batch: batch / wall,
        publish: publish / wall,
        inline_eval: inline_eval / wall,
        rest: 1.0 - (update + batch + publish + inline_eval) / wall,
        evaluator_cpu: (process_cpu - main_cpu) / wall,
        learner_cpu: main_cpu / wall,
        actors_on_cpu: (children_cpu - process_cpu - startup_cpu) / (opts.actors as f64 * wall),
        policy_lag: mean_policy_lag(&dir),
        stale: f(&s["stale_rollouts"]),
        taken_back: f(&t["critic_halves_taken_back"]),
        yielded: f(&t["steps_yielded_to_evaluator"]),
    })
}

/// Runs every environment and returns the rows.
pub fn run(opts: &SustainedOptions, progress: &dyn Fn(&str)) -> Result<Vec<Row>> {
    std::fs::create_dir_all(&opts.work_dir)?;
    let mut variants: Vec<Variant> = (opts.update_threads.iter().cloned())
        .map(Variant::Threads)
        .collect();
    if opts.baseline.is_some() {
        variants.push(Variant::Baseline);
    }
    let mut rows = Vec::new();
    for env in &opts.envs {
        // runs[i]: the runs of variants[i]; each seed with each in turn, so that a slow
        // phase of the machine hits all alike.
        let mut runs: Vec<Vec<Measured>> = variants.iter().map(|_| Vec::new()).collect();
        for seed in 1..=opts.runs {
            for (i, variant) in variants.iter().enumerate() {
                let m = run_once(opts, env, seed, variant)?;
                let mut line = format!(
                    "sustained: {env} seed {seed}, {}: {:.0} env steps/s over {:.1} s",
                    variant.label(),
                    m.steps_per_s,
                    m.wall
                );
                // A baseline build's summary.json may have no timings to tell of.
                if *variant != Variant::Baseline {
                    line += &format!(
                        "; learner: update {:.0} %, batches {:.0} %, publishing {:.0} %, rest {:.0} %; \
                         actors on a core {:.0} %; policy lag {:.2}",
                        100.0 * m.update,
                        100.0 * m.batch,
                        100.0 * m.publish,
                        100.0 * m.rest,
                        100.0 * m.actors_on_cpu,
                        m.policy_lag
                    );
                }
                progress(&line);
                runs[i].push(m);
            }
        }
        for (runs, variant) in runs.iter().zip(&variants) {
            rows.extend(rows_of(opts, env, variant, runs));
        }
        let case = format!(
            "{env}, --actors {}, {} steps",
            opts.actors,
            crate::report::fmt_num(opts.max_env_steps as f64)
        );
        // Ratios seed by seed: every setting to one thread, every setting to the baseline.
        let position = |v: &Variant| variants.iter().position(|w| w == v);
        let references = [
            (Variant::Threads("1".into()), "1 update thread"),
            (Variant::Baseline, "baseline build"),
        ];
        for (reference, name) in references {
            let Some(r) = position(&reference) else {
                continue;
            };
            for (i, variant) in variants.iter().enumerate() {
                if i == r || *variant == Variant::Baseline {
                    continue;
                }
                let ratios: Vec<f64> = (runs[i].iter().zip(&runs[r]))
                    .map(|(b, a)| b.steps_per_s / a.steps_per_s)
                    .collect();
                rows.push(Row::from_samples(
                    SECTION,
                    &case,
                    &format!("env steps/s, {} / {name} (same seed)", variant.label()),
                    "ratio",
                    ratios,
                ));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&opts.work_dir);
    Ok(rows)
}

/// The rows of one environment's runs of `variant`.
fn rows_of(opts: &SustainedOptions, env: &str, variant: &Variant, runs: &[Measured]) -> Vec<Row> {
    let mut rows = Vec::new();
    let case = format!(
        "{env}, --actors {}, {} steps, {}",
        opts.actors,
        crate::report::fmt_num(opts.max_env_steps as f64),
        variant.label()
    );
    let col = |g: &dyn Fn(&Measured) -> f64| runs.iter().map(g).collect::<Vec<f64>>();
    let mut add = |metric: &str, unit: &str, v: Vec<f64>| {
        rows.push(Row::from_samples(SECTION, &case, metric, unit, v));
    };
    add(
        "env steps/s (learner clock)",
        "steps/s",
        col(&|m| m.steps_per_s),
    );
    add(
        "env steps/s (whole command)",
        "steps/s",
        col(&|m| m.command_steps_per_s),
    );
    add("learner wall_seconds", "s", col(&|m| m.wall));
    add("updates", "updates", col(&|m| m.updates));
    if *variant == Variant::Baseline {
        // An older build's summary.json may have no timings.
        return rows;
    }
    add("learner: updates", "fraction", col(&|m| m.update));
    add("learner: building batches", "fraction", col(&|m| m.batch));
    add(
        "learner: publishing weights",
        "fraction",
        col(&|m| m.publish),
    );
    add(
        "learner: inline evaluation",
        "fraction",
        col(&|m| m.inline_eval),
    );
    add(
        "learner: rest (waiting, receiving, logging)",
        "fraction",
        col(&|m| m.rest),
    );
    add(
        "learner main thread on a core",
        "fraction",
        col(&|m| m.learner_cpu),
    );
    add(
        "learner's other threads (critic's half, evaluator) CPU / wall",
        "fraction",
        col(&|m| m.evaluator_cpu),
    );
    add(
        "actors on a core (CPU / actors × wall)",
        "fraction",
        col(&|m| m.actors_on_cpu),
    );
    add(
        "policy lag (mean over updates)",
        "versions",
        col(&|m| m.policy_lag),
    );
    add("stale rollouts dropped", "rollouts", col(&|m| m.stale));
    if *variant != Variant::Threads("1".into()) {
        add(
            "critic halves taken back by the main thread",
            "steps/update",
            col(&|m| m.taken_back / m.updates),
        );
        add(
            "steps on the main thread while the evaluator played",
            "steps/update",
            col(&|m| m.yielded / m.updates),
        );
    }
    rows
}
