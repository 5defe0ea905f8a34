//! The classic-control suite (issue 13, item 7): per task, proxima's `launch --actors 2`
//! beside Stable-Baselines3 itself with rl-baselines3-zoo's PPO hyperparameters, both run to
//! the same threshold in the same benchmark invocation.
//!
//! For each task and each proxima seed S it runs
//! `launch --actors 2 --quiet --seed S --run-dir <work>/<task>-S --env-id <task>` (the fast
//! preset's settings for the task; its budget is the preset's `max_env_steps`) and takes the
//! command's seconds from spawn to exit, start-up and every evaluation included, and
//! `solved`, `env_steps` (of the policy judged solved) from `summary.json`. With SB3 on, the
//! same task's SB3 runs come between them, seed by seed (proxima S_k, then SB3 S_k), so slow
//! phases of a shared machine hit both: `scripts/peers --system sb3 --env-id <task> --seed S`
//! (`bench/peers/README.md`), training seconds only (Python's start-up and the evaluations
//! left out), the budget the zoo's `n_timesteps`.
//!
//! Solved, for both, by proxima's rule for the task: the greedy policy's mean return over
//! `eval_episodes` (100) fresh episodes reaches the task's threshold, and so does the mean of
//! `confirm_episodes` further fresh ones (the fast preset's: 300, Pendulum 1000), read from
//! the preset and handed to `scripts/peers`. SB3's first 100-episode pass (unconfirmed) is
//! reported beside it. The ratio rows divide SB3's median training seconds by proxima's
//! median command seconds; SB3 runs that did not solve within the zoo's budget enter that
//! median with their whole training time, a lower bound of their time to threshold, and the
//! ratio is then shown as "≥ x".

use crate::peers::{self, PeerRun};
use crate::report::{fmt_num, Row};
use crate::stats;
use crate::time_to_solved::{self, LaunchRun};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Duration;

const SECTION: &str = "suite";

/// The tasks, in the order they run, with rl-baselines3-zoo's `n_timesteps` for PPO
/// (hyperparams/ppo.yml), the budget of the SB3 runs and the yardstick of proxima's steps:
/// the five classic-control tasks (the default), and MuJoCo's InvertedPendulum-v5, a Python
/// environment (Python actors and evaluator; `--suite-envs InvertedPendulum-v5`; the zoo's
/// InvertedPendulum-v3 entry).
pub const TASKS: [(&str, u64); 6] = [
    ("CartPole-v1", 100_000),
    ("Acrobot-v1", 1_000_000),
    ("MountainCar-v0", 1_000_000),
    ("MountainCarContinuous-v0", 20_000),
    ("Pendulum-v1", 100_000),
    ("InvertedPendulum-v5", 1_000_000),
];

/// The threshold of a task: the preset's for proxima's own environments, Python's
/// description's (`python -m proxima_actor.describe`, with launch's default Python) for one
/// only Python has.
fn task_threshold(env_id: &str, preset: &proxima_learner::PpoConfig) -> Result<f64> {
    if proxima_envs::is_known(env_id) {
        return Ok(preset.reward_threshold);
    }
    let python = "python/.venv/bin/python";
    let out = std::process::Command::new(python)
        .args(["-m", "proxima_actor.describe", env_id])
        .output()
        .with_context(|| format!("running {python} (make it with scripts/python-actor-env)"))?;
    if !out.status.success() {
        bail!(
            "{env_id}: {}",
            String::from_utf8_lossy(&out.stderr)
                .trim()
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    let d =
        proxima_learner::config::EnvDescription::from_json(&String::from_utf8_lossy(&out.stdout))
            .map_err(anyhow::Error::msg)?;
    d.reward_threshold
        .with_context(|| format!("{env_id} declares no reward_threshold"))
}

/// The zoo's `n_timesteps` of a task of [`TASKS`].
pub fn zoo_budget(env_id: &str) -> Option<u64> {
    TASKS.iter().find(|(e, _)| *e == env_id).map(|(_, n)| *n)
}

/// A seed list from the command line: `1-5` (a range), `1,3,7`, `101-105,200`, or one seed.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |s: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| format!("{s:?} is not a seed (a whole number)"))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("empty seed range {part:?}"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
    }
    if out.is_empty() {
        return Err("no seeds given".into());
    }
    Ok(out)
}

