//! Tunnel: a run's services carried between two "hosts" by the bridge (`bridge/`, iceoryx2
//! 0.9.3's Zenoh tunnel), on one machine: the learner's host in the default iceoryx2 domain,
//! the other host in the domain `PROXIMA_DOMAIN=tb`, one real `bridge` process on each side,
//! Zenoh over 127.0.0.1. This process plays the learner in the first domain and an actor in
//! the second, so both ends read the same CLOCK_MONOTONIC.
//!
//! - **Rollout latency**: an actor-side [`RolloutPublisher`] sends a valid rollout with the
//!   CLOCK_MONOTONIC ns in its header's `seq` every `interval_us`; a thread in the learner's
//!   domain waits on [`RolloutReadyListener`] and receives with [`RolloutSubscriber`] (which
//!   validates it) and stamps the return. Path: iceoryx2 → bridge → Zenoh/TCP → bridge →
//!   iceoryx2, with both bridges' wake-ups and copies.
//! - **Rollout throughput**: the same, back to back with at most [`WINDOW`] rollouts in flight
//!   (the send also waits for queue room instead of dropping); rate over the arrivals, losses
//!   counted.
//! - **Weights latency**: the learner-side [`WeightsPublisher`] publishes the fast preset's
//!   weights, version = CLOCK_MONOTONIC ns; a thread in the other domain receives with
//!   [`WeightsSubscriber::receive_newer`]; how many versions it saw (it keeps only the newest:
//!   one it missed was overtaken, not lost).
//! - **Pacing**: the rollout latency and both bridges' idle CPU (utime + stime from
//!   `/proc/<pid>/stat` over an idle interval, in % of one core) with the default
//!   event-driven pacing and with fixed polling every 1 ms and 10 ms (`bridge --poll-ms`).
//! - **Time to solved**: `launch --actors 2` against `launch --actors 0 --listen … --remote-
//!   actors 2` + `launch --join … --actors 2` (the other domain) over the same seeds,
//!   alternating; seconds from spawn to the learner host's exit.

use crate::report::Row;
use crate::stats;
use anyhow::{bail, Context, Result};
use iceoryx2::prelude::{ipc, NodeBuilder, SignalHandlingMode};
use proxima_protocol::{
    iceoryx_config_in, Received, RolloutLayout, RolloutPublisher, RolloutReadyListener,
    RolloutSubscriber, ValidationContext, WeightsPublisher, WeightsSubscriber,
};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const SECTION: &str = "tunnel";
/// The other host's iceoryx2 domain.
const REMOTE: &str = "tb";
const LEARNER_START: u64 = 1;
const WARMUP: usize = 20;
/// Rollouts in flight at most in the back-to-back case (32 remote actors' worth at the fast
/// preset's pacing, half the learner's rollout queue).
const WINDOW: usize = 32;

