//! Transport: what the iceoryx2 services of a run cost, through proxima's own typed ports.
//!
//! - **Rollout latency**: a publisher process (this binary's hidden `rollout-pub`
//!   subcommand) loans a rollout with [`RolloutPublisher::loan_full`], copies a valid rollout
//!   into its sections, writes the CLOCK_MONOTONIC time in nanoseconds into the header's `seq`
//!   field, and sends, once every `interval_us`. This process receives with
//!   [`RolloutReadyListener::wait`] + [`RolloutSubscriber::receive`] (which validates the
//!   whole rollout, as the learner's does) and stamps the time it returned. Latency =
//!   receive stamp − send stamp: `send()` with its rollout_ready notification, the wake-up,
//!   the receive and the validation. The loan and the writing come before the send stamp.
//! - **Rollout bandwidth**: the same publisher sends back to back, waiting for room when the
//!   subscriber's queue is full (send timeout) instead of dropping; rate = payload bytes of
//!   rollouts 2..n / (last receive − first receive). Rollouts that never arrive are counted as
//!   dropped. (Before the first send the subscriber calls `receive` once: iceoryx2 drops,
//!   rather than waits, when a queue fills before the subscriber has attached its side of
//!   the connection.) This includes the loan (which fills the
//!   payload with its NaN sentinel), the copy into shared memory and the validation.
//! - **Weights broadcast latency**: this process publishes the fast preset's weights with
//!   [`WeightsPublisher::publish`], the version being the CLOCK_MONOTONIC time in
//!   nanoseconds; N subscriber processes (`weights-sub`) wait on [`WeightsReadyListener`]
//!   and copy them out with [`WeightsSubscriber::receive_newer`], stamping the time it
//!   returned. "all N received" is, per version, the latest of the N stamps.
//!
//! Every exchange uses a fresh run name `bench-<pid>-<k>` and removes its files
//! ([`proxima_protocol::remove_run_files`]) once its processes are gone.

use crate::report::Row;
use crate::stats;
use anyhow::{bail, Context, Result};
use proxima_protocol::{
    claim_run, open_node, remove_run_files, Received, RolloutLayout, RolloutPublisher,
    RolloutReadyListener, RolloutSections, RolloutSectionsMut, RolloutSubscriber,
    ValidationContext, WeightsPublisher, WeightsReadyListener, WeightsSubscriber,
};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const SECTION: &str = "transport";
/// CartPole-v1's observation length.
pub const OBS_DIM: u32 = 4;
/// The `learner_start_unix_ms` every benchmark message carries (validation checks it).
const LEARNER_START: u64 = 1;
/// The version that tells weights subscribers to report and exit.
const LAST_VERSION: u64 = u64::MAX;
/// Received messages dropped from the statistics at the start (connection set-up, caches).
const WARMUP_MESSAGES: usize = 20;

/// What to measure.
#[derive(Debug, Clone)]
pub struct TransportOptions {
    /// This benchmark binary (spawned with `rollout-pub` and `weights-sub`).
    pub self_exe: PathBuf,
    /// Rollout shapes (T, E); obs_dim is 4.
    pub rollout_sizes: Vec<(u32, u32)>,
    /// Rollouts per latency measurement.
    pub latency_messages: usize,
    /// Pause between latency messages, µs (so each finds an idle receiver).
    pub interval_us: u64,
    /// Bytes sent per bandwidth repeat (at least 100 rollouts).
    pub bandwidth_bytes: usize,
    pub bandwidth_repeats: usize,
    /// Weights subscriber counts N.
    pub weights_subscribers: Vec<usize>,
    /// Weights versions per broadcast measurement.
    pub weights_messages: usize,
    /// Parameters of one weights message (the fast preset's network: 9155).
    pub num_params: usize,
}

static RUN_COUNTER: AtomicU32 = AtomicU32::new(0);

/// A fresh run name, `bench-<pid>-<k>` (at most 24 characters).
pub fn fresh_run() -> String {
    let k = RUN_COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("bench-{}-{k}", std::process::id())
}

/// Claims a run name and removes its files when dropped; declare it before the nodes so it
/// drops after them.
struct RunGuard(String);

