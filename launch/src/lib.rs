//! `launch`: one command that trains. It checks the configuration, makes a run id and a
//! run directory, starts the learner and N actors with the same isolated iceoryx2
//! configuration, forwards Ctrl-C and SIGTERM, restarts crashed actors, reaps every child
//! and removes the run's shared-memory files at the end.
//!
//! A run may span several hosts: `launch --listen ENDPOINT --remote-actors M` on the learner's
//! host adds a bridge (`bridge` binary) that the other hosts join with
//! `launch --join ENDPOINT --actors K` (a bridge and K actors, no learner).
//!
//! # Layout
//! - [`LaunchArgs`]: the command line.
//! - [`run`]: the supervisor loop; returns the process exit code.
//! - `supervise` (private): one child process, its restarts and its signals.
//! - `bridge` (private): the bridge process of a run across hosts, supervised.
//! - `child_wait` (private): the supervisor's pause, cut short when a child exits.
//! - `join` (private): `launch --join`, this host's actors of another host's run.
//! - `python_env` (private): a run on an environment only Python has: its description,
//!   Python actors and the evaluator process.

use anyhow::{bail, Context, Result};
use clap::Parser;
use proxima_config::{AdvantageKind, PpoOverrides, Preset};
use proxima_protocol::shutdown;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

mod bridge;
mod child_wait;
mod join;
mod python_env;

/// Exit codes shared by launch and learner.
pub mod exit_code {
    /// The run reached its goal.
    pub const SOLVED: i32 = 0;
    /// Something failed (the message says what).
    pub const FAILED: i32 = 1;
    /// Bad arguments or configuration; nothing was started.
    pub const USAGE: i32 = 2;
    /// The run stopped on a budget without reaching its goal.
    pub const NOT_SOLVED: i32 = 3;
    /// Stopped by Ctrl-C or SIGTERM.
    pub const INTERRUPTED: i32 = 130;
}

