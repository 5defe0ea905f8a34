//! Running the members: each one a `launch` child in its own process group, `parallel` at a
//! time; a rerun for a member that was killed or failed; Ctrl-C forwarded to every running
//! member; resuming from what an earlier run of the same sweep finished; the output files.

use crate::plots;
use crate::results::{self, MemberResult, RunSummary, Status};
use crate::spec::{self, Plan, SweepSpec};
use anyhow::{Context, Result};
use proxima_config::AdvantageKind;
use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::Write;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// `println!` that ignores a closed stdout (`sweep ... | head`): the members' results
/// matter more than the console.
macro_rules! say {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// `eprintln!` that ignores a closed stderr.
macro_rules! warn {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// Exit codes of `sweep`.
pub mod exit_code {
    /// Every member finished (solved or not).
    pub const OK: i32 = 0;
    /// A member failed twice, or the sweep itself failed.
    pub const FAILED: i32 = 1;
    /// Bad arguments or specification; nothing was started.
    pub const USAGE: i32 = 2;
    /// Stopped by Ctrl-C or SIGTERM.
    pub const INTERRUPTED: i32 = 130;
}

/// The output files of a sweep folder.
pub mod files {
    pub const SPEC: &str = "sweep.toml";
    pub const RESULTS: &str = "results.csv";
    pub const TABLE: &str = "table.txt";
    pub const RUNS: &str = "runs";
    pub const LOGS: &str = "logs";
    pub const LOCK: &str = ".sweep.lock";
}

/// Launches of one member before it is reported as failed: the first and one rerun.
pub const MAX_ATTEMPTS: u32 = 2;
/// How long members may take to stop after Ctrl-C before their process groups are killed
/// (launch itself stops a run within about 2 s).
const STOP_GRACE: Duration = Duration::from_secs(15);
/// How long the processes of a crashed member may take to go before a rerun kills them.
const CRASH_GRACE: Duration = Duration::from_secs(5);

/// One run of the sweep: a configuration with a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// `<configuration id>-s<seed>`: its folder under `runs/` and its log under `logs/`.
    pub name: String,
    /// Index into the spec's configurations.
    pub config: usize,
    pub seed: u64,
    /// The iceoryx2 run name given to launch (`--run`): unique to this sweep folder and
    /// member, so concurrent members never share shared memory, and a rerun reuses the name
    /// (launch then cleans up what a killed attempt left).
    pub run: String,
}

/// FNV-1a, 64 bits: a stable hash of the sweep folder for run names.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The members, seed by seed (every configuration with seed 1, then with seed 2, ...), so
/// that a partial sweep covers every configuration and each one meets the same machine load.
pub fn members(spec: &SweepSpec, out: &Path) -> Vec<Member> {
    let abs = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    let tag = fnv1a(abs.as_os_str().as_encoded_bytes()) as u32;
    let mut v = Vec::new();
    for &seed in &spec.seeds {
        for (ci, c) in spec.configurations.iter().enumerate() {
            let index = v.len();
            v.push(Member {
                name: format!("{}-s{seed}", c.id),
                config: ci,
                seed,
                // "sw" + 8 hex + "-" + index: at most 17 characters of the 24 launch allows.
                run: format!("sw{tag:08x}-{index}"),
            });
        }
    }
    v
}

static SIGNALS: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_signal(_sig: libc::c_int) {
    SIGNALS.fetch_add(1, Ordering::SeqCst);
}

/// Counts SIGINT and SIGTERM instead of dying of them.
fn install_signal_handler() {
    // SAFETY: sigaction with a handler that only touches an atomic; the struct is zeroed and
    // then filled as POSIX requires.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
    }
}

/// Sends `sig` to every process of the group `pgid`.
fn signal_group(pgid: u32, sig: i32) {
    // SAFETY: kill(2) on a process group this sweep created (the child's pid is its pgid).
    unsafe {
        libc::kill(-(pgid as i32), sig);
    }
}

/// True while a process of group `pgid` exists (zombies too, until reaped).
fn group_alive(pgid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(-(pgid as i32), 0) == 0 }
}

/// Waits until group `pgid` is gone; kills what remains after `grace`.
fn wait_group_gone(pgid: u32, grace: Duration) {
    let start = Instant::now();
    while group_alive(pgid) {
        if start.elapsed() > grace {
            signal_group(pgid, libc::SIGKILL);
            let t = Instant::now();
            while group_alive(pgid) && t.elapsed() < Duration::from_secs(2) {
                std::thread::sleep(Duration::from_millis(20));
            }
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "an unknown status".into(),
    }
}

/// Writes `path` through a temporary file and a rename, so a reader never sees half of it.
fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// `launch` next to this executable.
fn default_launch() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("launch")))
        .unwrap_or_else(|| PathBuf::from("launch"))
}