/// What to measure.
#[derive(Debug, Clone)]
pub struct TunnelOptions {
    /// The `bridge` and `launch` binaries.
    pub bridge: PathBuf,
    pub launch: PathBuf,
    /// Rollout shapes (T, E), obs_dim 4.
    pub rollout_sizes: Vec<(u32, u32)>,
    /// Messages per latency case, and their spacing.
    pub latency_messages: usize,
    pub interval_us: u64,
    /// Rollouts per throughput case.
    pub throughput_rollouts: usize,
    /// Weights versions per case.
    pub weights_messages: usize,
    pub num_params: usize,
    /// Pacings compared: `None` event-driven (the default), `Some(ms)` fixed polling.
    pub pacings: Vec<Option<u64>>,
    /// Idle seconds over which the bridges' CPU is measured.
    pub idle_seconds: f64,
    /// Seeds of the time-to-solved comparison (0: skip it).
    pub seeds: u32,
    pub run_timeout: Duration,
    pub work_dir: PathBuf,
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

fn fresh_run() -> String {
    let k = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("bt-{}-{k}", std::process::id() % 1_000_000)
}

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            // SAFETY: kill(2) on our own child.
            unsafe {
                libc::kill(self.0.id() as i32, libc::SIGTERM);
            }
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(5) {
                if let Ok(Some(_)) = self.0.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Two bridges of one run, ready to carry.
struct Pair {
    run: String,
    bridges: Vec<Guard>,
}

impl Pair {
    fn start(bridge: &Path, pacing: Option<u64>) -> Result<Pair> {
        let run = fresh_run();
        proxima_protocol::claim_run(&run)?;
        let port = free_port()?;
        let ep = format!("tcp/127.0.0.1:{port}");
        let poll: Vec<String> = pacing
            .map(|ms| vec!["--poll-ms".into(), ms.to_string()])
            .unwrap_or_default();
        let listener = Command::new(bridge)
            .args(["--run", &run, "--listen", &ep, "--local-actors", "0"])
            .args(["--remote-actors", "1", "--host", "bench-l", "--quiet"])
            .args(&poll)
            .env_remove(proxima_protocol::DOMAIN_ENV)
            .stdin(Stdio::null())
            .spawn()
            .context("starting the learner host's bridge")?;
        let mut bridges = vec![Guard(listener)];
        let mut joiner = Command::new(bridge)
            .args(["--run", &run, "--join", &ep, "--actors", "1"])
            .args(["--host", "bench-r", "--quiet"])
            .args(&poll)
            .env(proxima_protocol::DOMAIN_ENV, REMOTE)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting the other host's bridge")?;
        let out = joiner.stdout.take().context("bridge stdout")?;
        bridges.push(Guard(joiner));
        let mut line = String::new();
        BufReader::new(out)
            .read_line(&mut line)
            .context("reading the joining bridge's ready line")?;
        if !line.starts_with("PROXIMA_BRIDGE_READY") {
            bail!("the joining bridge said {line:?}");
        }
        // Both tunnels have all six services; let the Zenoh declarations settle.
        std::thread::sleep(Duration::from_millis(300));
        Ok(Pair { run, bridges })
    }

    fn pids(&self) -> Vec<u32> {
        self.bridges.iter().map(|g| g.0.id()).collect()
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        self.bridges.clear();
        for d in [None, Some(REMOTE)] {
            let prefix = proxima_protocol::shm_prefix_in(&self.run, d);
            if let Ok(entries) = std::fs::read_dir("/dev/shm") {
                for e in entries.flatten() {
                    if e.file_name().to_string_lossy().starts_with(&prefix) {
                        let _ = std::fs::remove_file(e.path());
                    }
                }
            }
            let _ = std::fs::remove_dir_all(proxima_protocol::run_root_in(&self.run, d));
        }
    }
}

fn node_in(run: &str, domain: Option<&str>, name: &str) -> Result<proxima_protocol::Node> {
    let cfg = iceoryx_config_in(run, domain)?;
    NodeBuilder::new()
        .name(&name.try_into().map_err(|e| anyhow::anyhow!("{e:?}"))?)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("node in run {run}: {e:?}"))
}

/// Sends `count` rollouts from the other host's domain (every `interval_us`, or back to back
/// waiting for room) and receives them in the learner's; returns (send, receive) stamps.
fn rollouts(
    run: &str,
    layout: RolloutLayout,
    count: usize,
    interval_us: u64,
) -> Result<Vec<(u64, u64)>> {
    let run_l = run.to_string();
    let arrived = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let arrived_rx = arrived.clone();
    let receiver = std::thread::spawn(move || -> Result<Vec<(u64, u64)>> {
        let node = node_in(&run_l, None, "bench-learner")?;
        let mut sub = RolloutSubscriber::new(&node)?;
        let mut ready = RolloutReadyListener::new(&node)?;
        let ctx = ValidationContext {
            layout,
            action: proxima_protocol::ActionShape::Discrete { num_actions: 2 },
            num_actors: 1,
            current_policy_version: 0,
            learner_start_unix_ms: LEARNER_START,
            bounds: proxima_protocol::ValueBounds::unbounded(layout.obs_dim() as usize),
        };
        let mut stamps = Vec::with_capacity(count);
        let mut last = Instant::now();
        while stamps.len() < count && last.elapsed() < Duration::from_secs(5) {
            ready.wait(Duration::from_millis(50))?;
            while let Some(r) = sub.receive(&ctx)? {
                match r {
                    Received::Valid(v) => {
                        stamps.push((v.header().seq, stats::mono_ns()));
                        arrived_rx.store(stamps.len(), Ordering::Relaxed);
                        last = Instant::now();
                    }
                    Received::Rejected(why) => bail!("a rollout was rejected: {why}"),
                }
            }
        }
        Ok(stamps)
    });
    // Give the receiver's subscriber time to be seen by the learner host's tunnel.
    std::thread::sleep(Duration::from_millis(200));
    let node = node_in(run, Some(REMOTE), "bench-actor")?;
    let mut publisher = RolloutPublisher::with_send_timeout(
        &node,
        layout,
        if interval_us == 0 {
            Duration::from_millis(2000)
        } else {
            Duration::ZERO
        },
    )?;
    let template = crate::transport::valid_payload(layout);
    let mut next = stats::mono_ns();
    for sent in 0..count {
        if interval_us > 0 {
            stats::sleep_until_ns(next);
            next += interval_us * 1000;
        } else {
            // Back to back, at most WINDOW in flight: actors are paced by the learner (a few
            // rollouts per policy version each), so this is the rate training can use.
            let waited = Instant::now();
            while sent - arrived.load(Ordering::Relaxed).min(sent) >= WINDOW
                && waited.elapsed() < Duration::from_secs(1)
            {
                std::thread::sleep(Duration::from_micros(50));
            }
        }
        let mut loan = publisher.loan_full()?;
        {
            let s = loan.sections_mut();
            let src = layout.split(&template, 0).context("template")?;
            s.observations.copy_from_slice(src.observations);
            s.actions.copy_from_slice(src.actions);
            s.behavior_log_probs.copy_from_slice(src.behavior_log_probs);
            s.behavior_values.copy_from_slice(src.behavior_values);
            s.rewards.copy_from_slice(src.rewards);
            s.terminated.copy_from_slice(src.terminated);
            s.truncated.copy_from_slice(src.truncated);
            s.final_observations.copy_from_slice(src.final_observations);
        }
        let h = loan.header_mut();
        h.actor_id = 0;
        h.learner_start_unix_ms = LEARNER_START;
        h.seq = stats::mono_ns();
        loan.send()?;
    }
    let stamps = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the receiver panicked"))??;
    drop(publisher);
    drop(node);
    Ok(stamps)
}

/// Publishes `count` weights versions in the learner's domain (every `interval_us`, or back
/// to back) and receives them in the other's; returns (version = send stamp, receive stamp).
fn weights(
    run: &str,
    num_params: usize,
    count: usize,
    interval_us: u64,
) -> Result<Vec<(u64, u64)>> {
    let run_r = run.to_string();
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let receiver = std::thread::spawn(move || -> Result<Vec<(u64, u64)>> {
        let node = node_in(&run_r, Some(REMOTE), "bench-wsub")?;
        let mut sub = WeightsSubscriber::new(&node)?;
        let mut ready = proxima_protocol::WeightsReadyListener::new(&node)?;
        let mut w = vec![0f32; num_params];
        let mut got = Vec::new();
        let mut held = None;
        let mut last = Instant::now();
        let _ = tx.send(());
        while last.elapsed() < Duration::from_secs(3) {
            ready.wait(Duration::from_millis(50))?;
            if let Some(v) = sub.receive_newer(held, &mut w)? {
                got.push((v, stats::mono_ns()));
                held = Some(v);
                last = Instant::now();
            }
        }
        Ok(got)
    });
    let _ = rx.recv();
    std::thread::sleep(Duration::from_millis(300));
    let node = node_in(run, None, "bench-wpub")?;
    let mut publisher = WeightsPublisher::new(&node, num_params, LEARNER_START)?;
    let params: Vec<f32> = (0..num_params).map(|i| (i % 13) as f32 * 0.01).collect();
    // A first version so that both tunnels connect; then the measured ones.
    publisher.publish(1, &params)?;
    std::thread::sleep(Duration::from_millis(300));
    let mut next = stats::mono_ns();
    let mut previous = 1;
    for _ in 0..count {
        if interval_us > 0 {
            stats::sleep_until_ns(next);
            next += interval_us * 1000;
        }
        let v = stats::mono_ns().max(previous + 1);
        previous = v;
        publisher.publish(v, &params)?;
    }
    let got = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the receiver panicked"))??;
    drop(publisher);
    drop(node);
    Ok(got.into_iter().filter(|(v, _)| *v > 1).collect())
}

fn latencies_ms(stamps: &[(u64, u64)]) -> Vec<f64> {
    stamps
        .iter()
        .skip(WARMUP.min(stamps.len() / 2))
        .map(|&(s, r)| r.saturating_sub(s) as f64 / 1e6)
        .collect()
}

fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest: Vec<&str> = stat[stat.rfind(')')? + 1..].split_whitespace().collect();
    // Fields after the command: state(0) ppid(1) ... utime(11) stime(12).
    Some(rest.get(11)?.parse::<u64>().ok()? + rest.get(12)?.parse::<u64>().ok()?)
}