#[derive(Debug, Parser)]
#[command(
    name = "launch",
    version,
    about = "Train a PPO policy with one learner and N actor processes over iceoryx2 shared memory.",
    long_about = "Train a PPO policy with one learner and N actor processes over iceoryx2 shared memory.\n\n\
        With no flags it trains CartPole-v1 with the `fast` preset and 2 actors until solved \
        (greedy mean >= 475 over 100 fresh episodes), writing metrics, checkpoints and \
        summary.json into runs/<run>/. Exit code: 0 solved, 3 stopped on a budget unsolved, \
        130 interrupted, 2 bad arguments, 1 failure."
)]
pub struct LaunchArgs {
    /// Number of actor processes
    #[arg(long, default_value_t = 2)]
    pub actors: u32,
    /// Run name: isolates this run's shared memory from every other run (1-24 of A-Z a-z 0-9 _ -; default: a fresh name)
    #[arg(long)]
    pub run: Option<String>,
    /// Run directory for metrics, configuration, checkpoints and summary.json (default: runs/<run>)
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Starting point of every hyperparameter: fast (default) or seed (the tutorial's algorithm, in one process)
    #[arg(long, default_value = "fast")]
    pub preset: Preset,
    /// TOML file of hyperparameters laid over the preset (flags override it)
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint (its config.toml is the base; flags override it)
    #[arg(long, conflicts_with_all = ["run_dir", "config"])]
    pub resume: Option<PathBuf>,
    /// Restarts of the learner (from its last checkpoint) before launch gives up on the run
    #[arg(long, default_value_t = 3)]
    pub max_learner_restarts: u32,
    /// Restarts of one actor before launch gives up on the run
    #[arg(long, default_value_t = 5)]
    pub max_actor_restarts: u32,
    /// Start each actor with this program instead of proxima's actor; it gets the actor's
    /// flags (--run, --actor-id, --quiet). For example python/.venv/bin/proxima-actor, the
    /// Python actor that steps Gymnasium's own environments (made by scripts/python-actor-env)
    #[arg(long, value_name = "PROGRAM")]
    pub actor_program: Option<PathBuf>,
    /// The Python that steps an environment proxima does not have itself (an --env-id such as
    /// InvertedPendulum-v5, a registered id, `module:Id`, or the entry point `module:Class`
    /// of your own gymnasium.Env): launch then describes it with this Python, starts Python
    /// actors (`PYTHON -m proxima_actor`) and a Python evaluator for the learner's greedy
    /// evaluations. It needs proxima_actor installed (scripts/python-actor-env makes the default)
    #[arg(long, value_name = "PYTHON", default_value = python_env::DEFAULT_PYTHON)]
    pub python: PathBuf,
    /// With a Python environment: a time limit for one that has none (greedy evaluations must end)
    #[arg(long, value_name = "N")]
    pub max_episode_steps: Option<u32>,
    /// Print only the final lines
    #[arg(long)]
    pub quiet: bool,
    /// Several machines, learner's host: Zenoh endpoint(s) the other hosts join (tcp/HOST:PORT or tls/HOST:PORT); needs --run and --remote-actors
    #[arg(long, num_args = 1.., conflicts_with = "join")]
    pub listen: Vec<String>,
    /// With --listen: actors the other hosts bring (the learner expects --actors + --remote-actors)
    #[arg(long, default_value_t = 0)]
    pub remote_actors: u32,
    /// Several machines, other host: join the learner's host at this endpoint with a bridge and --actors actors (no learner); needs --run; ends when the run ends
    #[arg(long, num_args = 1..)]
    pub join: Vec<String>,
    /// With --join: first actor id of this host (default: the learner's host hands out the next free ids)
    #[arg(long)]
    pub actor_id_base: Option<u32>,
    /// With --listen/--join: this host's name among the run's hosts (default: the machine's host name)
    #[arg(long)]
    pub host: Option<String>,
    /// With tls/ endpoints: the root CA certificate (PEM) that signed the other side's certificate
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
    /// With tls/ endpoints: this side's certificate (PEM; the learner's host always, a joining host with --mtls)
    #[arg(long)]
    pub tls_cert: Option<PathBuf>,
    /// With tls/ endpoints: this side's private key (PEM)
    #[arg(long)]
    pub tls_key: Option<PathBuf>,
    /// With tls/ endpoints: mutual TLS (the learner's host admits only certificates signed by --tls-ca)
    #[arg(long)]
    pub mtls: bool,
    /// Restarts of the bridge before launch gives up on the run
    #[arg(long, default_value_t = 20)]
    pub max_bridge_restarts: u32,
    /// With --listen: stop the run (cleanly, checkpoint kept) after this many seconds without an update, counted from the first update, e.g. when every other host is gone (0: never)
    #[arg(long, default_value_t = 120.0)]
    pub stall_timeout: f64,
    /// With --join: give up after this many seconds without the learner's host
    #[arg(long, default_value_t = 60.0)]
    pub learner_timeout: f64,
    /// The learner's threads per gradient step (its --update-threads): 2 runs the critic's half beside the actor's (same numbers); auto (the learner's default) does so except while the background evaluator plays; 1 keeps one
    #[arg(long, value_name = "1|2|auto", value_parser = ["1", "2", "auto"])]
    pub update_threads: Option<String>,
    /// With --listen/--join: the bridge propagates every N ms instead of waking on events
    #[arg(long, hide = true)]
    pub bridge_poll_ms: Option<u64>,
    #[command(flatten)]
    pub hyperparameters: PpoOverrides,
}

/// A fresh run name: `run-<unix seconds>-<pid>`.
pub fn fresh_run_name() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!("run-{secs}-{}", std::process::id())
}

/// How launch starts a role (`learner`, `actor`): the binary of that name next to launch's
/// own (the default), or one program that serves every role, given the role as its first
/// argument (a program that registers its own environment, see `proxima-app`).
#[derive(Clone, Debug)]
pub struct RoleBinary {
    pub program: PathBuf,
    /// Arguments before the role's flags (the role's name, or `-m proxima_actor`).
    pub first_args: Vec<String>,
}

impl RoleBinary {
    /// A command that starts the role; its arguments follow.
    pub fn command(&self) -> Command {
        let mut c = Command::new(&self.program);
        c.args(&self.first_args);
        c
    }
}

static MULTI_CALL: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

/// Makes launch start every role as `program ROLE ...` instead of the sibling binaries (for
/// a program that registered its own environment and serves all roles). Call it before
/// [`run`]; later calls are ignored.
pub fn serve_roles_from(program: PathBuf) {
    let _ = MULTI_CALL.set(program);
}

