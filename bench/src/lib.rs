//! `proxima-bench`: proxima's benchmarks in one command, printing one table and writing it
//! as JSON (`./run bench`, README "Performance").
//!
//! # Layout
//! - [`cli`]: [`cli::Cli`], the flags (`--only`, `--seeds`, `--out`, ...) and the hidden
//!   subcommands ([`cli::Worker`]) the benchmark starts itself with.
//! - [`time_to_solved`]: the real `launch --actors N` over seeds: command seconds, learner
//!   seconds, env steps, updates, solve rate.
//! - [`actor`]: env steps/s of `Collector::collect` for several E, in-process and in 2 OS
//!   processes at once.
//! - [`learner`]: samples/s through `PpoUpdater::update` per minibatch size, beside
//!   [`reference`].
//! - [`floor`]: the FLOP floor of a gradient step (its matmuls alone, bare libtorch calls)
//!   against the learner's samples/s per minibatch size, and a profile of one step.
//! - [`reference`]: [`reference::ReferencePpo`], the same PPO update written with tch's
//!   `nn::Linear`, `nn::Adam` and `clip_grad_norm` (what the learner benchmark compares to).
//! - [`transport`]: rollout publish-to-receive latency and bandwidth, weights broadcast
//!   latency to N subscribers, over the run's real iceoryx2 services.
//! - [`tunnel`]: the same through the bridge (iceoryx2's Zenoh tunnel) between two iceoryx2
//!   domains standing for two hosts, the bridge's pacing (idle CPU, latency), and time to
//!   solved with 2 remote actors against 2 local ones.
//! - [`peers`]: `--peers`, the Python references run through `scripts/peers` over the same
//!   seeds, and their ratios to proxima's time to solved.
//! - [`suite`]: the classic-control suite (`--only suite`): `launch --actors 2 --env-id X`
//!   per task over seeds, and with `--peers`/`--suite-peers` Stable-Baselines3 with
//!   rl-zoo's settings beside it, to the same threshold; the ratios.
//! - [`sustained`]: `launch --actors 2` on a step budget it cannot end before: env steps/s
//!   over the run and where the learner's and the actors' time goes (`--only sustained`).
//! - [`report`]: [`report::Row`] and [`report::Report`], the one table as text and JSON.
//! - [`machine`]: [`machine::Machine`], the machine line (nproc, CPU model, memory, kernel).
//! - [`stats`]: median, percentiles, and CLOCK_MONOTONIC shared by all benchmark processes.
//!
//! Benchmarks never run under `cargo test`; `tests/smoke.rs` runs the binary once with
//! `--quick` sizes to check that every section works.

pub mod actor;
pub mod cli;
pub mod floor;
pub mod learner;
pub mod machine;
pub mod peers;
pub mod reference;
pub mod report;
pub mod stats;
pub mod suite;
pub mod sustained;
pub mod time_to_solved;
pub mod transport;
pub mod tunnel;

use anyhow::{Context, Result};
use cli::{Cli, Section, Worker};
use report::Report;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find proxima-bench's own executable")?;
    Ok(exe
        .parent()
        .map(|d| d.join(name))
        .unwrap_or_else(|| PathBuf::from(name)))
}

/// Runs a hidden worker subcommand.
fn run_worker(w: Worker) -> Result<()> {
    match w {
        Worker::ActorWorker {
            acting,
            envs,
            steps,
            repeats,
            seconds,
            seed,
            start_at_ns,
        } => actor::worker_main(acting, envs, steps, repeats, seconds, seed, start_at_ns),
        Worker::RolloutPub {
            run,
            steps,
            envs,
            count,
            interval_us,
            send_timeout_ms,
        } => transport::rollout_pub_main(&run, steps, envs, count, interval_us, send_timeout_ms),
        Worker::WeightsSub { run, index, params } => {
            transport::weights_sub_main(&run, index, params)
        }
    }
}

