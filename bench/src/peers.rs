//! The Python references of issue 7, run on the spot (`--peers`): the tutorial's algorithm in
//! PyTorch, Stable-Baselines3's PPO with rl-zoo's CartPole-v1 settings and a CleanRL-style
//! `ppo.py`, each `seeds` times through `scripts/peers` (`bench/peers/README.md` says what
//! each is). A peer's figure is its training time alone (Python's start-up and the
//! evaluations left out, as the issue's reference table counts it); proxima's is the whole
//! `launch --actors 2` command, start-up and evaluation included. The ratio rows compare
//! the two medians of the same benchmark run.

use crate::report::Row;
use crate::stats;
use anyhow::{bail, Context, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const SECTION: &str = "peers";

/// What to run (CartPole-v1; the suite section runs other tasks through [`run_one`]).
#[derive(Debug, Clone)]
pub struct PeersOptions {
    /// `scripts/peers` of this checkout.
    pub script: PathBuf,
    pub systems: Vec<String>,
    pub seeds: u32,
    /// Environment-step budget per run (None: each system's own).
    pub max_steps: Option<u64>,
}

/// One peer run, as `scripts/peers` prints it (one JSON line).
#[derive(Debug, Clone, Deserialize)]
pub struct PeerRun {
    pub system: String,
    pub seed: u64,
    pub solved: bool,
    pub env_steps: u64,
    pub train_seconds: f64,
    pub steps_per_second: f64,
    /// The task (older scripts printed none: CartPole-v1).
    #[serde(default = "cartpole")]
    pub env_id: String,
    /// Best and last greedy means of the run's evaluations (None: no evaluation ran).
    #[serde(default)]
    pub best_eval_mean: Option<f64>,
    #[serde(default)]
    pub last_eval_mean: Option<f64>,
    /// Seconds the evaluations took (left out of train_seconds).
    #[serde(default)]
    pub eval_seconds: f64,
    /// Process CPU seconds over the timed training intervals.
    #[serde(default)]
    pub cpu_seconds: Option<f64>,
    /// Further fresh episodes a passing evaluation had to be confirmed by (0: none); with
    /// them, `solved`, `env_steps` and `train_seconds` are those of the confirmed pass.
    #[serde(default)]
    pub confirm_episodes: u32,
    /// The first evaluation that reached the threshold, confirmed or not (None: none did).
    #[serde(default)]
    pub first_pass_steps: Option<u64>,
    #[serde(default)]
    pub first_pass_seconds: Option<f64>,
}

fn cartpole() -> String {
    "CartPole-v1".into()
}

/// `scripts/peers` next to this crate's checkout.
pub fn default_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("scripts")
        .join("peers")
}

/// One `scripts/peers --system SYSTEM --seed S [--env-id ENV] [--max-steps N] ARGS...` run,
/// its JSON line read back (progress goes to this process's stderr).
pub fn run_one(
    script: &Path,
    system: &str,
    env_id: Option<&str>,
    seed: u64,
    max_steps: Option<u64>,
    args: &[String],
) -> Result<PeerRun> {
    let mut cmd = Command::new(script);
    cmd.args(["--system", system, "--seed", &seed.to_string()]);
    if let Some(env) = env_id {
        cmd.args(["--env-id", env]);
    }
    if let Some(n) = max_steps {
        cmd.args(["--max-steps", &n.to_string()]);
    }
    cmd.args(args);
    let what = format!(
        "{} --system {system} --seed {seed}{}",
        script.display(),
        env_id.map(|e| format!(" --env-id {e}")).unwrap_or_default()
    );
    let out = cmd
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("starting {}", script.display()))?;
    if !out.status.success() {
        bail!("{what} failed ({})", out.status);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .with_context(|| format!("{what}: no JSON line in {text:?}"))?;
    let run: PeerRun = serde_json::from_str(line)
        .with_context(|| format!("{what}: unreadable result {line:?}"))?;
    if run.system != system || run.seed != seed || env_id.is_some_and(|e| e != run.env_id) {
        bail!("{what}: the script reported {line}");
    }
    Ok(run)
}