/// Members run at once by default: the available cores over the processes of one member
/// (its learner and actors; the learner alone for the in-process `episode_returns` runs).
pub fn default_parallel(spec: &SweepSpec) -> usize {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let in_process = spec.configurations.first().is_some_and(|c| {
        spec::to_overrides(&spec.member_values(c, spec.seeds[0]))
            .ok()
            .and_then(|o| proxima_config::effective_config(spec.preset, None, &o).ok())
            .is_some_and(|cfg| cfg.advantage == AdvantageKind::EpisodeReturns)
    });
    let per_member = if in_process {
        1
    } else {
        spec.actors as usize + 1
    };
    (cores / per_member).max(1)
}

/// A member's launch command line (without the program).
fn launch_args(spec: &SweepSpec, m: &Member, run_dir: &Path, resume: bool) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "--quiet".into(),
        "--run".into(),
        m.run.clone(),
        "--actors".into(),
        spec.actors.to_string(),
        "--preset".into(),
        spec.preset.to_string(),
    ];
    a.push(if resume { "--resume" } else { "--run-dir" }.into());
    a.push(run_dir.display().to_string());
    a.extend(spec::flags(
        &spec.member_values(&spec.configurations[m.config], m.seed),
    ));
    a
}

struct Running {
    index: usize,
    attempt: u32,
    resumed: bool,
    child: Child,
    started: Instant,
}

/// What one exit of a member's launch means.
enum Ended {
    Finished(RunSummary),
    /// Killed, or exited abnormally: worth one rerun.
    Abnormal(String),
    /// launch refused its arguments (exit code 2): a rerun would too.
    Refused,
}

fn classify(status: ExitStatus, run_dir: &Path) -> Ended {
    match status.code() {
        Some(c @ (0 | 3)) => match RunSummary::read(run_dir) {
            Ok(s) if s.finished() => Ended::Finished(s),
            Ok(s) => Ended::Abnormal(format!(
                "exit code {c}, but its summary.json says {}",
                s.stop_reason
            )),
            Err(e) => Ended::Abnormal(format!("exit code {c}, but {e}")),
        },
        Some(2) => Ended::Refused,
        _ => Ended::Abnormal(describe(status)),
    }
}

/// The sweep folder: created, locked against a second sweep, its `sweep.toml` written or
/// checked against `spec`. The lock holds while the returned file is open.
fn prepare_out(spec: &SweepSpec, out: &Path) -> Result<std::result::Result<File, String>> {
    let spec_path = out.join(files::SPEC);
    if out.exists() && !spec_path.exists() {
        let non_empty = std::fs::read_dir(out)
            .with_context(|| format!("cannot read {}", out.display()))?
            .next()
            .is_some();
        if non_empty {
            return Ok(Err(format!(
                "{} is not empty and holds no {}: choose a new --out (sweep removes and rewrites the run folders in it)",
                out.display(),
                files::SPEC
            )));
        }
    }
    std::fs::create_dir_all(out.join(files::RUNS))
        .and_then(|_| std::fs::create_dir_all(out.join(files::LOGS)))
        .with_context(|| format!("cannot create {}", out.display()))?;
    let lock = File::create(out.join(files::LOCK))
        .with_context(|| format!("cannot create the lock file in {}", out.display()))?;
    // SAFETY: flock on a file descriptor we own.
    let locked = unsafe {
        libc::flock(
            std::os::fd::AsRawFd::as_raw_fd(&lock),
            libc::LOCK_EX | libc::LOCK_NB,
        )
    } == 0;
    if !locked {
        return Ok(Err(format!(
            "another sweep is running in {}; wait for it or choose another --out",
            out.display()
        )));
    }
    if spec_path.exists() {
        let there = match SweepSpec::from_file(&spec_path) {
            Ok(s) => s,
            Err(e) => {
                return Ok(Err(format!(
                    "{} holds a sweep whose {} cannot be read ({e}); choose another --out",
                    out.display(),
                    files::SPEC
                )))
            }
        };
        if let Some(diff) = there.difference(spec) {
            return Ok(Err(format!(
                "{} holds a different sweep ({diff}); choose another --out, or remove that folder to start over",
                out.display()
            )));
        }
    } else {
        atomic_write(&spec_path, spec.to_toml().as_bytes())?;
    }
    Ok(Ok(lock))
}