/// What to run.
#[derive(Debug, Clone)]
pub struct SuiteOptions {
    /// The `launch` binary.
    pub launch: PathBuf,
    /// Tasks, in order (names of [`TASKS`]).
    pub envs: Vec<String>,
    /// proxima's seeds.
    pub seeds: Vec<u64>,
    /// `--actors` of every launch.
    pub actors: u32,
    /// More launch arguments (a budget, in quick mode).
    pub extra_args: Vec<String>,
    /// A launch taking longer than this is stopped (and counted as not solved).
    pub run_timeout: Duration,
    /// Scratch directory for the run directories; removed at the end.
    pub work_dir: PathBuf,
    /// SB3's seeds (empty: no SB3 runs).
    pub peer_seeds: Vec<u64>,
    /// Tasks SB3 runs on (a subset of `envs`).
    pub peer_envs: Vec<String>,
    /// `scripts/peers`.
    pub script: PathBuf,
    /// SB3's step budget (None: the zoo's `n_timesteps`).
    pub peer_max_steps: Option<u64>,
}

/// Everything one task's runs gave.
#[derive(Debug, Clone, Default)]
pub struct TaskRuns {
    pub env_id: String,
    /// proxima's solved rule for the task: greedy episodes per evaluation and confirmation
    /// episodes (SB3 is judged by the same).
    pub eval_episodes: u32,
    pub confirm_episodes: u32,
    pub proxima: Vec<LaunchRun>,
    pub sb3: Vec<PeerRun>,
}

struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs every task and returns the rows and the runs.
pub fn run(opts: &SuiteOptions, progress: &dyn Fn(&str)) -> Result<(Vec<Row>, Vec<TaskRuns>)> {
    if !opts.launch.is_file() {
        bail!(
            "{} not found; build the binaries first (cargo build --release --workspace --bins)",
            opts.launch.display()
        );
    }
    if !opts.peer_seeds.is_empty() && !opts.script.is_file() {
        bail!("{} not found", opts.script.display());
    }
    std::fs::create_dir_all(&opts.work_dir)
        .with_context(|| format!("creating {}", opts.work_dir.display()))?;
    let _cleanup = RemoveOnDrop(opts.work_dir.clone());
    let mut all = Vec::new();
    for env_id in &opts.envs {
        let preset = proxima_learner::PpoConfig::preset_for(proxima_learner::Preset::Fast, env_id);
        let mut task = TaskRuns {
            env_id: env_id.clone(),
            eval_episodes: preset.eval_episodes,
            confirm_episodes: proxima_learner::training::confirm_episodes(&preset) as u32,
            ..TaskRuns::default()
        };
        let peer_args = vec![
            "--eval-episodes".to_string(),
            task.eval_episodes.to_string(),
            "--confirm-episodes".to_string(),
            task.confirm_episodes.to_string(),
            "--threshold".to_string(),
            task_threshold(env_id, &preset)?.to_string(),
        ];
        let peer_seeds: &[u64] = if opts.peer_envs.contains(env_id) {
            &opts.peer_seeds
        } else {
            &[]
        };
        let mut args = vec!["--env-id".to_string(), env_id.clone()];
        args.extend(opts.extra_args.iter().cloned());
        for k in 0..opts.seeds.len().max(peer_seeds.len()) {
            if let Some(&seed) = opts.seeds.get(k) {
                let run_dir = opts.work_dir.join(format!("{env_id}-{seed}"));
                let r = time_to_solved::launch_once(
                    &opts.launch,
                    opts.actors,
                    seed,
                    &args,
                    &run_dir,
                    opts.run_timeout,
                )?;
                let _ = std::fs::remove_dir_all(&run_dir);
                progress(&format!(
                    "suite: proxima {env_id} seed {seed}: solved {} in {} steps, {:.2} s (launch)",
                    r.solved, r.env_steps, r.command_seconds
                ));
                task.proxima.push(r);
            }
            if let Some(&seed) = peer_seeds.get(k) {
                let r = peers::run_one(
                    &opts.script,
                    "sb3",
                    Some(env_id),
                    seed,
                    opts.peer_max_steps,
                    &peer_args,
                )?;
                progress(&format!(
                    "suite: sb3 {env_id} seed {seed}: solved {} in {} steps, {:.2} s of training (first 100-episode pass: {}; best greedy mean {})",
                    r.solved,
                    r.env_steps,
                    r.train_seconds,
                    r.first_pass_steps
                        .map(|n| format!("{n} steps, {:.2} s", r.first_pass_seconds.unwrap_or(f64::NAN)))
                        .unwrap_or_else(|| "none".into()),
                    r.best_eval_mean.map(fmt_num).unwrap_or_else(|| "-".into())
                ));
                task.sb3.push(r);
            }
        }
        all.push(task);
    }
    let rows = all.iter().flat_map(task_rows).collect();
    Ok((rows, all))
}