/// % of one core the bridges of `pair` use while idle, one value per bridge.
fn idle_cpu(pair: &Pair, seconds: f64) -> Vec<f64> {
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let before: Vec<Option<u64>> = pair.pids().iter().map(|p| cpu_ticks(*p)).collect();
    let t = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let secs = t.elapsed().as_secs_f64();
    pair.pids()
        .iter()
        .zip(before)
        .filter_map(|(p, b)| Some((cpu_ticks(*p)? - b?) as f64 / hz / secs * 100.0))
        .collect()
}

fn pacing_name(p: Option<u64>) -> String {
    match p {
        None => "event-driven (default)".into(),
        Some(ms) => format!("poll every {ms} ms"),
    }
}

/// One timed run of the learner's host (and, with `remote`, the other host beside it).
fn solve_once(opts: &TunnelOptions, seed: u32, remote: bool) -> Result<(f64, bool, u64)> {
    let dir = opts.work_dir.join(format!(
        "{}-{seed}",
        if remote { "remote" } else { "local" }
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&opts.work_dir)?;
    let run = fresh_run();
    let port = free_port()?;
    let ep = format!("tcp/127.0.0.1:{port}");
    let log = std::fs::File::create(dir.with_extension("log"))?;
    let mut cmd = Command::new(&opts.launch);
    cmd.args(["--run", &run, "--quiet", "--seed", &seed.to_string()])
        .arg("--run-dir")
        .arg(&dir)
        .env_remove(proxima_protocol::DOMAIN_ENV)
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log));
    if remote {
        cmd.args(["--actors", "0", "--listen", &ep, "--remote-actors", "2"]);
    } else {
        cmd.args(["--actors", "2"]);
    }
    let started = Instant::now();
    let mut learner = Guard(cmd.spawn().context("starting launch")?);
    let other = if remote {
        Some(Guard(
            Command::new(&opts.launch)
                .args(["--run", &run, "--join", &ep, "--actors", "2", "--quiet"])
                .env(proxima_protocol::DOMAIN_ENV, REMOTE)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .context("starting launch --join")?,
        ))
    } else {
        None
    };
    let status = loop {
        if let Some(s) = learner.0.try_wait()? {
            break s;
        }
        if started.elapsed() > opts.run_timeout {
            bail!(
                "launch (seed {seed}, remote {remote}) ran past {:?}",
                opts.run_timeout
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let secs = started.elapsed().as_secs_f64();
    drop(other);
    let summary: serde_json::Value = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let solved = status.code() == Some(0) && summary["solved"] == true;
    Ok((secs, solved, summary["env_steps"].as_u64().unwrap_or(0)))
}

/// Runs every case and returns its rows.
pub fn run(opts: &TunnelOptions, progress: &dyn Fn(&str)) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    // Latency and throughput with the default pacing.
    let pair = Pair::start(&opts.bridge, None)?;
    for &(t, e) in &opts.rollout_sizes {
        let layout = RolloutLayout::new(t, e, 4, 1)?;
        let kib = (layout.payload_len() * 4) as f64 / 1024.0;
        let case = format!("rollout T={t} E={e} ({kib:.1} KiB), 2 bridges");
        let stamps = rollouts(&pair.run, layout, opts.latency_messages, opts.interval_us)?;
        let lat = latencies_ms(&stamps);
        let lost = opts.latency_messages - stamps.len();
        progress(&format!(
            "tunnel: {case}: latency median {:.2} ms, p99 {:.2} ms, {lost} lost",
            stats::median(&lat),
            stats::percentile(&lat, 99.0)
        ));
        let p99 = stats::percentile(&lat, 99.0);
        rows.push(Row::from_samples(SECTION, &case, "latency", "ms", lat));
        rows.push(Row::value(SECTION, &case, "latency p99", "ms", p99));
        let stamps = rollouts(&pair.run, layout, opts.throughput_rollouts, 0)?;
        if stamps.len() >= 2 {
            let secs = (stamps[stamps.len() - 1].1 - stamps[0].1).max(1) as f64 / 1e9;
            let per_s = (stamps.len() - 1) as f64 / secs;
            let mb = per_s * (layout.payload_len() * 4) as f64 / 1e6;
            let lost = opts.throughput_rollouts - stamps.len();
            progress(&format!(
                "tunnel: {case}: {per_s:.0} rollouts/s ({mb:.0} MB/s) back to back, {lost} of {} lost",
                opts.throughput_rollouts
            ));
            rows.push(Row::value(
                SECTION,
                &case,
                "rollouts/s back to back",
                "1/s",
                per_s,
            ));
            rows.push(Row::value(SECTION, &case, "throughput", "MB/s", mb));
            rows.push(
                Row::value(SECTION, &case, "lost", "rollouts", lost as f64)
                    .with_text(format!("{lost}/{}", opts.throughput_rollouts)),
            );
        }
    }
    let case = format!(
        "weights ({:.1} KiB), 2 bridges",
        (opts.num_params * 4) as f64 / 1024.0
    );
    let got = weights(
        &pair.run,
        opts.num_params,
        opts.weights_messages,
        opts.interval_us,
    )?;
    let lat = latencies_ms(&got);
    progress(&format!(
        "tunnel: {case}: latency median {:.2} ms, p99 {:.2} ms, {} of {} versions seen",
        stats::median(&lat),
        stats::percentile(&lat, 99.0),
        got.len(),
        opts.weights_messages
    ));
    let p99 = stats::percentile(&lat, 99.0);
    rows.push(Row::from_samples(SECTION, &case, "latency", "ms", lat));
    rows.push(Row::value(SECTION, &case, "latency p99", "ms", p99));
    // Throughput: one version every interval; the subscriber keeps only the newest, so a
    // version it never saw was overtaken by a newer one, not lost.
    let per_s = 1e6 / opts.interval_us.max(1) as f64;
    rows.push(
        Row::value(
            SECTION,
            &case,
            &format!("versions seen at {per_s:.0}/s"),
            "versions",
            got.len() as f64,
        )
        .with_text(format!("{}/{}", got.len(), opts.weights_messages)),
    );
    drop(pair);

    // Pacing: latency of the fast preset's rollout and idle CPU of both bridges.
    let layout = RolloutLayout::new(64, 8, 4, 1)?;
    for &p in &opts.pacings {
        let pair = Pair::start(&opts.bridge, p)?;
        let cpu = idle_cpu(&pair, opts.idle_seconds);
        let stamps = rollouts(
            &pair.run,
            layout,
            opts.latency_messages.min(500),
            opts.interval_us,
        )?;
        let lat = latencies_ms(&stamps);
        let case = format!("pacing: {}", pacing_name(p));
        progress(&format!(
            "tunnel: {case}: idle CPU {:?} % of a core per bridge, rollout latency median {:.2} ms",
            cpu.iter()
                .map(|c| (c * 10.0).round() / 10.0)
                .collect::<Vec<_>>(),
            stats::median(&lat)
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "idle CPU per bridge",
            "% core",
            cpu,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "rollout latency T=64 E=8",
            "ms",
            lat,
        ));
    }

    // Time to solved: 2 remote actors against 2 local ones, seed by seed.
    if opts.seeds > 0 {
        let (mut local, mut remote) = (Vec::new(), Vec::new());
        let (mut local_ok, mut remote_ok) = (0, 0);
        let (mut local_steps, mut remote_steps) = (Vec::new(), Vec::new());
        for seed in 1..=opts.seeds {
            for is_remote in [seed % 2 == 0, seed % 2 == 1] {
                let (s, ok, steps) = solve_once(opts, seed, is_remote)?;
                progress(&format!(
                    "tunnel: seed {seed} {}: {s:.2} s, {}",
                    if is_remote {
                        "2 remote actors"
                    } else {
                        "2 local actors"
                    },
                    if ok { "solved" } else { "NOT solved" }
                ));
                if is_remote {
                    remote_ok += ok as u32;
                    if ok {
                        remote.push(s);
                        remote_steps.push(steps as f64);
                    }
                } else {
                    local_ok += ok as u32;
                    if ok {
                        local.push(s);
                        local_steps.push(steps as f64);
                    }
                }
            }
        }
        let n = opts.seeds;
        let ratio = stats::median(&remote) / stats::median(&local);
        let local_case = "CartPole-v1, 2 local actors (launch --actors 2)";
        rows.push(Row::from_samples(
            SECTION,
            local_case,
            "time to solved",
            "s",
            local,
        ));
        rows.push(
            Row::value(SECTION, local_case, "solved", "runs", local_ok as f64)
                .with_text(format!("{local_ok}/{n}")),
        );
        rows.push(Row::from_samples(
            SECTION,
            "CartPole-v1, 2 local actors (launch --actors 2)",
            "env steps",
            "steps",
            local_steps,
        ));
        let remote_case = "CartPole-v1, 2 remote actors (--listen + --join, 2 domains)";
        rows.push(Row::from_samples(
            SECTION,
            remote_case,
            "time to solved",
            "s",
            remote,
        ));
        rows.push(
            Row::value(SECTION, remote_case, "solved", "runs", remote_ok as f64)
                .with_text(format!("{remote_ok}/{n}")),
        );
        rows.push(Row::from_samples(
            SECTION,
            "CartPole-v1, 2 remote actors (--listen + --join, 2 domains)",
            "env steps",
            "steps",
            remote_steps,
        ));
        rows.push(Row::value(
            SECTION,
            "remote / local",
            "median time to solved",
            "ratio",
            ratio,
        ));
        progress(&format!(
            "tunnel: time to solved, remote / local medians: {ratio:.2}"
        ));
    }
    Ok(rows)
}