impl RunGuard {
    fn claim(run: &str) -> Result<Self> {
        claim_run(run)?;
        Ok(Self(run.to_string()))
    }
}

impl Drop for RunGuard {
    fn drop(&mut self) {
        if let Err(e) = remove_run_files(&self.0) {
            eprintln!(
                "proxima-bench: cannot remove the files of run {}: {e}",
                self.0
            );
        }
    }
}

/// A child process that is killed (and reaped) if it is still running when dropped.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn kib(layout: &RolloutLayout) -> f64 {
    (layout.payload_len() * 4) as f64 / 1024.0
}

/// A valid rollout payload of `layout` (no finished episodes): small finite observations,
/// alternating actions, log-probabilities of a uniform policy, reward 1, no flags.
pub fn valid_payload(layout: RolloutLayout) -> Vec<f32> {
    let mut payload = vec![0f32; layout.payload_len()];
    if let Some(s) = layout.split_mut(&mut payload, 0) {
        for (i, v) in s.observations.iter_mut().enumerate() {
            *v = ((i % 17) as f32 - 8.0) * 0.01;
        }
        for (i, v) in s.actions.iter_mut().enumerate() {
            *v = (i % 2) as f32;
        }
        s.behavior_log_probs.fill(-std::f32::consts::LN_2);
        s.behavior_values.fill(1.0);
        s.rewards.fill(1.0);
    }
    payload
}

fn copy_sections(dst: RolloutSectionsMut<'_>, src: &RolloutSections<'_>) {
    dst.observations.copy_from_slice(src.observations);
    dst.actions.copy_from_slice(src.actions);
    dst.behavior_log_probs
        .copy_from_slice(src.behavior_log_probs);
    dst.behavior_values.copy_from_slice(src.behavior_values);
    dst.rewards.copy_from_slice(src.rewards);
    dst.terminated.copy_from_slice(src.terminated);
    dst.truncated.copy_from_slice(src.truncated);
    dst.final_observations
        .copy_from_slice(src.final_observations);
}