/// Runs every system over seeds 1..=N; returns the rows and the runs.
pub fn run(opts: &PeersOptions, progress: &dyn Fn(&str)) -> Result<(Vec<Row>, Vec<PeerRun>)> {
    if !opts.script.is_file() {
        bail!("{} not found", opts.script.display());
    }
    let mut rows = Vec::new();
    let mut all = Vec::new();
    for system in &opts.systems {
        let mut runs = Vec::new();
        for seed in 1..=opts.seeds {
            let r = run_one(
                &opts.script,
                system,
                None,
                u64::from(seed),
                opts.max_steps,
                &[],
            )?;
            progress(&format!(
                "peers: {system} seed {seed}: solved {} in {} steps, {:.2} s of training",
                r.solved, r.env_steps, r.train_seconds
            ));
            runs.push(r);
        }
        let solved: Vec<&PeerRun> = runs.iter().filter(|r| r.solved).collect();
        let case = system.clone();
        rows.push(
            Row::value(SECTION, &case, "solved", "runs", solved.len() as f64).with_text(format!(
                "{}/{}",
                solved.len(),
                runs.len()
            )),
        );
        let of = |f: fn(&PeerRun) -> f64| solved.iter().map(|r| f(r)).collect::<Vec<f64>>();
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "env steps to solved",
            "steps",
            of(|r| r.env_steps as f64),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "training seconds to solved",
            "s",
            of(|r| r.train_seconds),
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "training env steps/s",
            "steps/s",
            of(|r| r.steps_per_second),
        ));
        all.extend(runs);
    }
    Ok((rows, all))
}

/// Ratio rows: each peer's median training seconds to solved over proxima's median
/// `launch --actors 2` command time (from the time section's rows of the same run).
pub fn ratio_rows(rows: &[Row], runs: &[PeerRun], systems: &[String]) -> Vec<Row> {
    let proxima = rows.iter().find(|r| {
        r.section == "time" && r.case == "launch --actors 2" && r.metric == "command wall time"
    });
    let Some(proxima) = proxima else {
        return Vec::new();
    };
    systems
        .iter()
        .filter_map(|system| {
            let secs: Vec<f64> = runs
                .iter()
                .filter(|r| &r.system == system && r.solved)
                .map(|r| r.train_seconds)
                .collect();
            (!secs.is_empty()).then(|| {
                Row::value(
                    SECTION,
                    system.as_str(),
                    "its training s / proxima's launch --actors 2 s",
                    "ratio",
                    stats::median(&secs) / proxima.median,
                )
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(system: &str, seed: u64, solved: bool, secs: f64) -> PeerRun {
        PeerRun {
            system: system.into(),
            seed,
            solved,
            env_steps: 10_000,
            train_seconds: secs,
            steps_per_second: 10_000.0 / secs,
            env_id: "CartPole-v1".into(),
            best_eval_mean: None,
            last_eval_mean: None,
            eval_seconds: 0.0,
            cpu_seconds: None,
            confirm_episodes: 0,
            first_pass_steps: None,
            first_pass_seconds: None,
        }
    }

    /// The script's JSON line reads into a run (extra fields ignored).
    #[test]
    fn reads_the_scripts_line() {
        let line = r#"{"system": "cleanrl", "seed": 1, "solved": true, "env_steps": 12288, "train_seconds": 1.31, "steps_per_second": 9380.0, "evals": 12}"#;
        let r: PeerRun = serde_json::from_str(line).unwrap();
        assert_eq!(
            (r.system.as_str(), r.seed, r.env_steps),
            ("cleanrl", 1, 12288)
        );
        assert!(r.solved && r.train_seconds == 1.31);
        assert_eq!((r.env_id.as_str(), r.best_eval_mean), ("CartPole-v1", None));
        let line = r#"{"system": "sb3", "seed": 2, "solved": false, "env_steps": 20000, "train_seconds": 150.2, "steps_per_second": 133.2, "evals": 20, "eval_seconds": 31.0, "cpu_seconds": 101.5, "env_id": "MountainCarContinuous-v0", "best_eval_mean": 89.47, "last_eval_mean": 88.19}"#;
        let r: PeerRun = serde_json::from_str(line).unwrap();
        assert_eq!(r.env_id, "MountainCarContinuous-v0");
        assert_eq!(
            (r.best_eval_mean, r.last_eval_mean),
            (Some(89.47), Some(88.19))
        );
        assert_eq!((r.eval_seconds, r.cpu_seconds), (31.0, Some(101.5)));
    }

    /// Median training seconds of the solved runs over proxima's median command time:
    /// (1.0, 2.0, 3.0; the unsolved 100 s run left out) -> 2.0 / 0.5 = 4.
    #[test]
    fn ratio_by_hand() {
        let time = Row::from_samples(
            "time",
            "launch --actors 2",
            "command wall time",
            "s",
            vec![0.4, 0.5, 0.6],
        );
        let runs = [
            peer("sb3", 1, true, 1.0),
            peer("sb3", 2, true, 3.0),
            peer("sb3", 3, true, 2.0),
            peer("sb3", 4, false, 100.0),
        ];
        let rows = ratio_rows(&[time], &runs, &["sb3".to_string(), "none".to_string()]);
        assert_eq!(rows.len(), 1);
        assert!((rows[0].median - 4.0).abs() < 1e-12, "{}", rows[0].median);
        assert!(ratio_rows(&[], &runs, &["sb3".to_string()]).is_empty());
    }
}
