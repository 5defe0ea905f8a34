//! Time to solved: the real `launch` command, end to end, over several seeds.
//!
//! For each seed S and each actor count A it runs
//! `launch --actors A --quiet --seed S --run-dir <work>/aA-S`, takes the wall-clock seconds
//! from spawning the command to its exit, and reads `env_steps`, `updates`, `solved` and
//! `wall_seconds` (from the learner's start) from the run's `summary.json`. The actor counts
//! alternate within each seed, so slow phases of a shared machine hit both alike. The
//! difference between the command's seconds and the learner's `wall_seconds` is the time spent
//! outside training: starting the processes (loading libtorch), the learner's set-up before its
//! clock starts, and shutdown. `<work>` is deleted at the end.

use crate::report::Row;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SECTION: &str = "time";

/// What to run.
#[derive(Debug, Clone)]
pub struct TimeOptions {
    /// The `launch` binary.
    pub launch: PathBuf,
    /// Seeds `1..=seeds`.
    pub seeds: u32,
    /// `--actors` values, e.g. `[2, 1]`.
    pub actor_counts: Vec<u32>,
    /// More arguments for every launch (e.g. a budget, in tests).
    pub extra_args: Vec<String>,
    /// Scratch directory for the run directories; removed at the end.
    pub work_dir: PathBuf,
    /// A run taking longer than this is killed (and counted as not solved).
    pub run_timeout: Duration,
}

/// One launch, as measured.
#[derive(Debug, Clone, Serialize)]
pub struct LaunchRun {
    pub actors: u32,
    pub seed: u64,
    /// launch's exit code (None: killed by a signal).
    pub exit_code: Option<i32>,
    /// From spawning the command to its exit, seconds.
    pub command_seconds: f64,
    pub solved: bool,
    pub env_steps: u64,
    pub updates: u64,
    /// The learner's own wall_seconds from summary.json.
    pub wall_seconds: f64,
    /// wall_seconds of the first row of metrics.csv: when the first update finished, on the
    /// learner's clock (waiting for the actors' first rollouts included).
    pub first_update_seconds: f64,
    /// Mean of the learner's last greedy evaluation (the solving one when solved).
    pub eval_mean_return: Option<f64>,
}

struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs one command to its exit with a watchdog; returns (exit code, seconds).
pub(crate) fn timed_run(mut cmd: Command, timeout: Duration) -> Result<(Option<i32>, f64)> {
    let start = Instant::now();
    let mut child = cmd
        .spawn()
        .with_context(|| format!("cannot start {:?}", cmd.get_program()))?;
    let pid = child.id() as i32;
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        if done_rx.recv_timeout(timeout).is_err() {
            // SAFETY: kill on our own child, not yet reaped (the main thread is in wait()).
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
    });
    let status = child.wait().context("waiting for a benchmarked command")?;
    let seconds = start.elapsed().as_secs_f64();
    let _ = done_tx.send(());
    let _ = watchdog.join();
    Ok((status.code(), seconds))
}

pub(crate) fn read_summary(dir: &Path) -> Result<serde_json::Value> {
    let path = dir.join("summary.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// wall_seconds of the first data row of `dir/metrics.csv` (NaN if there is none).
fn first_update_seconds(dir: &Path) -> f64 {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    let mut lines = text.lines();
    let Some(col) = lines
        .next()
        .and_then(|h| h.split(',').position(|c| c == "wall_seconds"))
    else {
        return f64::NAN;
    };
    lines
        .next()
        .and_then(|row| row.split(',').nth(col))
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN)
}

pub(crate) fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}

/// Start-to-exit seconds of `<binary> --version`, `n` times: what starting one process of a
/// run costs before it does anything (mostly loading and initialising libtorch, which every
/// proxima binary links).
pub fn process_start_seconds(binary: &Path, n: usize) -> Result<Vec<f64>> {
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let mut cmd = Command::new(binary);
        cmd.arg("--version")
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        let (code, s) = timed_run(cmd, Duration::from_secs(60))?;
        if code != Some(0) {
            bail!("{} --version failed ({code:?})", binary.display());
        }
        out.push(s);
    }
    Ok(out)
}

