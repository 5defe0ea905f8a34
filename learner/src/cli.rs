//! The learner's command line: what the `learner` binary (and a program serving every role)
//! runs.

use crate::config::{PpoOverrides, Preset};
use crate::run_log::StopReason;
use crate::service::{run_learner, ServiceOptions};
use clap::Parser;
use std::ffi::OsString;
use std::path::PathBuf;

/// The learner of a proxima run: publishes the run spec and weights over shared memory,
/// trains PPO on the rollouts its actors send, evaluates, checkpoints, and stops the run
/// when solved or a budget is spent. Exit code: 0 solved, 3 budget spent unsolved,
/// 130 interrupted, 2 bad arguments, 1 failure.
#[derive(Parser)]
#[command(name = "learner", version)]
pub struct Args {
    /// Run name shared with the actors (1-24 of A-Z a-z 0-9 _ -)
    #[arg(long)]
    run: String,
    /// Run directory for metrics, configuration, checkpoints and summary.json (default: runs/<run>)
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Number of actors that will join (actor ids 0..N-1)
    #[arg(long, default_value_t = 1)]
    actors: u32,
    /// Starting point of every hyperparameter: fast or seed
    #[arg(long, default_value = "fast")]
    preset: Preset,
    /// TOML file of hyperparameters laid over the preset (flags override it)
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue the run in --run-dir from its last checkpoint (policy, optimizer, counters, learning-rate schedule); metrics are appended
    #[arg(long)]
    resume: bool,
    /// Collect and train in this one process, without actors or shared memory
    #[arg(long)]
    in_process: bool,
    /// libtorch threads of the update (the machine's cores are shared by all processes)
    #[arg(long, default_value_t = 1)]
    torch_threads: i32,
    /// Threads of each gradient step: 2 runs the critic's half beside the actor's (the same
    /// numbers, bit for bit); auto (default) does so except while the background evaluator
    /// plays, which then has the second core; 1 keeps one thread
    #[arg(long, value_name = "1|2|auto", default_value = "auto")]
    update_threads: crate::update::UpdateThreads,
    /// Print only the final lines
    #[arg(long)]
    quiet: bool,
    /// Only check that the configured --device can be used here, then exit (0 usable, 2 not)
    #[arg(long)]
    check_device: bool,
    /// An environment only Python has: the JSON file `python -m proxima_actor.describe ENV`
    /// printed (spaces, time limit, threshold); the evaluator process (`python -m
    /// proxima_actor --run R --evaluator`) plays the greedy evaluations. launch writes it.
    #[arg(long, value_name = "FILE")]
    env_description: Option<PathBuf>,
    #[command(flatten)]
    hyperparameters: PpoOverrides,
}

/// Parses `args` (the first one is the program's name) and runs the learner; ends the
/// process with the learner's exit code.
pub fn main(args: impl IntoIterator<Item = impl Into<OsString> + Clone>) -> ! {
    let args = Args::parse_from(args);
    // The run's files (run directory, checkpoints, metrics) are its user's alone, like its
    // shared memory.
    // SAFETY: umask only changes this process's file-creation mask.
    unsafe {
        libc::umask(0o077);
    }
    let run_dir = args
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&args.run));
    // A resumed run starts from the configuration it was saved with (flags still override it).
    let config_file = args.config.clone().or_else(|| {
        args.resume
            .then(|| run_dir.join(crate::config::files::CONFIG_FILE))
    });
    let python_env = match &args.env_description {
        Some(path) => match std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read --env-description {}: {e}", path.display()))
            .and_then(|text| {
                crate::config::EnvDescription::from_json(&text)
                    .map_err(|e| format!("--env-description {}: {e}", path.display()))
            }) {
            Ok(d) => Some(d),
            Err(e) => {
                eprintln!("learner: error: {e}");
                crate::exit_now(2);
            }
        },
        None => None,
    };
    let cfg = match crate::config::effective_config_for(
        args.preset,
        config_file.as_deref(),
        &args.hyperparameters,
        python_env.as_ref(),
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("learner: error: {e}");
            crate::exit_now(2);
        }
    };
    if let Err(e) = proxima_protocol::validate_run_name(&args.run) {
        eprintln!("learner: error: {e}");
        crate::exit_now(2);
    }
    if args.actors == 0 || args.actors > proxima_protocol::MAX_ACTORS {
        eprintln!(
            "learner: error: --actors must be in 1..={}",
            proxima_protocol::MAX_ACTORS
        );
        crate::exit_now(2);
    }
    if args.check_device {
        let usable =
            crate::config::parse_device(&cfg.device).and_then(crate::network::usable_device);
        if let Err(e) = usable {
            eprintln!("learner: error: {e}");
            crate::exit_now(2);
        }
        crate::exit_now(0);
    }
    tch::set_num_threads(args.torch_threads.max(1));
    crate::update::set_default_update_threads(args.update_threads);
    proxima_protocol::shutdown::install();
    let in_process =
        args.in_process || cfg.advantage == crate::config::AdvantageKind::EpisodeReturns;
    if in_process && python_env.is_some() {
        eprintln!(
            "learner: error: {} is a Python environment: only actors step it (drop --in-process)",
            cfg.env_id
        );
        crate::exit_now(2);
    }
    let result = if in_process {
        crate::in_process::train_in_process(
            &cfg,
            Some(&run_dir),
            &proxima_protocol::shutdown::requested,
            args.quiet,
            args.resume,
        )
    } else {
        let opts = ServiceOptions {
            run: args.run.clone(),
            run_dir,
            num_actors: args.actors,
            quiet: args.quiet,
            resume: args.resume,
            python_env,
        };
        run_learner(&cfg, &opts)
    };
    // The node is closed with run_learner's return; the run's last process removes its files.
    if !in_process {
        if let Err(e) = proxima_protocol::leave_run(&args.run) {
            eprintln!("learner: {e}");
        }
    }
    let code = match result {
        Ok(s) => match s.stop_reason {
            StopReason::Solved => 0,
            StopReason::Interrupted => 130,
            StopReason::Failed(_) => 1,
            _ => 3,
        },
        Err(e) if e.downcast_ref::<crate::training::BadDevice>().is_some() => {
            eprintln!("learner: error: {e}");
            2
        }
        Err(e) => {
            eprintln!("learner: error: {e:#}");
            1
        }
    };
    crate::exit_now(code);
}