/// The role `name`: this program's own role when [`serve_roles_from`] was called, else the
/// binary next to launch.
fn role_binary(name: &str) -> Result<RoleBinary> {
    if let Some(program) = MULTI_CALL.get() {
        return Ok(RoleBinary {
            program: program.clone(),
            first_args: vec![name.to_string()],
        });
    }
    Ok(RoleBinary {
        program: sibling_binary(name)?,
        first_args: Vec::new(),
    })
}

/// The actors' program: `--actor-program` when given (it must exist), else the actor role.
fn actor_binary(args: &LaunchArgs) -> Result<RoleBinary> {
    match &args.actor_program {
        Some(program) => {
            if !program.is_file() {
                bail!(
                    "--actor-program {}: no such program (for the Python actor run scripts/python-actor-env first)",
                    program.display()
                );
            }
            Ok(RoleBinary {
                program: program.clone(),
                first_args: Vec::new(),
            })
        }
        None => role_binary("actor"),
    }
}

fn sibling_binary(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find launch's own executable")?;
    let path = exe
        .parent()
        .map(|d| d.join(name))
        .unwrap_or_else(|| PathBuf::from(name));
    if !path.exists() {
        bail!("{} not found next to launch; build all binaries (cargo build --release --workspace --bins)", path.display());
    }
    Ok(path)
}

/// A child that dies with launch: if launch is killed, the kernel sends it SIGTERM.
fn spawn(mut cmd: Command) -> Result<Child> {
    // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    cmd.spawn()
        .with_context(|| format!("cannot start {:?}", cmd.get_program()))
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill on a pid we own and have not reaped yet.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown status".into(),
    }
}

struct ActorSlot {
    id: u32,
    /// The evaluator process of a Python environment (not an actor).
    evaluator: bool,
    child: Option<Child>,
    /// The child's stderr, passed on, its last line kept for launch's message.
    stderr: python_env::LastLine,
    restarts: u32,
    restart_at: Option<Instant>,
}

impl ActorSlot {
    fn name(&self) -> String {
        if self.evaluator {
            "the evaluator".into()
        } else {
            format!("actor {}", self.id)
        }
    }

    /// How it ended: the status, and when it exited with an error the last line it wrote
    /// to stderr (its error message; a Python actor's is the traceback's last line). Killed
    /// by a signal, its last line says nothing about why.
    fn ending(&self, status: ExitStatus) -> String {
        if status.code().is_none_or(|c| c == 0) {
            return describe(status);
        }
        let last = self.stderr.last(Duration::from_millis(500));
        if last.is_empty() {
            describe(status)
        } else {
            format!("{}: {last}", describe(status))
        }
    }
}

/// Starts `cmd` with its stderr passed on through launch, its last line kept.
fn spawn_followed(mut cmd: Command) -> Result<(Child, python_env::LastLine)> {
    cmd.stderr(std::process::Stdio::piped());
    let mut child = spawn(cmd)?;
    let last = child
        .stderr
        .take()
        .map(python_env::LastLine::follow)
        .unwrap_or_default();
    Ok((child, last))
}

/// Runs `launch` with `args`; returns the exit code.
pub fn run(args: LaunchArgs) -> i32 {
    match run_inner(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("launch: error: {e:#}");
            exit_code::FAILED
        }
    }
}