/// The `rollout-pub` subcommand: publishes `count` rollouts of (T, E) on `run`, stamped as
/// the [module docs](self) say, one every `interval_us` (0: back to back), then keeps its
/// node alive until stdin closes.
pub fn rollout_pub_main(
    run: &str,
    num_steps: u32,
    num_envs: u32,
    count: usize,
    interval_us: u64,
    send_timeout_ms: u64,
) -> Result<()> {
    let layout = RolloutLayout::new(num_steps, num_envs, OBS_DIM, 1)?;
    let node = open_node(run, "bench-pub")?;
    let mut publisher =
        RolloutPublisher::with_send_timeout(&node, layout, Duration::from_millis(send_timeout_ms))?;
    let waited = Instant::now();
    while publisher.connected_subscribers() == 0 {
        if waited.elapsed() > Duration::from_secs(20) {
            bail!("no subscriber joined run {run}");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let template = valid_payload(layout);
    let src = layout.split(&template, 0).context("template layout")?;
    // Handshake: the subscriber attaches its side of the connection (by calling receive
    // once) before the first send. Otherwise a burst can fill the queue before the
    // subscriber is connected, and iceoryx2 then drops instead of waiting.
    let mut out = std::io::stdout();
    writeln!(out, "ready")?;
    out.flush()?;
    let mut stdin = std::io::stdin().lock();
    let mut go = String::new();
    stdin.read_line(&mut go)?;
    if go.trim() != "go" {
        bail!("rollout-pub: expected 'go', got {go:?}");
    }
    let mut next = stats::mono_ns();
    for _ in 0..count {
        if interval_us > 0 {
            stats::sleep_until_ns(next);
            next += interval_us * 1000;
        }
        let mut loan = publisher.loan_full()?;
        copy_sections(loan.sections_mut(), &src);
        let h = loan.header_mut();
        h.actor_id = 0;
        h.policy_version = 0;
        h.learner_start_unix_ms = LEARNER_START;
        h.seq = stats::mono_ns();
        loan.send()?;
    }
    // The parent closes stdin once it has everything.
    let mut sink = Vec::new();
    let _ = stdin.read_to_end(&mut sink);
    Ok(())
}

/// Runs one rollout exchange; returns `(send stamp, receive stamp)` in ns per rollout that
/// arrived (`count` minus the dropped ones).
fn rollout_exchange(
    opts: &TransportOptions,
    layout: RolloutLayout,
    count: usize,
    interval_us: u64,
    send_timeout_ms: u64,
) -> Result<Vec<(u64, u64)>> {
    let run = fresh_run();
    let _guard = RunGuard::claim(&run)?;
    let node = open_node(&run, "bench-sub")?;
    let mut subscriber = RolloutSubscriber::new(&node)?;
    let mut ready = RolloutReadyListener::new(&node)?;
    let ctx = ValidationContext {
        layout,
        action: proxima_protocol::ActionShape::Discrete { num_actions: 2 },
        num_actors: 1,
        current_policy_version: 0,
        learner_start_unix_ms: LEARNER_START,
        bounds: proxima_protocol::ValueBounds::unbounded(layout.obs_dim() as usize),
    };
    let mut child = ChildGuard(
        Command::new(&opts.self_exe)
            .arg("rollout-pub")
            .args(["--run", &run])
            .args(["--steps", &layout.num_steps().to_string()])
            .args(["--envs", &layout.num_envs().to_string()])
            .args(["--count", &count.to_string()])
            .args(["--interval-us", &interval_us.to_string()])
            .args(["--send-timeout-ms", &send_timeout_ms.to_string()])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting rollout-pub")?,
    );
    let mut child_out = BufReader::new(child.0.stdout.take().context("rollout-pub stdout")?);
    let line = read_line(&mut child_out, "rollout-pub")?;
    if line != "ready" {
        bail!("rollout-pub said {line:?}");
    }
    if subscriber.receive(&ctx)?.is_some() {
        bail!("a rollout arrived before the start");
    }
    {
        let stdin = child.0.stdin.as_mut().context("rollout-pub stdin")?;
        writeln!(stdin, "go")?;
        stdin.flush()?;
    }
    // Should a rollout still be dropped (iceoryx2 discards instead of waiting when the
    // receiving side is not attached), the exchange ends when nothing new came for IDLE_END.
    const IDLE_END: Duration = Duration::from_secs(2);
    let first_deadline = Instant::now()
        + Duration::from_secs(30)
        + Duration::from_micros(interval_us * count as u64);
    let mut last_arrival: Option<Instant> = None;
    let mut stamps = Vec::with_capacity(count);
    while stamps.len() < count {
        match last_arrival {
            None if Instant::now() > first_deadline => bail!("no rollout arrived"),
            Some(t) if t.elapsed() > IDLE_END => break,
            _ => {}
        }
        if let Some(status) = child.0.try_wait()? {
            bail!("rollout-pub exited early ({status})");
        }
        ready.wait(Duration::from_millis(100))?;
        while let Some(received) = subscriber.receive(&ctx)? {
            match received {
                Received::Valid(r) => {
                    let t = stats::mono_ns();
                    stamps.push((r.header().seq, t));
                    last_arrival = Some(Instant::now());
                }
                Received::Rejected(why) => bail!("a benchmark rollout was rejected: {why}"),
            }
        }
    }
    drop(child.0.stdin.take());
    let status = child.0.wait()?;
    if !status.success() {
        bail!("rollout-pub failed ({status})");
    }
    drop(ready);
    drop(subscriber);
    drop(node);
    Ok(stamps)
}

fn latencies_us(stamps: &[(u64, u64)]) -> Vec<f64> {
    stamps
        .iter()
        .skip(WARMUP_MESSAGES.min(stamps.len() / 2))
        .map(|&(s, r)| r.saturating_sub(s) as f64 / 1000.0)
        .collect()
}

/// `weights-sub` subcommand: subscriber `index` of `run`; prints `ready`, receives until
/// the last version, then prints `{"received": [[version, stamp], ...]}`.
pub fn weights_sub_main(run: &str, index: usize, num_params: usize) -> Result<()> {
    let node = open_node(run, &format!("bench-wsub-{index}"))?;
    let mut subscriber = WeightsSubscriber::new(&node)?;
    let mut ready = WeightsReadyListener::new(&node)?;
    let mut weights = vec![0f32; num_params];
    // Attach this side of the connection before saying ready (nothing was published yet).
    if subscriber.receive_newer(None, &mut weights)?.is_some() {
        bail!("weights-sub {index}: weights arrived before the start");
    }
    let mut out = std::io::stdout();
    writeln!(out, "ready")?;
    out.flush()?;
    let mut received: Vec<(u64, u64)> = Vec::new();
    let mut last: Option<u64> = None;
    let mut idle = Instant::now();
    loop {
        ready.wait(Duration::from_millis(100))?;
        match subscriber.receive_newer(last, &mut weights)? {
            Some(v) => {
                let t = stats::mono_ns();
                if v == LAST_VERSION {
                    break;
                }
                received.push((v, t));
                last = Some(v);
                idle = Instant::now();
            }
            None if idle.elapsed() > Duration::from_secs(30) => {
                bail!("weights-sub {index}: nothing for 30 s")
            }
            None => {}
        }
    }
    writeln!(out, "{}", serde_json::json!({ "received": received }))?;
    out.flush()?;
    Ok(())
}

fn read_line(reader: &mut BufReader<ChildStdout>, what: &str) -> Result<String> {
    let mut line = String::new();
    if reader.read_line(&mut line)? == 0 {
        bail!("{what} ended without output");
    }
    Ok(line.trim().to_string())
}

/// One broadcast to `n` subscriber processes; returns each subscriber's
/// `(version = send stamp, receive stamp)` list.
fn weights_broadcast(opts: &TransportOptions, n: usize) -> Result<Vec<Vec<(u64, u64)>>> {
    let run = fresh_run();
    let _guard = RunGuard::claim(&run)?;
    let node = open_node(&run, "bench-wpub")?;
    let mut publisher = WeightsPublisher::new(&node, opts.num_params, LEARNER_START)?;
    let mut children = Vec::new();
    for i in 0..n {
        let mut child = ChildGuard(
            Command::new(&opts.self_exe)
                .arg("weights-sub")
                .args(["--run", &run])
                .args(["--index", &i.to_string()])
                .args(["--params", &opts.num_params.to_string()])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .spawn()
                .context("starting weights-sub")?,
        );
        let stdout = child.0.stdout.take().context("weights-sub stdout")?;
        children.push((child, BufReader::new(stdout)));
    }
    for (_, reader) in children.iter_mut() {
        let line = read_line(reader, "weights-sub")?;
        if line != "ready" {
            bail!("weights-sub said {line:?}");
        }
    }
    std::thread::sleep(Duration::from_millis(20));
    let params: Vec<f32> = (0..opts.num_params)
        .map(|i| (i % 13) as f32 * 0.01)
        .collect();
    let mut next = stats::mono_ns();
    let mut previous = 0;
    for _ in 0..opts.weights_messages {
        stats::sleep_until_ns(next);
        next += opts.interval_us * 1000;
        let version = stats::mono_ns().max(previous + 1);
        previous = version;
        publisher.publish(version, &params)?;
    }
    publisher.publish(LAST_VERSION, &params)?;
    let mut all = Vec::new();
    for (mut child, mut reader) in children {
        let line = read_line(&mut reader, "weights-sub")?;
        let status = child.0.wait()?;
        if !status.success() {
            bail!("weights-sub failed ({status})");
        }
        let v: serde_json::Value =
            serde_json::from_str(&line).with_context(|| format!("weights-sub printed {line:?}"))?;
        let pairs = v["received"]
            .as_array()
            .context("weights-sub: no list")?
            .iter()
            .filter_map(|p| Some((p[0].as_u64()?, p[1].as_u64()?)))
            .collect();
        all.push(pairs);
    }
    drop(publisher);
    drop(node);
    Ok(all)
}

/// Runs every case and returns its rows.
pub fn run(opts: &TransportOptions, progress: &dyn Fn(&str)) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for &(t, e) in &opts.rollout_sizes {
        let layout = RolloutLayout::new(t, e, OBS_DIM, 1)?;
        let case = format!("rollout T={t} E={e} ({:.1} KiB)", kib(&layout));
        let stamps = rollout_exchange(opts, layout, opts.latency_messages, opts.interval_us, 0)?;
        let mut dropped = opts.latency_messages - stamps.len();
        let lat = latencies_us(&stamps);
        let p99 = stats::percentile(&lat, 99.0);
        progress(&format!(
            "transport: {case}: latency median {:.1} µs, p99 {p99:.1} µs",
            stats::median(&lat)
        ));
        rows.push(Row::from_samples(SECTION, &case, "latency", "µs", lat));
        rows.push(Row::value(SECTION, &case, "latency p99", "µs", p99));

        let bytes = layout.payload_len() * 4;
        let count = (opts.bandwidth_bytes / bytes).max(100);
        let mut mb_per_s = Vec::new();
        let mut sent = opts.latency_messages;
        for _ in 0..opts.bandwidth_repeats {
            let stamps = rollout_exchange(opts, layout, count, 0, 1000)?;
            sent += count;
            dropped += count - stamps.len();
            if stamps.len() < 2 {
                bail!("only {} of {count} rollouts arrived", stamps.len());
            }
            let (first, last) = (stamps[0].1, stamps[stamps.len() - 1].1);
            let secs = (last.saturating_sub(first)).max(1) as f64 / 1e9;
            mb_per_s.push((stamps.len() - 1) as f64 * bytes as f64 / secs / 1e6);
        }
        progress(&format!(
            "transport: {case}: {:.0} MB/s back to back, {dropped} of {sent} rollouts dropped",
            stats::median(&mb_per_s)
        ));
        let per_s: Vec<f64> = mb_per_s.iter().map(|m| m * 1e6 / bytes as f64).collect();
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "bandwidth",
            "MB/s",
            mb_per_s,
        ));
        rows.push(Row::from_samples(
            SECTION,
            &case,
            "rollouts/s",
            "1/s",
            per_s,
        ));
        rows.push(
            Row::value(SECTION, &case, "dropped", "rollouts", dropped as f64)
                .with_text(format!("{dropped}/{sent}")),
        );
    }
    for &n in &opts.weights_subscribers {
        let lists = weights_broadcast(opts, n)?;
        let case = format!(
            "weights to {n} subscriber{} ({:.1} KiB)",
            if n == 1 { "" } else { "s" },
            (opts.num_params * 4) as f64 / 1024.0
        );
        // Versions are send stamps in ns; skip the warm-up versions (the first sent).
        let mut sent: Vec<u64> = lists.iter().flatten().map(|p| p.0).collect();
        sent.sort_unstable();
        sent.dedup();
        let cutoff = sent
            .get(WARMUP_MESSAGES.min(sent.len() / 2))
            .copied()
            .unwrap_or(0);
        let mut latest: HashMap<u64, (u64, usize)> = HashMap::new();
        let mut lat = Vec::new();
        for pairs in &lists {
            for &(v, t) in pairs.iter().filter(|p| p.0 >= cutoff) {
                lat.push(t.saturating_sub(v) as f64 / 1000.0);
                let e = latest.entry(v).or_insert((0, 0));
                e.0 = e.0.max(t);
                e.1 += 1;
            }
        }
        let missed = (opts.weights_messages * n).saturating_sub(lists.iter().map(Vec::len).sum());
        let p99 = stats::percentile(&lat, 99.0);
        progress(&format!(
            "transport: {case}: latency median {:.1} µs, p99 {p99:.1} µs, {missed} versions skipped by subscribers",
            stats::median(&lat)
        ));
        rows.push(Row::from_samples(SECTION, &case, "latency", "µs", lat));
        rows.push(Row::value(SECTION, &case, "latency p99", "µs", p99));
        let offered = opts.weights_messages * n;
        rows.push(
            Row::value(
                SECTION,
                &case,
                "skipped (newer one came first)",
                "versions",
                missed as f64,
            )
            .with_text(format!("{missed}/{offered}")),
        );
        if n > 1 {
            let all: Vec<f64> = latest
                .iter()
                .filter(|(_, (_, k))| *k == n)
                .map(|(v, (t, _))| t.saturating_sub(*v) as f64 / 1000.0)
                .collect();
            rows.push(Row::from_samples(
                SECTION,
                &case,
                "all N received",
                "µs",
                all,
            ));
        }
    }
    Ok(rows)
}