/// Runs the plan; returns the exit code. Bad input has already been refused by
/// [`spec::resolve`]; what can still be wrong here (the launch binary, the folder) is checked
/// before any member starts.
pub fn execute(plan: Plan) -> Result<i32> {
    let spec = &plan.spec;
    let out = &plan.out;
    let launch = plan.launch.clone().unwrap_or_else(default_launch);
    if !launch.is_file() {
        warn!(
            "sweep: error: {} not found: build it (cargo build --release -p proxima-launch, or ./run setup) or pass --launch PATH",
            launch.display()
        );
        return Ok(exit_code::USAGE);
    }
    let parallel = plan.parallel.unwrap_or_else(|| default_parallel(spec));
    let members = members(spec, out);
    let params = spec.parameters();
    let n_configs = spec.configurations.len();
    let shape = format!(
        "{} member{} ({} configuration{} x {} seed{})",
        members.len(),
        plural(members.len()),
        n_configs,
        plural(n_configs),
        spec.seeds.len(),
        plural(spec.seeds.len())
    );
    let run_dir = |m: &Member| out.join(files::RUNS).join(&m.name);
    if plan.dry_run {
        say!(
            "sweep: {shape}, {parallel} at a time, into {}; the commands:",
            out.display()
        );
        for m in &members {
            say!(
                "  {}  {} {}",
                m.name,
                launch.display(),
                launch_args(spec, m, &run_dir(m), false).join(" ")
            );
        }
        return Ok(exit_code::OK);
    }
    let _lock = match prepare_out(spec, out)? {
        Ok(l) => l,
        Err(msg) => {
            warn!("sweep: error: {msg}");
            return Ok(exit_code::USAGE);
        }
    };
    install_signal_handler();

    // What an earlier run of this sweep finished is kept; the rest is (re)run.
    let previous: BTreeMap<String, BTreeMap<String, String>> =
        results::read_csv(&out.join(files::RESULTS))
            .unwrap_or_default()
            .into_iter()
            .filter_map(|row| Some((row.get("member")?.clone(), row)))
            .collect();
    let mut state: Vec<MemberResult> = members
        .iter()
        .map(|m| MemberResult {
            member: m.name.clone(),
            config: m.config,
            seed: m.seed,
            status: Status::Pending,
            attempts: 0,
            command_seconds: None,
            note: String::new(),
            summary: None,
        })
        .collect();
    let mut queue: VecDeque<(usize, u32, bool)> = VecDeque::new();
    let mut kept = 0;
    for (i, m) in members.iter().enumerate() {
        let dir = run_dir(m);
        match RunSummary::read(&dir) {
            Ok(s) if s.finished() => {
                let prev = previous.get(&m.name);
                state[i].status = Status::Finished;
                state[i].attempts = prev
                    .and_then(|r| r.get("attempts")?.parse().ok())
                    .unwrap_or(1);
                state[i].command_seconds =
                    prev.and_then(|r| r.get("command_seconds")?.parse().ok());
                state[i].note = prev
                    .and_then(|r| r.get("note").cloned())
                    .unwrap_or_default();
                state[i].summary = Some(s);
                kept += 1;
            }
            _ => {
                let resume = plan.resume_interrupted
                    && dir
                        .join(proxima_config::files::CHECKPOINT_DIR)
                        .join(proxima_config::files::STATE_FILE)
                        .exists();
                queue.push_back((i, 1, resume));
            }
        }
    }
    if kept > 0 {
        say!(
            "sweep: resuming {}: {kept} of {} members already finished, {} to run",
            out.display(),
            members.len(),
            queue.len()
        );
    } else {
        say!(
            "sweep: {shape}, {parallel} at a time, into {}",
            out.display()
        );
    }
    let write_results = |state: &[MemberResult]| -> Result<()> {
        atomic_write(
            &out.join(files::RESULTS),
            results::csv(&params, &spec.configurations, state).as_bytes(),
        )
    };
    write_results(&state)?;

    let mut running: Vec<Running> = Vec::new();
    let mut forwarded = 0usize;
    let mut stop_at: Option<Instant> = None;
    let mut killed = false;
    let total = members.len();
    loop {
        let now = Instant::now();
        let signals = SIGNALS.load(Ordering::SeqCst);
        if signals > forwarded {
            // Ctrl-C: SIGINT to each running member's process group (launch, its learner
            // and actors), as a terminal would; a second Ctrl-C is forwarded too, which
            // makes launch force the stop.
            forwarded = signals;
            for r in &running {
                signal_group(r.child.id(), libc::SIGINT);
            }
            if stop_at.is_none() {
                stop_at = Some(now);
                if running.is_empty() {
                    say!("sweep: stopping (no member was running)");
                } else {
                    say!(
                        "sweep: stopping: SIGINT sent to {} running member{}",
                        running.len(),
                        plural(running.len())
                    );
                }
            }
        }
        if let Some(t) = stop_at {
            if !killed && now.duration_since(t) > STOP_GRACE {
                killed = true;
                for r in &running {
                    warn!(
                        "sweep: {} did not stop within {STOP_GRACE:?}; killing its processes",
                        members[r.index].name
                    );
                    signal_group(r.child.id(), libc::SIGKILL);
                }
            }
        }
        while stop_at.is_none() && running.len() < parallel {
            let Some((index, attempt, resume)) = queue.pop_front() else {
                break;
            };
            let m = &members[index];
            let dir = run_dir(m);
            if !resume && dir.exists() {
                // An interrupted or failed attempt: start over (launch refuses a folder
                // that holds a run).
                std::fs::remove_dir_all(&dir)
                    .with_context(|| format!("cannot remove {}", dir.display()))?;
            }
            let args = launch_args(spec, m, &dir, resume);
            let log_path = out.join(files::LOGS).join(format!("{}.log", m.name));
            let mut log = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&log_path)
                .with_context(|| format!("cannot open {}", log_path.display()))?;
            writeln!(
                log,
                "== sweep (pid {}): {} attempt {attempt}: {} {}",
                std::process::id(),
                m.name,
                launch.display(),
                args.join(" ")
            )?;
            let mut cmd = Command::new(&launch);
            cmd.args(&args)
                .stdin(Stdio::null())
                .stdout(log.try_clone()?)
                .stderr(log)
                // Its own process group: a terminal's Ctrl-C reaches the sweep alone, which
                // forwards it; and the whole member (launch, learner, actors) can be
                // signalled at once.
                .process_group(0);
            // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
            unsafe {
                cmd.pre_exec(|| {
                    // A member dies with the sweep if the sweep is killed.
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                    Ok(())
                });
            }
            let child = cmd
                .spawn()
                .with_context(|| format!("cannot start {}", launch.display()))?;
            state[index].attempts = attempt;
            running.push(Running {
                index,
                attempt,
                resumed: resume,
                child,
                started: Instant::now(),
            });
        }
        let mut i = 0;
        while i < running.len() {
            let Some(status) = running[i]
                .child
                .try_wait()
                .context("waiting for a member")?
            else {
                i += 1;
                continue;
            };
            let r = running.swap_remove(i);
            let m = &members[r.index];
            let seconds = r.started.elapsed().as_secs_f64();
            let dir = run_dir(m);
            let ended = classify(status, &dir);
            let s = &mut state[r.index];
            s.command_seconds = Some(seconds);
            match ended {
                Ended::Finished(summary) => {
                    s.status = Status::Finished;
                    if r.resumed {
                        s.note = "continued from its checkpoint (--resume-interrupted)".into();
                    }
                    s.summary = Some(summary);
                }
                _ if stop_at.is_some() => {
                    s.status = Status::Interrupted;
                    s.summary = None;
                }
                Ended::Refused => {
                    s.status = Status::Failed;
                    s.note = format!(
                        "launch refused its arguments (exit code 2); see logs/{}.log",
                        m.name
                    );
                }
                Ended::Abnormal(why) => {
                    // What a killed launch left (its learner and actors) must be gone before
                    // the same run name starts again.
                    wait_group_gone(r.child.id(), CRASH_GRACE);
                    if r.attempt < MAX_ATTEMPTS {
                        warn!(
                            "sweep: {} ended abnormally ({why}); rerunning it once (log: {})",
                            m.name,
                            out.join(files::LOGS)
                                .join(format!("{}.log", m.name))
                                .display()
                        );
                        s.note = format!("attempt {} {why}", r.attempt);
                        queue.push_front((r.index, r.attempt + 1, false));
                        continue;
                    }
                    warn!(
                        "sweep: {} ended abnormally again ({why}); reported as failed",
                        m.name
                    );
                    s.status = Status::Failed;
                    s.note = format!("{}; attempt {} {why}", s.note, r.attempt)
                        .trim_start_matches("; ")
                        .to_string();
                    s.summary = None;
                }
            }
            let done = state
                .iter()
                .filter(|x| matches!(x.status, Status::Finished | Status::Failed))
                .count();
            let s = &state[r.index];
            let what = match (&s.status, &s.summary) {
                (Status::Finished, Some(sum)) if sum.solved => format!(
                    "solved in {} steps, {:.2} s",
                    results::thousands(sum.env_steps as f64),
                    sum.wall_seconds
                ),
                (Status::Finished, Some(sum)) => format!(
                    "not solved ({}), {} steps, {:.2} s",
                    sum.stop_reason,
                    results::thousands(sum.env_steps as f64),
                    sum.wall_seconds
                ),
                (Status::Failed, _) => format!("FAILED: {}", s.note),
                (Status::Interrupted, _) => "interrupted".into(),
                _ => String::new(),
            };
            let values = &spec.configurations[m.config].values;
            let label = if values.is_empty() {
                format!("seed {}", m.seed)
            } else {
                format!("{} seed={}", results::describe(values), m.seed)
            };
            say!("sweep: [{done}/{total}] {} ({label}): {what}", m.name);
            write_results(&state)?;
        }
        if running.is_empty() && (queue.is_empty() || stop_at.is_some()) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }

    write_results(&state)?;
    let rows = results::medians(&spec.configurations, &state);
    let table = results::format_table(&params, &spec.configurations, &rows);
    let note = "solved: members that reached the threshold / members with a result. Medians over \
        those members, one that did not solve counted as never solving: a median is shown when \
        more than half solved. steps: env_steps, seconds: wall_seconds of each run's summary.json.\n";
    atomic_write(
        &out.join(files::TABLE),
        format!("{table}\n{note}").as_bytes(),
    )?;
    let log_hints: Vec<bool> = params
        .iter()
        .map(|p| spec.space.random.get(p).is_some_and(|d| d.is_log()))
        .collect();
    let plots = match plots::write_plots(out, &params, &log_hints, &spec.configurations, &state) {
        Ok(p) => p,
        Err(e) => {
            warn!("sweep: warning: the plots could not be drawn: {e}");
            Vec::new()
        }
    };
    say!("\n{table}");
    let finished = state
        .iter()
        .filter(|s| s.status == Status::Finished)
        .count();
    let failed = state.iter().filter(|s| s.status == Status::Failed).count();
    let plot_note = if plots.is_empty() {
        String::new()
    } else {
        format!(", {} plots", plots.len())
    };
    say!(
        "sweep: results in {} ({}, {}{plot_note})",
        out.display(),
        files::RESULTS,
        files::TABLE
    );
    if stop_at.is_some() {
        say!(
            "sweep: interrupted: {finished} of {total} members finished; run the same command again to resume"
        );
        return Ok(exit_code::INTERRUPTED);
    }
    if failed > 0 {
        warn!(
            "sweep: {failed} member{} failed twice (see results.csv and logs/)",
            plural(failed)
        );
        return Ok(exit_code::FAILED);
    }
    Ok(exit_code::OK)
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn members_are_seed_major_with_unique_valid_run_names() {
        let args = spec::SweepArgs::try_parse_from([
            "sweep",
            "--grid",
            "learning_rate=0.0005,0.001,0.002",
            "--seeds",
            "1-4",
            "--out",
            "x",
        ])
        .unwrap();
        let plan = spec::resolve(&args).unwrap();
        let m = members(&plan.spec, Path::new("sweeps/a"));
        assert_eq!(m.len(), 12);
        assert_eq!(
            m.iter()
                .take(4)
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
            ["c0-s1", "c1-s1", "c2-s1", "c0-s2"]
        );
        let mut runs: Vec<&String> = m.iter().map(|m| &m.run).collect();
        runs.sort();
        runs.dedup();
        assert_eq!(runs.len(), 12);
        for r in runs {
            assert!(
                r.len() <= 24 && r.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'),
                "{r}"
            );
        }
        // Another folder gets other run names, the same folder the same ones.
        let other = members(&plan.spec, Path::new("sweeps/b"));
        assert_ne!(other[0].run, m[0].run);
        assert_eq!(members(&plan.spec, Path::new("sweeps/a")), m);
        // The launch command of a member.
        let a = launch_args(&plan.spec, &m[3], Path::new("o/runs/c0-s2"), false);
        assert_eq!(
            a[..7],
            ["--quiet", "--run", &m[3].run, "--actors", "2", "--preset", "fast"]
        );
        assert_eq!(
            a[7..],
            [
                "--run-dir",
                "o/runs/c0-s2",
                "--learning-rate=0.0005",
                "--seed=2"
            ]
        );
        assert!(default_parallel(&plan.spec) >= 1);
    }
}