/// The rows of one task: proxima's, SB3's (when it ran), the ratio.
pub fn task_rows(t: &TaskRuns) -> Vec<Row> {
    let case = t.env_id.as_str();
    let mut rows = Vec::new();
    let p_solved: Vec<&LaunchRun> = t.proxima.iter().filter(|r| r.solved).collect();
    if !t.proxima.is_empty() {
        rows.push(
            Row::value(
                SECTION,
                case,
                "proxima solved",
                "runs",
                p_solved.len() as f64,
            )
            .with_text(format!("{}/{}", p_solved.len(), t.proxima.len())),
        );
        rows.push(Row::from_samples(
            SECTION,
            case,
            "proxima env steps to threshold",
            "steps",
            p_solved.iter().map(|r| r.env_steps as f64).collect(),
        ));
        rows.push(Row::from_samples(
            SECTION,
            case,
            "proxima command seconds to threshold",
            "s",
            p_solved.iter().map(|r| r.command_seconds).collect(),
        ));
        if p_solved.len() < t.proxima.len() {
            rows.push(Row::from_samples(
                SECTION,
                case,
                "proxima unsolved: last greedy mean",
                "return",
                t.proxima
                    .iter()
                    .filter(|r| !r.solved)
                    .filter_map(|r| r.eval_mean_return)
                    .collect(),
            ));
        }
    }
    rows.push(
        Row::value(
            SECTION,
            case,
            "solved rule (both): greedy episodes",
            "episodes",
            f64::from(t.eval_episodes),
        )
        .with_text(if t.confirm_episodes > 0 {
            format!("{} + {} confirming", t.eval_episodes, t.confirm_episodes)
        } else {
            t.eval_episodes.to_string()
        }),
    );
    if let Some(budget) = zoo_budget(case) {
        rows.push(Row::value(
            SECTION,
            case,
            "rl-zoo budget (n_timesteps)",
            "steps",
            budget as f64,
        ));
    }
    if t.sb3.is_empty() {
        return rows;
    }
    let s_solved: Vec<&PeerRun> = t.sb3.iter().filter(|r| r.solved).collect();
    rows.push(
        Row::value(SECTION, case, "sb3 solved", "runs", s_solved.len() as f64).with_text(format!(
            "{}/{}",
            s_solved.len(),
            t.sb3.len()
        )),
    );
    rows.push(Row::from_samples(
        SECTION,
        case,
        "sb3 env steps to threshold",
        "steps",
        s_solved.iter().map(|r| r.env_steps as f64).collect(),
    ));
    rows.push(Row::from_samples(
        SECTION,
        case,
        "sb3 training seconds to threshold",
        "s",
        s_solved.iter().map(|r| r.train_seconds).collect(),
    ));
    if s_solved.len() < t.sb3.len() {
        let unsolved: Vec<&PeerRun> = t.sb3.iter().filter(|r| !r.solved).collect();
        rows.push(Row::from_samples(
            SECTION,
            case,
            "sb3 unsolved: best greedy mean",
            "return",
            unsolved.iter().filter_map(|r| r.best_eval_mean).collect(),
        ));
        rows.push(Row::from_samples(
            SECTION,
            case,
            "sb3 unsolved: training seconds (whole budget)",
            "s",
            unsolved.iter().map(|r| r.train_seconds).collect(),
        ));
    }
    let passed: Vec<&PeerRun> = t
        .sb3
        .iter()
        .filter(|r| r.first_pass_steps.is_some())
        .collect();
    if t.confirm_episodes > 0 {
        rows.push(
            Row::value(
                SECTION,
                case,
                "sb3 first 100-episode pass (unconfirmed)",
                "runs",
                passed.len() as f64,
            )
            .with_text(format!("{}/{}", passed.len(), t.sb3.len())),
        );
        rows.push(Row::from_samples(
            SECTION,
            case,
            "sb3 first pass: env steps",
            "steps",
            passed
                .iter()
                .filter_map(|r| r.first_pass_steps)
                .map(|n| n as f64)
                .collect(),
        ));
        rows.push(Row::from_samples(
            SECTION,
            case,
            "sb3 first pass: training seconds",
            "s",
            passed.iter().filter_map(|r| r.first_pass_seconds).collect(),
        ));
    }
    rows.push(Row::from_samples(
        SECTION,
        case,
        "sb3 training env steps/s",
        "steps/s",
        t.sb3.iter().map(|r| r.steps_per_second).collect(),
    ));
    rows.extend(ratio_row(t));
    if t.confirm_episodes > 0 {
        rows.extend(first_pass_ratio_row(t));
    }
    rows
}

