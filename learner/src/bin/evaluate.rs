//! `evaluate`: loads a saved policy and plays greedy episodes with it; optionally renders one
//! episode as an animated GIF (every built-in environment has a scene), reports as JSON,
//! and (re)writes a run's plots.
//!
//! # Layout
//! - this file: the command line, loading, the report (text or `--json`);
//! - `evaluate/episode.rs`: one greedy episode on the typed environments, every state kept;
//! - `evaluate/canvas.rs`: the indexed drawing surface, its shapes, the real-time GIF writer;
//! - `evaluate/scenes.rs` and `evaluate/scenes/*.rs`: one scene per environment (cart-pole,
//!   double pendulum, car on the hill, pendulum).

#[path = "evaluate/canvas.rs"]
mod canvas;
#[path = "evaluate/episode.rs"]
mod episode;
#[path = "evaluate/scenes.rs"]
mod scenes;

use anyhow::{bail, Context, Result};
use clap::Parser;
use proxima_learner::evaluate::evaluate_greedy;
use proxima_learner::Policy;
use proxima_policy::checkpoint::{read_policy, PolicyFile, POLICY_ARCH_FILE, POLICY_FORMAT};
use proxima_policy::{Activation, PolicyArch};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tch::Device;

/// Evaluates a saved proxima policy: N greedy episodes (the most probable action, or the
/// Gaussian's mean clipped to the action space; dropout off; observation normalisation as
/// saved), stepped together, then their mean, standard deviation, min and max. Exit code: 0
/// on success, 1 on any error (missing or corrupt checkpoint, unwritable output), 2 on bad
/// arguments.
#[derive(Parser)]
#[command(name = "evaluate", version)]
struct Args {
    /// Checkpoint directory (holding policy.json and policy.safetensors) or a run directory
    /// (its checkpoint/ is used)
    #[arg(long, value_name = "DIR", required_unless_present = "plots")]
    checkpoint: Option<PathBuf>,
    /// Greedy episodes to play
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    episodes: u64,
    /// Seed of the first episode; episode i is seeded with SEED + i
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also render one greedy episode (seeded with SEED, the evaluation's episode 0) as an
    /// animated GIF in real time: the cart and pole, Acrobot's double pendulum, the car on
    /// MountainCar's hill, or the pendulum with its torque
    #[arg(long, value_name = "FILE")]
    gif: Option<PathBuf>,
    /// (Re)write train_returns.png, test_returns.png and losses.png of this run directory
    /// from its metrics.csv
    #[arg(long, value_name = "RUN_DIR")]
    plots: Option<PathBuf>,
    /// Threshold line of the plots (default: reward_threshold of RUN_DIR/config.toml, else 475)
    #[arg(long)]
    reward_threshold: Option<f64>,
    /// Print one JSON object on stdout instead of the text lines (checkpoint, env_id, arch,
    /// parameters, episodes, seeds, returns, mean, std, min, max; gif and plots when asked)
    #[arg(long)]
    json: bool,
}

/// Everything `evaluate` found, printed as text or (`--json`) as one JSON object.
#[derive(Debug, Serialize)]
struct Report {
    #[serde(flatten)]
    eval: Option<EvalReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    plots: Option<Vec<PathBuf>>,
}

#[derive(Debug, Serialize)]
struct EvalReport {
    /// The checkpoint directory that was loaded.
    checkpoint: PathBuf,
    env_id: String,
    arch: PolicyArch,
    /// Number of parameters (trained ones and observation statistics).
    parameters: usize,
    episodes: usize,
    /// `seeds[i]` seeded the episode of `returns[i]`.
    seeds: Vec<u64>,
    returns: Vec<f64>,
    mean: f64,
    std: f64,
    min: f64,
    max: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    gif: Option<GifReport>,
}

#[derive(Debug, Serialize)]
struct GifReport {
    path: PathBuf,
    seed: u64,
    steps: usize,
    frames: usize,
    /// The return of the drawn episode (the evaluation's episode 0).
    #[serde(rename = "return")]
    episode_return: f64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    tch::set_num_threads(1);
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined by ": ".
            eprintln!("evaluate: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(args: &Args) -> Result<()> {
    let report = build_report(args, !args.json)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else if let Some(plots) = &report.plots {
        for p in plots {
            println!("plot: {}", p.display());
        }
    }
    Ok(())
}

/// Evaluates, draws and plots as `args` ask; with `print`, writes the text lines as it goes.
fn build_report(args: &Args, print: bool) -> Result<Report> {
    let mut report = Report {
        eval: None,
        plots: None,
    };
    if let Some(dir) = &args.checkpoint {
        report.eval = Some(evaluate_checkpoint(args, dir, print)?);
    } else if args.gif.is_some() {
        bail!("--gif needs --checkpoint");
    }
    if let Some(run_dir) = &args.plots {
        if !run_dir.is_dir() {
            bail!("{}: no such run directory", run_dir.display());
        }
        let threshold = match args.reward_threshold {
            Some(t) => t,
            None => threshold_of_run(run_dir)?,
        };
        report.plots = Some(
            proxima_learner::plots::write_plots(run_dir, threshold).map_err(anyhow::Error::msg)?,
        );
    }
    Ok(report)
}

fn evaluate_checkpoint(args: &Args, dir: &Path, print: bool) -> Result<EvalReport> {
    let dir = checkpoint_dir(dir)?;
    let (file, policy) = load(&dir)?;
    if print {
        println!(
            "checkpoint: {} ({})",
            dir.display(),
            describe(&file, &policy)
        );
    }
    let eval = evaluate_greedy(
        &policy,
        &file.env_id,
        args.episodes as usize,
        args.seed,
        None,
    )
    .map_err(anyhow::Error::msg)
    .context("evaluation failed")?;
    let seeds: Vec<u64> = (0..args.episodes)
        .map(|i| args.seed.wrapping_add(i))
        .collect();
    if print {
        // Whole returns (CartPole, Acrobot, MountainCar) without decimals.
        let whole = eval.returns.iter().all(|r| r.fract() == 0.0);
        let p = if whole { 0 } else { 2 };
        println!(
            "greedy episodes: {} (seeds {}..={})",
            eval.returns.len(),
            args.seed,
            seeds.last().copied().unwrap_or(args.seed)
        );
        println!("mean return: {:.2}", eval.mean);
        println!("std:         {:.2}", eval.std);
        println!("min:         {:.p$}", eval.min);
        println!("max:         {:.p$}", eval.max);
    }
    let gif = match &args.gif {
        None => None,
        Some(path) => {
            let episode = episode::play_greedy(&policy, &file.env_id, args.seed)?;
            let frames = scenes::write_episode_gif(path, &episode)
                .with_context(|| format!("writing {}", path.display()))?;
            let g = GifReport {
                path: path.clone(),
                seed: args.seed,
                steps: episode.len(),
                frames,
                episode_return: episode.episode_return,
            };
            if print {
                println!(
                    "gif: {} ({} steps, seed {}, return {:.2}, {} frames)",
                    g.path.display(),
                    g.steps,
                    g.seed,
                    g.episode_return,
                    g.frames
                );
            }
            Some(g)
        }
    };
    Ok(EvalReport {
        checkpoint: dir,
        env_id: file.env_id.clone(),
        arch: file.arch.clone(),
        parameters: policy.num_params(),
        episodes: eval.returns.len(),
        seeds,
        returns: eval.returns,
        mean: eval.mean,
        std: eval.std,
        min: eval.min,
        max: eval.max,
        gif,
    })
}

/// `CartPole-v1, 4-64-64-2 tanh, categorical over 2 actions, 9155 parameters`.
fn describe(file: &PolicyFile, policy: &Policy) -> String {
    let a = &file.arch;
    let activation = match a.activation {
        Activation::Relu => "relu",
        Activation::Tanh => "tanh",
    };
    format!(
        "{}, {}-{}-{}-{} {}{}, {}{}, {} parameters",
        file.env_id,
        a.obs_dim,
        a.hidden,
        a.hidden,
        a.action.head_outputs(),
        activation,
        if a.shared_backbone {
            ", shared backbone"
        } else {
            ""
        },
        a.action,
        if a.normalize_observations {
            ", observations normalised"
        } else {
            ""
        },
        policy.num_params(),
    )
}

/// `dir` itself when it holds policy.json, else `dir/checkpoint` when that does.
fn checkpoint_dir(dir: &Path) -> Result<PathBuf> {
    if !dir.is_dir() {
        bail!("{}: no such directory", dir.display());
    }
    if dir.join(POLICY_ARCH_FILE).is_file() {
        return Ok(dir.to_path_buf());
    }
    let inner = dir.join("checkpoint");
    if inner.join(POLICY_ARCH_FILE).is_file() {
        return Ok(inner);
    }
    bail!(
        "{}: no {POLICY_ARCH_FILE} here nor in its checkpoint/ (give a run directory or a checkpoint directory)",
        dir.display()
    )
}

fn load(dir: &Path) -> Result<(PolicyFile, Policy)> {
    let (file, flat) = read_policy(dir)?;
    if file.format != POLICY_FORMAT {
        bail!(
            "{}: format '{}', expected '{POLICY_FORMAT}'",
            dir.join(POLICY_ARCH_FILE).display(),
            file.format
        );
    }
    file.arch
        .validate()
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", dir.join(POLICY_ARCH_FILE).display()))?;
    let mut policy = Policy::new(&file.arch, Device::Cpu)?;
    policy.load_flat(&flat)?;
    Ok((file, policy))
}

/// The reward threshold that a run trained against, from its config.toml (475, CartPole-v1's,
/// when the file or the key is missing).
fn threshold_of_run(run_dir: &Path) -> Result<f64> {
    let path = run_dir.join(proxima_learner::config::files::CONFIG_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(475.0);
    };
    let table: toml::Table = text
        .parse()
        .with_context(|| format!("{}: not valid TOML", path.display()))?;
    match table.get("reward_threshold") {
        None => Ok(475.0),
        Some(v) => v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .with_context(|| format!("{}: reward_threshold is not a number", path.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proxima_learner::PpoConfig;

    /// A checkpoint of an untrained policy for `env_id` (the fast preset's network) in a
    /// new temporary directory.
    fn untrained_checkpoint(env_id: &str, tag: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("proxima-evaluate-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let env = proxima_envs::VecEnv::new(env_id, 1).unwrap();
        let arch = PpoConfig::preset_for(proxima_learner::Preset::Fast, env_id).policy_arch(
            env.obs_dim(),
            proxima_rollout::distribution_for(&env.spec().action_space),
        );
        let policy = Policy::new(&arch, Device::Cpu).unwrap();
        proxima_policy::checkpoint::write_policy(
            &dir,
            env_id,
            &arch,
            &policy.to_flat_vec().unwrap(),
        )
        .unwrap();
        dir
    }

    #[test]
    fn json_report_has_every_field() {
        let dir = untrained_checkpoint("Pendulum-v1", "json");
        let gif = dir.join("episode.gif");
        let args = Args::try_parse_from([
            "evaluate".as_ref(),
            "--checkpoint".as_ref(),
            dir.as_os_str(),
            "--episodes".as_ref(),
            "3".as_ref(),
            "--seed".as_ref(),
            "4".as_ref(),
            "--gif".as_ref(),
            gif.as_os_str(),
            "--json".as_ref(),
        ])
        .unwrap();
        let report = build_report(&args, false).unwrap();
        let text = serde_json::to_string(&report).unwrap();
        assert!(!text.contains('\n'), "one line: {text}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["env_id"], "Pendulum-v1");
        assert_eq!(v["checkpoint"], dir.to_str().unwrap());
        assert_eq!(v["episodes"], 3);
        assert_eq!(v["seeds"], serde_json::json!([4, 5, 6]));
        assert_eq!(v["arch"]["action"]["kind"], "diag_gaussian");
        assert_eq!(v["arch"]["normalize_observations"], true);
        let returns: Vec<f64> = v["returns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_f64().unwrap())
            .collect();
        assert_eq!(returns.len(), 3);
        let mean = returns.iter().sum::<f64>() / 3.0;
        assert!((v["mean"].as_f64().unwrap() - mean).abs() < 1e-9, "{v}");
        let min = returns.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(v["min"].as_f64().unwrap(), min);
        assert!(v["std"].as_f64().unwrap() >= 0.0);
        assert!(v["max"].as_f64().unwrap() >= v["mean"].as_f64().unwrap());
        // The drawn episode is the evaluation's first (seed 4): Pendulum's 200 steps, the
        // same return up to the rounding of a batch of 3 against a batch of 1 in libtorch's
        // matrix products (bit for bit against an evaluation of one episode: see
        // episode::tests).
        assert_eq!(v["gif"]["seed"], 4);
        assert_eq!(v["gif"]["steps"], 200);
        assert_eq!(v["gif"]["frames"], 201);
        let r = v["gif"]["return"].as_f64().unwrap();
        assert!(
            (r - returns[0]).abs() <= 1e-4 * returns[0].abs(),
            "{r} vs {}",
            returns[0]
        );
        assert!(gif.is_file());
        assert!(v.get("plots").is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn gif_needs_a_known_environment_and_a_checkpoint() {
        let args = Args::try_parse_from(["evaluate", "--plots", "/nonexistent", "--gif", "x.gif"])
            .unwrap();
        let e = build_report(&args, false).unwrap_err().to_string();
        assert!(e.contains("--gif needs --checkpoint"), "{e}");
    }

    #[test]
    fn checkpoint_dir_errors_are_clear() {
        let missing = Path::new("/nonexistent/proxima-run");
        let e = checkpoint_dir(missing).unwrap_err().to_string();
        assert!(e.contains("no such directory"), "{e}");
        let empty = std::env::temp_dir().join(format!("proxima-evaluate-{}", std::process::id()));
        std::fs::create_dir_all(&empty).unwrap();
        let e = checkpoint_dir(&empty).unwrap_err().to_string();
        assert!(e.contains("no policy.json"), "{e}");
        std::fs::remove_dir_all(&empty).unwrap();
    }
}