fn run_inner(args: LaunchArgs) -> Result<i32> {
    if !args.join.is_empty() {
        return join::run_join(&args);
    }
    let listening = !args.listen.is_empty();
    if listening && (args.run.is_none() || args.remote_actors == 0) {
        eprintln!("launch: error: --listen needs --run NAME (the other hosts join it by name) and --remote-actors N (N > 0: the actors they bring)");
        return Ok(exit_code::USAGE);
    }
    // Everything that can be wrong with the arguments is found before any file or process exists.
    let resume_config = args
        .resume
        .as_ref()
        .map(|d| d.join(proxima_config::files::CONFIG_FILE));
    let file = resume_config.as_deref().or(args.config.as_deref());
    // An environment proxima does not have is Python's: described by Python, stepped by
    // Python actors, evaluated by the Python evaluator.
    let env_id = match proxima_config::requested_env_id(args.preset, file, &args.hyperparameters) {
        Ok(id) => id,
        Err(e) => {
            eprintln!("launch: error: {e}");
            return Ok(exit_code::USAGE);
        }
    };
    let python_env = if proxima_envs::is_known(&env_id) {
        None
    } else {
        let described = python_env::python_for(Some(&args.python), &env_id).and_then(|python| {
            python_env::describe_env(&python, &env_id, args.max_episode_steps)
                .map(|(d, text)| (python, d, text))
        });
        match described {
            Ok(p) => Some(p),
            Err(e) => {
                eprintln!("launch: error: {e}");
                return Ok(exit_code::USAGE);
            }
        }
    };
    let cfg = match proxima_config::effective_config_for(
        args.preset,
        file,
        &args.hyperparameters,
        python_env.as_ref().map(|(_, d, _)| d),
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("launch: error: {e:#}");
            return Ok(exit_code::USAGE);
        }
    };
    let total_actors = args.actors + if listening { args.remote_actors } else { 0 };
    if (args.actors == 0 && !listening) || total_actors > proxima_protocol::MAX_ACTORS {
        eprintln!(
            "launch: error: --actors must be in 1..={} (with --listen: 0 or more, plus --remote-actors, at most {} in all), got {}",
            proxima_protocol::MAX_ACTORS,
            proxima_protocol::MAX_ACTORS,
            total_actors
        );
        return Ok(exit_code::USAGE);
    }
    let run = args.run.clone().unwrap_or_else(fresh_run_name);
    if let Err(e) = proxima_protocol::validate_run_name(&run) {
        eprintln!("launch: error: {e}");
        return Ok(exit_code::USAGE);
    }
    let run_dir = args
        .resume
        .clone()
        .or_else(|| args.run_dir.clone())
        .unwrap_or_else(|| PathBuf::from("runs").join(&run));
    let checkpoint_state = run_dir
        .join(proxima_config::files::CHECKPOINT_DIR)
        .join(proxima_config::files::STATE_FILE);
    if let Some(dir) = &args.resume {
        if !checkpoint_state.exists() {
            eprintln!(
                "launch: error: {} has no checkpoint to resume from (no checkpoint/state.json)",
                dir.display()
            );
            return Ok(exit_code::USAGE);
        }
    } else if run_dir.join(proxima_config::files::SUMMARY_FILE).exists()
        || checkpoint_state.exists()
    {
        eprintln!(
            "launch: error: {} already holds a run; continue it with --resume {} or choose another --run-dir",
            run_dir.display(),
            run_dir.display()
        );
        return Ok(exit_code::USAGE);
    }
    let learner_bin = role_binary("learner")?;
    let actor_bin = match (&python_env, &args.actor_program) {
        (Some((python, _, _)), None) => RoleBinary {
            program: python.clone(),
            first_args: vec!["-m".into(), "proxima_actor".into()],
        },
        _ => actor_binary(&args)?,
    };
    let bridge_bin = if listening {
        Some(sibling_binary("bridge")?)
    } else {
        None
    };
    if cfg.device != "cpu" {
        // Only libtorch can tell whether a GPU device works; ask the learner binary before
        // anything is started, so a device that cannot work is a bad argument, not a crash
        // restarted over and over.
        let check = learner_bin
            .command()
            .args([
                "--run",
                "device-check",
                "--check-device",
                "--device",
                &cfg.device,
            ])
            .stdout(std::process::Stdio::null())
            .output()
            .with_context(|| format!("cannot run {}", learner_bin.program.display()))?;
        if !check.status.success() {
            let why = String::from_utf8_lossy(&check.stderr);
            let why = why.trim().trim_start_matches("learner: error: ");
            eprintln!("launch: error: {why}");
            return Ok(exit_code::USAGE);
        }
    }

    shutdown::install();
    proxima_protocol::claim_run(&run).with_context(|| format!("cannot start run '{run}'"))?;
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create run directory {}", run_dir.display()))?;
    let config_path = run_dir.join(proxima_config::files::CONFIG_FILE);
    proxima_policy::checkpoint::atomic_write(&config_path, cfg.to_toml().as_bytes())
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    let env_description = run_dir.join("env.json");
    if let Some((_, _, text)) = &python_env {
        proxima_policy::checkpoint::atomic_write(
            &env_description,
            (text.clone() + "\n").as_bytes(),
        )
        .with_context(|| format!("cannot write {}", env_description.display()))?;
    }
    let in_process = cfg.advantage == AdvantageKind::EpisodeReturns;
    if !args.quiet {
        let what = if args.resume.is_some() {
            "resuming run"
        } else {
            "run"
        };
        if in_process {
            println!("launch: {what} '{run}' in {} (the tutorial's one-episode updates run inside the learner; no actors)", run_dir.display());
        } else {
            let mode = if cfg.synchronous {
                "synchronous"
            } else {
                "asynchronous"
            };
            println!(
                "launch: {what} '{run}' in {}, {} actors, {mode} mode",
                run_dir.display(),
                args.actors
            );
            if let Some((python, d, _)) = &python_env {
                println!(
                    "launch: {} is a Python environment: Python actors and a Python evaluator ({})",
                    d.env_id,
                    python.display()
                );
            }
        }
    }

    let learner_cmd = |resume: bool| {
        let mut c = learner_bin.command();
        c.arg("--run")
            .arg(&run)
            .arg("--run-dir")
            .arg(&run_dir)
            .arg("--actors")
            .arg(total_actors.to_string());
        c.arg("--config").arg(&config_path);
        if python_env.is_some() {
            c.arg("--env-description").arg(&env_description);
        }
        if in_process {
            c.arg("--in-process");
        }
        if args.quiet {
            c.arg("--quiet");
        }
        if resume {
            c.arg("--resume");
        }
        if let Some(n) = &args.update_threads {
            c.arg("--update-threads").arg(n);
        }
        c
    };
    let actor_cmd = |id: u32, evaluator: bool| {
        let mut c = if evaluator {
            let python = &python_env
                .as_ref()
                .expect("only Python environments have one")
                .0;
            let mut c = Command::new(python);
            c.args(["-m", "proxima_actor", "--evaluator"]);
            c
        } else {
            actor_bin.command()
        };
        c.arg("--run")
            .arg(&run)
            .arg("--actor-id")
            .arg(id.to_string());
        if args.quiet {
            c.arg("--quiet");
        }
        if let (Some(_), Some(n)) = (&python_env, args.max_episode_steps) {
            c.arg("--max-episode-steps").arg(n.to_string());
        }
        c
    };
    let mut learner = Some(spawn(learner_cmd(args.resume.is_some()))?);
    let mut learner_restarts = 0u32;
    let mut learner_restart_at: Option<Instant> = None;
    let mut actors: Vec<ActorSlot> = Vec::new();
    if !in_process {
        let evaluators = u32::from(python_env.is_some());
        for (id, evaluator) in (0..args.actors)
            .map(|id| (id, false))
            .chain((0..evaluators).map(|id| (id, true)))
        {
            let (child, stderr) = spawn_followed(actor_cmd(id, evaluator))?;
            actors.push(ActorSlot {
                id,
                evaluator,
                child: Some(child),
                stderr,
                restarts: 0,
                restart_at: None,
            });
        }
    }

    let hosts_file = run_dir.join("hosts.json");
    let mut bridge = match &bridge_bin {
        Some(bin) if !in_process => {
            let mut b: Vec<std::ffi::OsString> = vec!["--run".into(), run.clone().into()];
            b.push("--listen".into());
            b.extend(args.listen.iter().map(std::ffi::OsString::from));
            b.extend([
                std::ffi::OsString::from("--local-actors"),
                args.actors.to_string().into(),
                "--remote-actors".into(),
                args.remote_actors.to_string().into(),
                "--stats".into(),
                hosts_file.clone().into(),
                "--report-secs".into(),
                "10".into(),
            ]);
            join::common_bridge_args(&args, &mut b);
            if !args.quiet {
                println!(
                    "launch: other hosts join with: launch --join {} --run {run} --actors N ({} actors expected from them)",
                    args.listen.join(" "),
                    args.remote_actors
                );
            }
            Some(bridge::BridgeChild::start(
                bin.clone(),
                b,
                args.max_bridge_restarts,
                args.quiet,
            )?)
        }
        _ => None,
    };
    let metrics_file = run_dir.join(proxima_config::files::METRICS_FILE);
    let mut progress = (0u64, Instant::now());
    let mut progress_changes = 0u32;
    let mut stalled = false;

    let mut learner_status: Option<ExitStatus> = None;
    let mut forwarded_at: Option<Instant> = None;
    let mut learner_done_at: Option<Instant> = None;
    let mut gave_up = false;
    loop {
        let now = Instant::now();
        // Ctrl-C / SIGTERM: forward once; a second one (or 1.8 s without exiting) forces.
        if shutdown::requested() && forwarded_at.is_none() {
            forwarded_at = Some(now);
            learner_restart_at = None;
            for c in learner
                .iter()
                .chain(actors.iter().filter_map(|a| a.child.as_ref()))
            {
                signal(c, libc::SIGTERM);
            }
        }
        let force = shutdown::count() >= 2
            || forwarded_at.is_some_and(|t| now.duration_since(t) > Duration::from_millis(1800))
            || learner_done_at.is_some_and(|t| now.duration_since(t) > Duration::from_secs(3));
        if force {
            for c in learner
                .iter()
                .chain(actors.iter().filter_map(|a| a.child.as_ref()))
            {
                signal(c, libc::SIGKILL);
            }
        }
        if let Some(l) = &mut learner {
            if let Some(status) = l.try_wait().context("waiting for the learner")? {
                learner = None;
                // A learner that died (not one that finished or was stopped) is restarted
                // from its last checkpoint; the actors keep running and follow it.
                let crashed = status.code().is_none_or(|c| c == exit_code::FAILED);
                if crashed
                    && forwarded_at.is_none()
                    && !gave_up
                    && learner_restarts < args.max_learner_restarts
                {
                    learner_restarts += 1;
                    let backoff = Duration::from_millis(200u64 << learner_restarts.min(5));
                    eprintln!("launch: the learner ended ({}); restarting it from its last checkpoint in {backoff:?}", describe(status));
                    learner_restart_at = Some(now + backoff);
                } else {
                    if crashed && forwarded_at.is_none() && !gave_up {
                        eprintln!(
                            "launch: the learner failed {} times (last: {}); giving up on the run",
                            learner_restarts + 1,
                            describe(status)
                        );
                    }
                    learner_status = Some(status);
                    learner_done_at = Some(now);
                }
            }
        } else if let Some(at) = learner_restart_at {
            if now >= at {
                learner_restart_at = None;
                learner = Some(spawn(learner_cmd(checkpoint_state.exists()))?);
            }
        }
        let learner_alive = learner.is_some() || learner_restart_at.is_some();
        for slot in actors.iter_mut() {
            if let Some(c) = &mut slot.child {
                if let Some(status) = c.try_wait().context("waiting for an actor")? {
                    slot.child = None;
                    let stopping = !learner_alive || forwarded_at.is_some() || gave_up;
                    if !status.success() && !stopping {
                        if slot.restarts >= args.max_actor_restarts {
                            eprintln!(
                                "launch: {} failed {} times (last: {}); giving up on the run",
                                slot.name(),
                                slot.restarts + 1,
                                slot.ending(status)
                            );
                            gave_up = true;
                            if let Some(l) = &learner {
                                signal(l, libc::SIGTERM);
                            }
                            learner_restart_at = None;
                        } else {
                            let backoff = Duration::from_millis(100u64 << slot.restarts.min(6));
                            eprintln!(
                                "launch: {} ended ({}); restarting it in {backoff:?}",
                                slot.name(),
                                slot.ending(status)
                            );
                            slot.restarts += 1;
                            slot.restart_at = Some(now + backoff);
                        }
                    }
                }
            } else if let Some(at) = slot.restart_at {
                if now >= at && learner_alive && forwarded_at.is_none() && !gave_up {
                    let (child, stderr) = spawn_followed(actor_cmd(slot.id, slot.evaluator))?;
                    slot.child = Some(child);
                    slot.stderr = stderr;
                    slot.restart_at = None;
                } else if !learner_alive || forwarded_at.is_some() || gave_up {
                    slot.restart_at = None;
                }
            }
        }
        if let Some(b) = &mut bridge {
            // The bridge carries the learner's stop to the other hosts: it is stopped only
            // once the learner has ended (and then lingers until they have left, at most 3 s).
            if !learner_alive {
                b.stop();
                if b.stop_sent()
                    .is_some_and(|t| now.duration_since(t) > Duration::from_secs(5))
                {
                    b.kill();
                }
            }
            match b.poll(now)? {
                bridge::BridgeEvent::GaveUp(why) if !gave_up => {
                    eprintln!("launch: {why}; giving up on the run");
                    gave_up = true;
                    if let Some(l) = &learner {
                        signal(l, libc::SIGTERM);
                    }
                    learner_restart_at = None;
                }
                // Ended on its own while the learner runs: after the learner's stop (exit 0)
                // that is no error.
                bridge::BridgeEvent::Ended(code)
                    if learner_alive && !gave_up && code != bridge::bridge_exit::STOPPED =>
                {
                    eprintln!("launch: the bridge ended with exit code {code}");
                }
                _ => {}
            }
            // A run whose updates stopped (every other host gone, nobody rejoining) ends
            // cleanly on the deadline instead of waiting for ever. Counted from the first
            // update (the file's second change; the first is its header): before it, the
            // other hosts may still be starting.
            let len = std::fs::metadata(&metrics_file)
                .map(|m| m.len())
                .unwrap_or(0);
            if len != progress.0 || learner.is_none() {
                progress_changes += u32::from(len != progress.0);
                progress = (len, now);
            }
            if args.stall_timeout > 0.0
                && progress_changes >= 2
                && !stalled
                && forwarded_at.is_none()
                && now.duration_since(progress.1).as_secs_f64() > args.stall_timeout
            {
                stalled = true;
                eprintln!(
                    "launch: no update for {:.0} s (the other hosts are gone or never came); stopping the run (its checkpoint is kept: continue it with --resume {})",
                    args.stall_timeout,
                    run_dir.display()
                );
                learner_restart_at = None;
                for c in learner
                    .iter()
                    .chain(actors.iter().filter_map(|a| a.child.as_ref()))
                {
                    signal(c, libc::SIGTERM);
                }
                forwarded_at = Some(now);
            }
        }
        if learner.is_none()
            && learner_restart_at.is_none()
            && actors
                .iter()
                .all(|a| a.child.is_none() && a.restart_at.is_none())
            && bridge.as_ref().is_none_or(|b| !b.is_active())
        {
            break;
        }
        child_wait::until_one_exits(
            learner
                .iter()
                .chain(actors.iter().filter_map(|a| a.child.as_ref())),
            Duration::from_millis(5),
        );
    }
    if bridge.is_some() {
        merge_hosts_into_summary(&run_dir, &hosts_file, args.quiet);
    }
    // Every process launch started has been reaped: nothing of the run may stay in shared
    // memory, unless a process launch did not start still takes part in it (it removes the
    // files when it leaves). The last to leave removes them, whoever it is.
    proxima_protocol::leave_run(&run)
        .with_context(|| format!("removing the shared-memory files of run '{run}'"))?;
    let code = match learner_status.and_then(|s| s.code()) {
        _ if gave_up || stalled => exit_code::FAILED,
        Some(c) => c,
        None if forwarded_at.is_some() => exit_code::INTERRUPTED,
        None => {
            eprintln!(
                "launch: the learner ended by {}",
                learner_status.map(describe).unwrap_or_default()
            );
            exit_code::FAILED
        }
    };
    if !args.quiet {
        println!("launch: results in {}", run_dir.display());
    }
    Ok(code)
}