/// One `launch --actors A --quiet --seed S --run-dir RUN_DIR ARGS...`, timed from spawn to
/// exit, with its `summary.json` read back (output in `RUN_DIR.log`; its last lines are
/// printed when the run failed). A run that left no summary counts as not solved.
pub fn launch_once(
    launch: &Path,
    actors: u32,
    seed: u64,
    args: &[String],
    run_dir: &Path,
    timeout: Duration,
) -> Result<LaunchRun> {
    let mut log = run_dir.as_os_str().to_owned();
    log.push(".log");
    let log = PathBuf::from(log);
    let log_file =
        std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let mut cmd = Command::new(launch);
    cmd.arg("--actors")
        .arg(actors.to_string())
        .arg("--quiet")
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--run-dir")
        .arg(run_dir)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::from(log_file.try_clone()?))
        .stderr(Stdio::from(log_file));
    let (exit_code, command_seconds) = timed_run(cmd, timeout)?;
    let what = format!("launch --actors {actors} --seed {seed} {}", args.join(" "));
    let what = what.trim_end();
    let r = match read_summary(run_dir) {
        Ok(s) => LaunchRun {
            actors,
            seed,
            exit_code,
            command_seconds,
            solved: s["solved"].as_bool().unwrap_or(false),
            env_steps: s["env_steps"].as_u64().unwrap_or(0),
            updates: s["updates"].as_u64().unwrap_or(0),
            wall_seconds: s["wall_seconds"].as_f64().unwrap_or(f64::NAN),
            first_update_seconds: first_update_seconds(run_dir),
            eval_mean_return: s["eval_mean_return"].as_f64(),
        },
        Err(e) => {
            eprintln!(
                "proxima-bench: {what} left no summary ({e:#}); exit {exit_code:?}; its last lines:\n{}",
                log_tail(&log)
            );
            LaunchRun {
                actors,
                seed,
                exit_code,
                command_seconds,
                solved: false,
                env_steps: 0,
                updates: 0,
                wall_seconds: f64::NAN,
                first_update_seconds: f64::NAN,
                eval_mean_return: None,
            }
        }
    };
    if !matches!(r.exit_code, Some(0) | Some(3)) {
        eprintln!(
            "proxima-bench: {what} exited {:?}; its last lines:\n{}",
            r.exit_code,
            log_tail(&log)
        );
    }
    Ok(r)
}

/// Runs every launch and returns the table rows and the individual runs.
pub fn run(opts: &TimeOptions, progress: &dyn Fn(&str)) -> Result<(Vec<Row>, Vec<LaunchRun>)> {
    if !opts.launch.is_file() {
        bail!(
            "{} not found; build the binaries first (cargo build --release --workspace --bins)",
            opts.launch.display()
        );
    }
    std::fs::create_dir_all(&opts.work_dir)
        .with_context(|| format!("creating {}", opts.work_dir.display()))?;
    let _cleanup = RemoveOnDrop(opts.work_dir.clone());
    let mut runs = Vec::new();
    for seed in 1..=opts.seeds as u64 {
        for &actors in &opts.actor_counts {
            let r = launch_once(
                &opts.launch,
                actors,
                seed,
                &opts.extra_args,
                &opts.work_dir.join(format!("a{actors}-{seed}")),
                opts.run_timeout,
            )?;
            progress(&format!(
                "time: --actors {actors} --seed {seed}: {:.2} s, {} steps, solved {}",
                r.command_seconds, r.env_steps, r.solved
            ));
            runs.push(r);
        }
    }

    let mut rows = Vec::new();
    for &actors in &opts.actor_counts {
        let of: Vec<&LaunchRun> = runs.iter().filter(|r| r.actors == actors).collect();
        let case = format!("launch --actors {actors}");
        let solved = of.iter().filter(|r| r.solved).count();
        rows.push(
            Row::value(
                SECTION,
                &case,
                "solved",
                "runs",
                solved as f64 / of.len().max(1) as f64,
            )
            .with_text(format!("{solved}/{}", of.len())),
        );
        let col = |f: &dyn Fn(&LaunchRun) -> f64| of.iter().map(|r| f(r)).collect::<Vec<f64>>();
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "command wall time",
            "s",
            col(&|r| r.command_seconds),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "learner wall_seconds",
            "s",
            col(&|r| r.wall_seconds),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "learner: first update done",
            "s",
            col(&|r| r.first_update_seconds),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "outside learner clock",
            "s",
            col(&|r| r.command_seconds - r.wall_seconds),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "env steps",
            "steps",
            col(&|r| r.env_steps as f64),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "updates",
            "updates",
            col(&|r| r.updates as f64),
        ));
    }
    Ok((rows, runs))
}