fn proxima_median_seconds(t: &TaskRuns) -> Option<f64> {
    let secs: Vec<f64> = t
        .proxima
        .iter()
        .filter(|r| r.solved)
        .map(|r| r.command_seconds)
        .collect();
    (!secs.is_empty()).then(|| stats::median(&secs))
}

/// SB3's median training seconds to its first unconfirmed 100-episode pass (a run without
/// one: its whole training time, a lower bound) over proxima's median command seconds.
pub fn first_pass_ratio_row(t: &TaskRuns) -> Option<Row> {
    let proxima = proxima_median_seconds(t)?;
    if t.sb3.is_empty() {
        return None;
    }
    let sb3: Vec<f64> = t
        .sb3
        .iter()
        .map(|r| r.first_pass_seconds.unwrap_or(r.train_seconds))
        .collect();
    let ratio = stats::median(&sb3) / proxima;
    let row = Row::value(
        SECTION,
        t.env_id.as_str(),
        "sb3 first-pass training s / proxima launch s",
        "ratio",
        ratio,
    );
    Some(if t.sb3.iter().any(|r| r.first_pass_seconds.is_none()) {
        row.with_text(format!("≥ {}", fmt_num(ratio)))
    } else {
        row
    })
}

/// SB3's median training seconds (unsolved runs: their whole training time, a lower bound)
/// over proxima's median command seconds of the solved runs; None when either has nothing.
pub fn ratio_row(t: &TaskRuns) -> Option<Row> {
    let proxima = proxima_median_seconds(t)?;
    if t.sb3.is_empty() {
        return None;
    }
    let sb3: Vec<f64> = t.sb3.iter().map(|r| r.train_seconds).collect();
    let ratio = stats::median(&sb3) / proxima;
    let row = Row::value(
        SECTION,
        t.env_id.as_str(),
        "sb3 training s / proxima launch s",
        "ratio",
        ratio,
    );
    Some(if t.sb3.iter().any(|r| !r.solved) {
        row.with_text(format!("≥ {}", fmt_num(ratio)))
    } else {
        row
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn launch(seed: u64, solved: bool, secs: f64, steps: u64) -> LaunchRun {
        LaunchRun {
            actors: 2,
            seed,
            exit_code: Some(if solved { 0 } else { 3 }),
            command_seconds: secs,
            solved,
            env_steps: steps,
            updates: 1,
            wall_seconds: secs - 0.2,
            first_update_seconds: 0.02,
            eval_mean_return: Some(if solved { -90.0 } else { -150.0 }),
        }
    }

    fn sb3(seed: u64, solved: bool, secs: f64) -> PeerRun {
        PeerRun {
            system: "sb3".into(),
            seed,
            solved,
            env_steps: 100_000,
            train_seconds: secs,
            steps_per_second: 100_000.0 / secs,
            env_id: "Acrobot-v1".into(),
            best_eval_mean: Some(if solved { -95.0 } else { -120.0 }),
            last_eval_mean: None,
            eval_seconds: 1.0,
            cpu_seconds: None,
            confirm_episodes: 300,
            first_pass_steps: solved.then_some(50_000),
            first_pass_seconds: solved.then_some(secs / 2.0),
        }
    }

    #[test]
    fn seeds_parse() {
        assert_eq!(parse_seeds("1-5").unwrap(), vec![1, 2, 3, 4, 5]);
        assert_eq!(parse_seeds("7").unwrap(), vec![7]);
        assert_eq!(
            parse_seeds("101-103, 200").unwrap(),
            vec![101, 102, 103, 200]
        );
        assert!(parse_seeds("5-1").is_err());
        assert!(parse_seeds("x").is_err());
        assert!(parse_seeds("").is_err());
    }

    /// SB3 3/3 solved in 30, 10, 20 s; proxima's solved runs 1, 3 s (the unsolved 100 s
    /// left out): 20 / 2 = 10, shown as a plain number.
    #[test]
    fn ratio_by_hand() {
        let t = TaskRuns {
            env_id: "Acrobot-v1".into(),
            eval_episodes: 100,
            confirm_episodes: 300,
            proxima: vec![
                launch(1, true, 1.0, 50_000),
                launch(2, false, 100.0, 1_000_000),
                launch(3, true, 3.0, 70_000),
            ],
            sb3: vec![sb3(1, true, 30.0), sb3(2, true, 10.0), sb3(3, true, 20.0)],
        };
        let r = ratio_row(&t).unwrap();
        assert!((r.median - 10.0).abs() < 1e-12, "{}", r.median);
        assert!(r.text.is_none());
        let rows = task_rows(&t);
        let get = |m: &str| rows.iter().find(|r| r.metric == m).unwrap();
        assert_eq!(get("proxima solved").text.as_deref(), Some("2/3"));
        assert_eq!(get("proxima env steps to threshold").median, 60_000.0);
        assert_eq!(get("proxima command seconds to threshold").median, 2.0);
        assert_eq!(get("proxima unsolved: last greedy mean").median, -150.0);
        assert_eq!(get("rl-zoo budget (n_timesteps)").median, 1e6);
        assert_eq!(get("sb3 solved").text.as_deref(), Some("3/3"));
        assert!(!rows.iter().any(|r| r.metric.starts_with("sb3 unsolved")));
        assert_eq!(
            get("solved rule (both): greedy episodes").text.as_deref(),
            Some("100 + 300 confirming")
        );
        // First passes at half the seconds: 10 / 2 = 5.
        let first = get("sb3 first-pass training s / proxima launch s");
        assert!((first.median - 5.0).abs() < 1e-12 && first.text.is_none());
        assert_eq!(get("sb3 first pass: env steps").median, 50_000.0);
    }

    /// An SB3 run unsolved within the budget enters the median with its whole training
    /// time (a lower bound): SB3 10, 40 (unsolved), 50 (unsolved) -> 40 / 2 = "≥ 20.0".
    #[test]
    fn unsolved_peers_make_a_lower_bound() {
        let t = TaskRuns {
            env_id: "MountainCar-v0".into(),
            eval_episodes: 100,
            confirm_episodes: 300,
            proxima: vec![launch(1, true, 2.0, 200_000)],
            sb3: vec![sb3(1, true, 10.0), sb3(2, false, 40.0), sb3(3, false, 50.0)],
        };
        let r = ratio_row(&t).unwrap();
        assert!((r.median - 20.0).abs() < 1e-12);
        assert_eq!(r.text.as_deref(), Some("≥ 20.0"));
        let rows = task_rows(&t);
        let best = rows
            .iter()
            .find(|r| r.metric == "sb3 unsolved: best greedy mean")
            .unwrap();
        assert_eq!(best.samples, vec![-120.0, -120.0]);
        // First pass: 5 (solved run), 40 and 50 (none: whole training) -> 40 / 2, a bound.
        let first = first_pass_ratio_row(&t).unwrap();
        assert_eq!(first.text.as_deref(), Some("≥ 20.0"));
        // No proxima run solved: no ratio.
        let none = TaskRuns {
            proxima: vec![launch(1, false, 9.0, 1)],
            ..t
        };
        assert!(ratio_row(&none).is_none());
    }
}