/// Adds the bridge's per-host counts (`hosts.json`, written as it ends) to `summary.json` as
/// `hosts`: one entry per host with its actor ids, how many of its actors delivered rollouts,
/// and how many rollouts it delivered; prints them in one line. Best effort: a run without
/// either file is left as it is.
fn merge_hosts_into_summary(run_dir: &std::path::Path, hosts_file: &std::path::Path, quiet: bool) {
    let summary_path = run_dir.join(proxima_config::files::SUMMARY_FILE);
    let (Ok(hosts), Ok(summary)) = (
        std::fs::read_to_string(hosts_file),
        std::fs::read_to_string(&summary_path),
    ) else {
        return;
    };
    let (Ok(hosts), Ok(mut summary)) = (
        serde_json::from_str::<serde_json::Value>(&hosts),
        serde_json::from_str::<serde_json::Value>(&summary),
    ) else {
        return;
    };
    if let (Some(obj), Some(rows)) = (summary.as_object_mut(), hosts.get("hosts")) {
        if let (Some(list), false) = (rows.as_array(), quiet) {
            let line: Vec<String> = list
                .iter()
                .map(|h| {
                    format!(
                        "'{}' {}/{} actors (ids {}), {} rollouts",
                        h["host"].as_str().unwrap_or("?"),
                        h["actors_contributed"],
                        h["actors"],
                        h["actor_ids"].as_str().unwrap_or("?"),
                        h["rollouts"]
                    )
                })
                .collect();
            println!("launch: contributions by host: {}", line.join("; "));
        }
        obj.insert("hosts".into(), rows.clone());
        if let Ok(text) = serde_json::to_string_pretty(&summary) {
            let _ =
                proxima_policy::checkpoint::atomic_write(&summary_path, (text + "\n").as_bytes());
        }
    }
}