/// The whole benchmark (or a worker): what `main` calls.
pub fn run(cli: Cli) -> Result<()> {
    tch::set_num_threads(cli.torch_threads.max(1));
    if let Some(w) = cli.worker {
        return run_worker(w);
    }
    let started = Instant::now();
    let started_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let sections = cli.sections();
    let machine = machine::Machine::detect(cli.torch_threads.max(1));
    let progress = |m: &str| eprintln!("proxima-bench: {m}");
    progress(&machine.line());
    let self_exe = std::env::current_exe().context("cannot find proxima-bench's own executable")?;
    let (repeats, seconds) = if cli.quick {
        (cli.repeats.min(2), cli.seconds.min(0.05))
    } else {
        (cli.repeats.max(1), cli.seconds)
    };
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    for section in sections {
        match section {
            Section::Time => {
                let launch = match &cli.launch {
                    Some(p) => p.clone(),
                    None => sibling("launch")?,
                };
                let opts = time_to_solved::TimeOptions {
                    launch: launch.clone(),
                    seeds: if cli.quick {
                        cli.seeds.min(1)
                    } else {
                        cli.seeds
                    },
                    actor_counts: vec![2, 1],
                    // Quick: a short budget, so the check takes seconds whatever the seed does.
                    extra_args: if cli.quick {
                        vec!["--max-updates".into(), "3".into()]
                    } else {
                        Vec::new()
                    },
                    work_dir: std::env::temp_dir()
                        .join(format!("proxima-bench-{}", std::process::id())),
                    run_timeout: Duration::from_secs(600),
                };
                let (r, _) = time_to_solved::run(&opts, &progress)?;
                rows.extend(r);
                for name in ["launch", "learner", "actor"] {
                    let binary = launch.with_file_name(name);
                    if binary.is_file() {
                        let starts =
                            time_to_solved::process_start_seconds(&binary, repeats.max(3))?;
                        rows.push(report::Row::from_samples(
                            "time",
                            format!("{name} --version"),
                            "process start to exit",
                            "s",
                            starts,
                        ));
                    }
                }
                notes.push(format!(
                    "time: `launch --actors A --quiet --seed S --run-dir <tmp>` for S = 1..{}, actor counts alternating; \
                     command wall time = spawn to exit; learner wall_seconds (learner's clock, from its start: waiting for actors, \
                     training, evaluations, to the end), env steps, updates from summary.json; first update done = first \
                     metrics.csv row on the learner's clock; outside learner clock = command − wall_seconds (process \
                     starts before it, shutdown after it); `X --version` = bare process start of each binary.",
                    opts.seeds
                ));
            }
            Section::Actor => {
                let opts = actor::ActorBenchOptions {
                    envs: if cli.quick {
                        vec![1, 8]
                    } else {
                        vec![1, 8, 32, 128, 512]
                    },
                    num_steps: 64,
                    repeats,
                    seconds,
                    processes: 2,
                    self_exe: self_exe.clone(),
                    torch_threads: cli.torch_threads.max(1),
                };
                rows.extend(actor::run(&opts, &progress)?);
                notes.push(format!(
                    "actor: Collector::collect of T = 64 steps × E envs into an OwnedRollout (fast preset network evaluated by \
                     HostPolicy as in the actor process, or by the learner's libtorch Policy; batched inference, sampling), \
                     {repeats} repeats of ≥ {seconds} s; 2 processes: this binary twice at once (HostPolicy), per-repeat \
                     rates summed."
                ));
            }
            Section::Learner => {
                let opts = learner::LearnerBenchOptions {
                    minibatches: if cli.quick {
                        vec![256, 1024]
                    } else {
                        vec![64, 128, 256, 512, 1024]
                    },
                    samples: if cli.quick { 1024 } else { 4096 },
                    epochs: 4,
                    repeats,
                    seconds,
                };
                rows.extend(learner::run(&opts, &progress)?);
                notes.push(format!(
                    "learner: PpoUpdater::update on a synthetic batch of {} samples, {} epochs, fast preset; samples/s = \
                     epochs × samples / s; unfused = the same updater with PpoUpdater::without_fusion (the closed form as one \
                     libtorch call per operation, the libtorch Adam: the learner before the fused step); reference = the same \
                     update with tch nn::Linear + nn::Adam + clip_grad_norm (bench/src/reference.rs), rotating order, ratio = median of per-repeat ratios.",
                    opts.samples, opts.epochs
                ));
            }
            Section::Floor => {
                let opts = floor::FloorOptions {
                    minibatches: if cli.quick {
                        vec![128]
                    } else {
                        vec![64, 128, 256, 512, 1024, 2048, 4096]
                    },
                    samples: if cli.quick { 256 } else { 4096 },
                    epochs: 4,
                    repeats,
                    seconds,
                };
                rows.extend(floor::run(&opts, &progress)?);
                notes.push(format!(
                    "floor: the fast preset's matmuls of one gradient step (per linear layer x·Wᵀ, dyᵀ·x and, past the first \
                     layer, dy·W: 16 calls) as bare libtorch mm_out into buffers made beforehand, {} libtorch thread(s); \
                     floor samples/s = minibatch / seconds per floor step; learner = PpoUpdater::update on {} samples, {} \
                     epochs (as the learner section); the two alternate repeat by repeat, ratio = median of per-repeat \
                     ratios; profile rows: one minibatch through FusedStep::loss_and_grad alone and FusedStep::clip_and_adam alone \
                     (the fused step), AnalyticGrad::loss_and_grad alone and clip_grad_norm + FlatAdam::step alone (unfused).",
                    cli.torch_threads.max(1),
                    opts.samples,
                    opts.epochs
                ));
            }
            Section::Sustained => {
                let opts = sustained::SustainedOptions {
                    launch: match &cli.launch {
                        Some(p) => p.clone(),
                        None => sibling("launch")?,
                    },
                    envs: cli.sustained_envs.clone(),
                    runs: cli.sustained_runs.max(1),
                    update_threads: cli.sustained_update_threads.clone(),
                    baseline: cli.sustained_baseline.clone(),
                    max_env_steps: if cli.quick {
                        20_000
                    } else {
                        cli.sustained_steps
                    },
                    actors: 2,
                    work_dir: std::env::temp_dir()
                        .join(format!("proxima-bench-sustained-{}", std::process::id())),
                    run_timeout: Duration::from_secs(600),
                };
                rows.extend(sustained::run(&opts, &progress)?);
                notes.push(format!(
                    "sustained: `launch --actors 2 --quiet --seed S --run-dir <tmp> --env-id X --max-env-steps {} \
                     --reward-threshold 1e9 --update-threads T` (fast preset and the task's settings; the threshold \
                     cannot be reached, so the run uses its whole budget) for S = 1..{} and T in {:?}{}, taking turns; \
                     env steps/s = summary.json env_steps_run / \
                     wall_seconds (learner clock) or / command seconds; learner fractions = summary.json timings / \
                     wall_seconds (rest = waiting for rollouts or for the background evaluator, receiving, validating, \
                     logging); other learner threads = learner process CPU − its main thread's (the critic's half with 2 \
                     update threads, the background evaluator), over wall_seconds; actors \
                     on a core = (CPU of every process launch started − the learner's) / (2 × wall_seconds); policy lag = \
                     mean of metrics.csv's policy_lag.",
                    opts.max_env_steps,
                    opts.runs,
                    opts.update_threads,
                    match &opts.baseline {
                        Some(b) => format!(", and {} without --update-threads in the same turn", b.display()),
                        None => String::new(),
                    }
                ));
            }
            Section::Transport => {
                let opts = transport::TransportOptions {
                    self_exe: self_exe.clone(),
                    rollout_sizes: vec![(64, 8), (128, 64)],
                    latency_messages: if cli.quick { 60 } else { 2000 },
                    interval_us: 1000,
                    bandwidth_bytes: if cli.quick { 1 << 20 } else { 256 << 20 },
                    bandwidth_repeats: if cli.quick { 1 } else { 3 },
                    weights_subscribers: vec![1, 2, 4],
                    weights_messages: if cli.quick { 60 } else { 1000 },
                    num_params: proxima_learner::PpoConfig::fast()
                        .policy_arch(
                            transport::OBS_DIM as usize,
                            proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
                        )
                        .num_params(),
                };
                rows.extend(transport::run(&opts, &progress)?);
                notes.push(
                    "transport: separate processes over the run's iceoryx2 services; rollout: header.seq carries CLOCK_MONOTONIC ns \
                     stamped just before send(), latency = after RolloutSubscriber::receive (validated) − stamp, one rollout \
                     per ms; bandwidth = back to back (send waits for queue room); weights: version = CLOCK_MONOTONIC ns \
                     at publish, latency = after receive_newer in each subscriber process − version."
                        .to_string(),
                );
            }
            Section::Tunnel => {
                let launch = match &cli.launch {
                    Some(p) => p.clone(),
                    None => sibling("launch")?,
                };
                let opts = tunnel::TunnelOptions {
                    bridge: launch.with_file_name("bridge"),
                    launch,
                    rollout_sizes: vec![(64, 8), (128, 64)],
                    latency_messages: if cli.quick { 40 } else { 1000 },
                    interval_us: 2000,
                    throughput_rollouts: if cli.quick { 50 } else { 2000 },
                    weights_messages: if cli.quick { 40 } else { 500 },
                    num_params: proxima_learner::PpoConfig::fast()
                        .policy_arch(
                            transport::OBS_DIM as usize,
                            proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
                        )
                        .num_params(),
                    pacings: vec![None, Some(1), Some(10)],
                    idle_seconds: if cli.quick { 0.5 } else { 3.0 },
                    seeds: if cli.quick { 1 } else { cli.seeds },
                    run_timeout: Duration::from_secs(300),
                    work_dir: std::env::temp_dir()
                        .join(format!("proxima-bench-tunnel-{}", std::process::id())),
                };
                rows.extend(tunnel::run(&opts, &progress)?);
                let _ = std::fs::remove_dir_all(&opts.work_dir);
                notes.push(format!(
                    "tunnel: two iceoryx2 domains of this machine stand for two hosts (the learner's in the default domain, \
                     the other with PROXIMA_DOMAIN=tb), one real `bridge` process each, Zenoh over 127.0.0.1; this process \
                     publishes in one domain and receives in the other, so both stamps are CLOCK_MONOTONIC of one machine. \
                     rollout: header.seq = ns just before send(), latency = after the validating RolloutSubscriber::receive on \
                     the learner's side, one rollout every {} µs; back to back: at most 32 in flight (actors are paced by the learner), the send \
                     waits up to 2 s for room; weights: version = ns at publish, latency = after receive_newer on the other \
                     side, versions seen = how many the subscriber took (it keeps only the newest). pacing: both bridges' utime+stime over {:.1} s idle (% of one core each), then the \
                     T=64 E=8 latency. time to solved: `launch --actors 2 --quiet --seed S` against `launch --actors 0 \
                     --listen … --remote-actors 2` with `launch --join … --actors 2` beside it, S = 1..{}, the order \
                     alternating by seed; seconds from spawn to the learner host's exit.",
                    opts.interval_us, opts.idle_seconds, opts.seeds
                ));
            }
            Section::Peers => {
                let opts = peers::PeersOptions {
                    script: peers::default_script(),
                    systems: cli.peer_systems.clone(),
                    seeds: if cli.quick {
                        cli.seeds.min(1)
                    } else {
                        cli.seeds
                    },
                    max_steps: cli.quick.then_some(2048),
                };
                let (r, runs) = peers::run(&opts, &progress)?;
                rows.extend(r);
                let ratios = peers::ratio_rows(&rows, &runs, &opts.systems);
                rows.extend(ratios);
                notes.push(format!(
                    "peers: scripts/peers --system X --seed S for S = 1..{} (bench/peers/README.md): training seconds \
                     exclude Python's start-up and every evaluation; solved = greedy mean >= 475 over 100 fresh \
                     episodes checked every 1,024 steps; steps and seconds over the solved runs; ratio = the peer's \
                     median training seconds / proxima's median `launch --actors 2` command time (start-up and \
                     evaluation included) of this run's time section.",
                    opts.seeds
                ));
            }
            Section::Suite => {
                let with_sb3 = cli.peers || cli.suite_peers;
                let first = |s: &[u64]| {
                    if cli.quick {
                        s[..1].to_vec()
                    } else {
                        s.to_vec()
                    }
                };
                let opts = suite::SuiteOptions {
                    launch: match &cli.launch {
                        Some(p) => p.clone(),
                        None => sibling("launch")?,
                    },
                    envs: cli.suite_envs.clone(),
                    seeds: first(&cli.suite_seeds.0),
                    actors: 2,
                    // Quick: a short budget, so the check takes seconds whatever the seed does.
                    extra_args: if cli.quick {
                        vec!["--max-updates".into(), "2".into()]
                    } else {
                        Vec::new()
                    },
                    run_timeout: Duration::from_secs(600),
                    work_dir: std::env::temp_dir()
                        .join(format!("proxima-bench-suite-{}", std::process::id())),
                    peer_seeds: if with_sb3 {
                        first(&cli.suite_peer_seeds.0)
                    } else {
                        Vec::new()
                    },
                    peer_envs: cli
                        .suite_peer_envs
                        .clone()
                        .unwrap_or_else(|| cli.suite_envs.clone()),
                    script: peers::default_script(),
                    peer_max_steps: cli.quick.then_some(1024),
                };
                let (r, _) = suite::run(&opts, &progress)?;
                rows.extend(r);
                let seeds = |s: &[u64]| {
                    s.iter()
                        .map(|x| x.to_string())
                        .collect::<Vec<_>>()
                        .join(",")
                };
                let mut note = format!(
                    "suite: proxima = `launch --actors 2 --quiet --seed S --run-dir <tmp> --env-id X` (fast preset, \
                     its per-task settings and budget) for S = {}; seconds = the whole command, spawn to exit \
                     (start-up and evaluations included); steps = env_steps of the policy judged solved \
                     (summary.json). Solved, for both = proxima's rule for the task: greedy mean over 100 fresh \
                     episodes >= the task's threshold (CartPole 475, Acrobot -100, MountainCar -110, \
                     MountainCarContinuous 90, Pendulum -200, InvertedPendulum-v5 950: a Python \
                     environment, Python actors and the Python evaluator), confirmed by the mean of the preset's \
                     confirm_episodes further fresh ones (the 'solved rule' row). Steps and seconds over the \
                     solved runs; rl-zoo budget = hyperparams/ppo.yml's n_timesteps.",
                    seeds(&opts.seeds)
                );
                if opts.peer_seeds.is_empty() {
                    note.push_str(" sb3: not run (--peers or --suite-peers runs it).");
                } else {
                    note.push_str(&format!(
                        " sb3 = `scripts/peers --system sb3 --env-id X --seed S` for S = {} on {} \
                         (Stable-Baselines3 2.9.2 with rl-baselines3-zoo's hyperparams/ppo.yml, budget the zoo's \
                         n_timesteps; bench/peers/README.md), run seed by seed between proxima's: training seconds \
                         only (Python's start-up and every evaluation excluded), checked with predict(deterministic=True) \
                         at the first rollout end past each multiple of 1,024 steps (CartPole, MountainCarContinuous, InvertedPendulum) \
                         or 4,096 (the others); ratio = sb3's median training s (an unsolved run counts its whole \
                         budget's training s, so the ratio is a lower bound, \"≥\") / proxima's median command s; \
                         'first pass' = SB3's first evaluation at the threshold over 100 episodes, unconfirmed.",
                        seeds(&opts.peer_seeds),
                        opts.peer_envs.join(", "),
                    ));
                }
                notes.push(note);
            }
        }
    }
    let command = std::iter::once("proxima-bench".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    let report = Report {
        machine,
        command,
        started_unix,
        total_seconds: started.elapsed().as_secs_f64(),
        loadavg_end: machine::loadavg(),
        rows,
        notes,
    };
    print!("{}", report.to_text());
    std::fs::write(&cli.out, report.to_json())
        .with_context(|| format!("writing {}", cli.out.display()))?;
    eprintln!("proxima-bench: wrote {}", cli.out.display());
    Ok(())
}
