//! Helpers of the end-to-end tests, which start the real `launch`, `learner` and `actor`
//! binaries from `target/release` (the README's test command builds them first).
//!
//! # Layout
//! - [`bin`]: the path of a built binary; fails clearly when it is missing.
//! - [`unique_run`], [`TempDir`]: a run name and a run directory no other test uses.
//! - [`wait_with_timeout`]: waits for a child with a deadline (killing it past the deadline).
//! - [`Output`]: what a finished child printed.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The workspace root (this crate lives in `<root>/tests`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// `target/release/<name>`; panics with the command that builds it when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"));
    let p = target.join("release").join(name);
    assert!(
        p.exists(),
        "{} is missing: build the binaries first (cargo build --release --workspace --bins, or ./run test)",
        p.display()
    );
    p
}

/// A run name unique to this test process and call (<= 24 characters).
pub fn unique_run(tag: &str) -> String {
    static N: AtomicUsize = AtomicUsize::new(0);
    let n = N.fetch_add(1, Ordering::SeqCst);
    let tag: String = tag.chars().take(8).collect();
    format!("t{}-{}-{}", std::process::id(), n, tag)
}

/// A temporary directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("proxima-{}", unique_run(tag)));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        Self(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// What a finished child printed.
#[derive(Debug)]
pub struct Output {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

impl Output {
    pub fn code(&self) -> Option<i32> {
        self.status.code()
    }
}

/// Spawns `cmd` with piped output.
pub fn spawn(cmd: &mut Command) -> Child {
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn")
}

/// Waits for `child` at most `timeout`; past it the child is killed and the test fails.
pub fn wait_with_timeout(mut child: Child, timeout: Duration) -> Output {
    let mut out = child.stdout.take();
    let mut err = child.stderr.take();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(o) = out.as_mut() {
            let _ = o.read_to_string(&mut s);
        }
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(e) = err.as_mut() {
            let _ = e.read_to_string(&mut s);
        }
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            break s;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            let (o, e) = (
                t_out.join().unwrap_or_default(),
                t_err.join().unwrap_or_default(),
            );
            panic!("process did not finish within {timeout:?}\nstdout:\n{o}\nstderr:\n{e}");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    Output {
        status,
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
    }
}

/// Runs `cmd` to completion within `timeout`.
pub fn run(cmd: &mut Command, timeout: Duration) -> Output {
    wait_with_timeout(spawn(cmd), timeout)
}

/// Reads `dir/summary.json`.
pub fn summary(dir: &Path) -> serde_json::Value {
    let p = dir.join("summary.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Asserts that no iceoryx2 file of `run` remains in /dev/shm or under its root.
pub fn assert_no_leftovers(run: &str) {
    let left = proxima_protocol::leftover_files(run);
    assert!(
        left.is_empty(),
        "run {run} left iceoryx2 files behind: {left:?}"
    );
}

/// Processes whose parent is `pid`, as (pid, command name) from /proc.
pub fn children_of(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...: comm may contain spaces, so split after the last ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let comm = stat[open + 1..close].to_string();
        let rest: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        let state = rest.first().copied().unwrap_or("");
        if rest.get(1).and_then(|s| s.parse::<u32>().ok()) == Some(pid) && state != "Z" {
            out.push((p, comm));
        }
    }
    out
}

/// Whether a process with this pid exists (and is not a zombie).
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rfind(')')
                .map(|i| !s[i + 1..].trim_start().starts_with('Z'))
                .unwrap_or(false)
        })
        .unwrap_or(false)
}

/// Sends `sig` to `pid`.
pub fn kill(pid: u32, sig: i32) {
    // SAFETY: plain kill(2) on a pid.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

/// Data rows of `dir/metrics.csv` so far (0 before the file exists).
pub fn metrics_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// Waits until `cond` holds while `child` runs, polling every 10 ms; after `timeout`, or
/// when the child exits first, stops it and panics with `what` and everything it printed.
pub fn wait_for_child_until(
    what: &str,
    child: &mut Option<Child>,
    timeout: Duration,
    mut cond: impl FnMut() -> bool,
) {
    let start = Instant::now();
    while !cond() {
        let exited = child
            .as_mut()
            .is_some_and(|c| c.try_wait().ok().flatten().is_some());
        if exited || start.elapsed() >= timeout {
            let c = child.take().expect("the child");
            kill(c.id(), libc::SIGINT);
            let out = wait_with_timeout(c, Duration::from_secs(10));
            panic!(
                "{} waiting for {what}; its output:\n{}\n{}",
                if exited {
                    "the process exited"
                } else {
                    "timed out"
                },
                out.stdout,
                out.stderr
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits until `cond` holds, polling every 10 ms; panics with `what` after `timeout`.
pub fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}
