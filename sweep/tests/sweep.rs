//! End-to-end tests of `sweep`: the real sweep binary runs the real `launch` (with its real
//! learner and actors) on CartPole-v1. The launch binaries come from `target/release` (the
//! README's test command builds them first); a missing one fails the test with the command
//! that builds it, as the workspace's other end-to-end tests do.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

/// The tests that train run one at a time: they share two cores, and the Ctrl-C and kill
/// tests depend on a member being mid-run when they act.
static TRAINING: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    TRAINING.lock().unwrap_or_else(|e| e.into_inner())
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("sweep/ has a parent")
        .to_path_buf()
}

/// The folder holding launch, learner and actor: `$CARGO_TARGET_DIR/release` when they are
/// there, else `<workspace>/target/release`; fails clearly when they are missing.
fn release_dir() -> PathBuf {
    let names = ["launch", "learner", "actor"];
    let mut tried = Vec::new();
    let candidates = std::env::var_os("CARGO_TARGET_DIR")
        .map(|t| PathBuf::from(t).join("release"))
        .into_iter()
        .chain([workspace_root().join("target").join("release")]);
    for dir in candidates {
        if names.iter().all(|n| dir.join(n).is_file()) {
            return dir;
        }
        tried.push(dir.display().to_string());
    }
    panic!(
        "launch, learner and actor are missing from {}: build the binaries first (cargo build --release --workspace --bins, or ./run test)",
        tried.join(" and ")
    );
}

fn launch_bin() -> PathBuf {
    release_dir().join("launch")
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let p =
            std::env::temp_dir().join(format!("proxima-sweep-{}-{n}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        Self(p)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `sweep --launch <target/release/launch> ARGS`.
fn sweep(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sweep"));
    c.arg("--launch").arg(launch_bin()).args(args);
    c
}

fn run(cmd: &mut Command, timeout: Duration) -> Output {
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sweep");
    wait(child, timeout)
}

fn wait(mut child: Child, timeout: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let o = child.wait_with_output().expect("output");
            panic!(
                "sweep did not finish within {timeout:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn text(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `results.csv` as rows of column → value.
fn results(out: &Path) -> Vec<BTreeMap<String, String>> {
    proxima_sweep::results::read_csv(&out.join("results.csv")).expect("results.csv")
}

fn summary(run_dir: &Path) -> serde_json::Value {
    let p = run_dir.join("summary.json");
    let t = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&t).expect("summary.json is JSON")
}

/// A run that ended by itself (solved or on a budget).
fn finished(run_dir: &Path) -> bool {
    std::fs::read_to_string(run_dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| {
            v.get("stop_reason")
                .and_then(|r| r.as_str())
                .map(String::from)
        })
        .is_some_and(|r| r != "interrupted")
}

/// Every finished row of results.csv equals its run's own summary.json, and the swept
/// value and the seed reached the run (its config.toml).
fn check_rows_against_runs(out: &Path, rows: &[BTreeMap<String, String>]) {
    for row in rows.iter().filter(|r| r["status"] == "finished") {
        let dir = out.join("runs").join(&row["member"]);
        let s = summary(&dir);
        let ctx = format!("{}: row {row:?}, summary {s}", row["member"]);
        assert_eq!(
            row["solved"],
            s["solved"].as_bool().unwrap().to_string(),
            "{ctx}"
        );
        assert_eq!(
            row["stop_reason"],
            s["stop_reason"].as_str().unwrap(),
            "{ctx}"
        );
        assert_eq!(
            row["env_steps"],
            s["env_steps"].as_u64().unwrap().to_string(),
            "{ctx}"
        );
        assert_eq!(
            row["updates"],
            s["updates"].as_u64().unwrap().to_string(),
            "{ctx}"
        );
        assert_eq!(
            row["wall_seconds"].parse::<f64>().unwrap(),
            s["wall_seconds"].as_f64().unwrap(),
            "{ctx}"
        );
        match s["eval_mean_return"].as_f64() {
            Some(e) => assert_eq!(row["eval_mean_return"].parse::<f64>().unwrap(), e, "{ctx}"),
            None => assert_eq!(row["eval_mean_return"], "", "{ctx}"),
        }
        let cfg: toml::Table = std::fs::read_to_string(dir.join("config.toml"))
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(
            cfg["learning_rate"].as_float().unwrap(),
            row["learning_rate"].parse::<f64>().unwrap(),
            "{ctx}"
        );
        assert_eq!(
            cfg["seed"].as_integer().unwrap().to_string(),
            row["seed"],
            "{ctx}"
        );
        assert_eq!(cfg["env_id"].as_str().unwrap(), "CartPole-v1", "{ctx}");
    }
}

/// Width and height of a PNG file; fails unless it is one.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        b.len() > 5_000,
        "{}: only {} bytes",
        path.display(),
        b.len()
    );
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR", "{}", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).and_then(|m| m.modified()).unwrap()
}

/// The run names each member's launch got (from the logs' command lines).
fn run_names(out: &Path) -> Vec<String> {
    let mut names = Vec::new();
    for e in std::fs::read_dir(out.join("logs")).unwrap().flatten() {
        let log = std::fs::read_to_string(e.path()).unwrap();
        for line in log.lines().filter(|l| l.starts_with("== sweep")) {
            let mut words = line.split_whitespace();
            while let Some(w) = words.by_ref().next() {
                if w == "--run" {
                    names.push(words.next().unwrap().to_string());
                }
            }
        }
    }
    names
}

/// No iceoryx2 file of the run is left (launch removes them when its run ends).
fn assert_no_leftovers(run: &str) {
    let prefix = format!("px_{run}.");
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    assert!(shm.is_empty(), "run {run} left {shm:?} in /dev/shm");
}

/// Processes whose parent is `pid` (not zombies), as (pid, command name).
fn children_of(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let rest: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        if rest.get(1).and_then(|s| s.parse::<u32>().ok()) == Some(pid) && rest[0] != "Z" {
            out.push((p, stat[open + 1..close].to_string()));
        }
    }
    out
}

/// Whether a process with this pid exists (and is not a zombie).
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rfind(')')
                .is_some_and(|i| !s[i + 1..].trim_start().starts_with('Z'))
        })
        .unwrap_or(false)
}

fn launch_child(sweep_pid: u32) -> Option<u32> {
    children_of(sweep_pid)
        .into_iter()
        .find(|(_, name)| name == "launch")
        .map(|(p, _)| p)
}

/// Waits until `cond` holds while the sweep `child` runs; fails with the sweep's output if
/// it ends first or `timeout` passes.
fn wait_until(child: &mut Child, what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        if child.try_wait().expect("try_wait").is_some() || start.elapsed() > timeout {
            let _ = child.kill();
            let mut out = String::new();
            let mut err = String::new();
            use std::io::Read;
            if let Some(o) = child.stdout.as_mut() {
                let _ = o.read_to_string(&mut out);
            }
            if let Some(e) = child.stderr.as_mut() {
                let _ = e.read_to_string(&mut err);
            }
            panic!(
                "waiting for {what}: the sweep ended or {timeout:?} passed ({:?})\nstdout:\n{out}\nstderr:\n{err}",
                child.try_wait()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: plain kill(2) on a pid this test started (or its child).
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

const GRID: [&str; 6] = [
    "--grid",
    "learning_rate=0.0005,0.001",
    "--seeds",
    "1-2",
    "--env-id",
    "CartPole-v1",
];

/// 2 learning rates x 2 seeds on CartPole-v1, two members at a time: results.csv is each
/// run's own summary.json, the plots are PNGs; the same command again reruns nothing; a
/// different specification in the same folder is refused.
#[test]
fn a_grid_sweep_reports_what_each_run_wrote_and_resumes_to_nothing() {
    let _serial = serial();
    let tmp = TempDir::new("grid");
    let out = tmp.path().join("lr");
    let out_s = out.to_str().unwrap();
    let mut args = GRID.to_vec();
    args.extend(["--parallel", "2", "--out", out_s]);
    let o = run(&mut sweep(&args), Duration::from_secs(240));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let rows = results(&out);
    let members: Vec<&str> = rows.iter().map(|r| r["member"].as_str()).collect();
    assert_eq!(
        members,
        ["c0-s1", "c1-s1", "c0-s2", "c1-s2"],
        "{}",
        text(&o)
    );
    assert!(
        rows.iter()
            .all(|r| r["status"] == "finished" && r["attempts"] == "1"),
        "{rows:?}"
    );
    let lrs: Vec<&str> = rows.iter().map(|r| r["learning_rate"].as_str()).collect();
    assert_eq!(lrs, ["0.0005", "0.001", "0.0005", "0.001"]);
    check_rows_against_runs(&out, &rows);
    // Every member had its own run name (two ran at once), and left nothing in shared memory.
    let mut names = run_names(&out);
    assert_eq!(names.len(), 4, "{names:?}");
    names.sort();
    names.dedup();
    assert_eq!(names.len(), 4, "{names:?}");
    for n in &names {
        assert_no_leftovers(n);
    }
    // Plots, the table and the specification.
    for p in ["steps_vs_learning_rate.png", "seconds_vs_learning_rate.png"] {
        assert_eq!(png_size(&out.join(p)), (1000, 600), "{p}");
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("median steps") && stdout.contains("| c1 "),
        "{stdout}"
    );
    let table = std::fs::read_to_string(out.join("table.txt")).unwrap();
    assert!(stdout.contains(table.lines().next().unwrap()), "{table}");
    assert!(std::fs::read_to_string(out.join("sweep.toml"))
        .unwrap()
        .contains("learning_rate = [\"0.0005\", \"0.001\"]"));

    // The same sweep again: everything is finished, nothing reruns.
    let before: Vec<SystemTime> = members
        .iter()
        .map(|m| mtime(&out.join("runs").join(m).join("summary.json")))
        .collect();
    let again = run(&mut sweep(&args), Duration::from_secs(60));
    assert_eq!(again.status.code(), Some(0), "{}", text(&again));
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("4 of 4 members already finished"),
        "{}",
        text(&again)
    );
    let after: Vec<SystemTime> = members
        .iter()
        .map(|m| mtime(&out.join("runs").join(m).join("summary.json")))
        .collect();
    assert_eq!(before, after);
    assert_eq!(results(&out), rows);

    // A different sweep in the same folder is a clear error, and changes nothing.
    let mut other = args.clone();
    other[3] = "1-3";
    let refused = run(&mut sweep(&other), Duration::from_secs(60));
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("holds a different sweep") && err.contains("seeds"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert_eq!(results(&out), rows);
}

/// Ctrl-C after the first member finished: the running member stops, what finished is
/// written, exit 130; the same command again runs only the unfinished members.
#[test]
fn ctrl_c_then_restart_reruns_only_the_unfinished_members() {
    let _serial = serial();
    let tmp = TempDir::new("ctrlc");
    let out = tmp.path().join("lr");
    let out_s = out.to_str().unwrap();
    let mut args = GRID.to_vec();
    args.extend(["--parallel", "1", "--out", out_s]);
    let mut child = sweep(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sweep");
    let pid = child.id();
    let runs = out.join("runs");
    wait_until(
        &mut child,
        "the first member to finish",
        Duration::from_secs(120),
        || finished(&runs.join("c0-s1")),
    );
    // The second member is starting: let it get into its run, then Ctrl-C the sweep.
    wait_until(
        &mut child,
        "the second member to start",
        Duration::from_secs(30),
        || launch_child(pid).is_some(),
    );
    std::thread::sleep(Duration::from_millis(250));
    // The member's processes: its launch, and launch's learner and actors.
    let mut family: Vec<u32> = launch_child(pid).into_iter().collect();
    if let Some(&l) = family.first() {
        family.extend(children_of(l).into_iter().map(|(p, _)| p));
    }
    kill(pid, libc::SIGINT);
    let o = wait(child, Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    // Everything the sweep started has exited.
    for p in &family {
        assert!(
            !alive(*p),
            "process {p} of the interrupted member is still running"
        );
    }
    let rows = results(&out);
    assert_eq!(rows.len(), 4, "{rows:?}");
    let done: Vec<String> = rows
        .iter()
        .filter(|r| r["status"] == "finished")
        .map(|r| r["member"].clone())
        .collect();
    assert!(done.contains(&"c0-s1".to_string()), "{rows:?}");
    // The member that was running when Ctrl-C came was stopped, not finished.
    assert!(
        rows.iter().any(|r| r["status"] == "interrupted"),
        "no member was interrupted: {rows:?}"
    );
    assert!(
        done.len() < 4,
        "the interrupt came after the whole sweep: {rows:?}"
    );
    for r in &rows {
        let s = r["status"].as_str();
        assert!(["finished", "interrupted", "pending"].contains(&s), "{r:?}");
        // What the table says finished is what the run says.
        assert_eq!(s == "finished", finished(&runs.join(&r["member"])), "{r:?}");
    }
    check_rows_against_runs(&out, &rows);
    for n in run_names(&out) {
        assert_no_leftovers(&n);
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("run the same command again to resume"),
        "{stdout}"
    );
    let interrupted: Vec<String> = rows
        .iter()
        .filter(|r| r["status"] == "interrupted")
        .map(|r| r["member"].clone())
        .collect();
    let kept: Vec<(String, SystemTime, String)> = done
        .iter()
        .map(|m| {
            let p = runs.join(m).join("summary.json");
            (m.clone(), mtime(&p), std::fs::read_to_string(&p).unwrap())
        })
        .collect();

    let again = run(&mut sweep(&args), Duration::from_secs(240));
    assert_eq!(again.status.code(), Some(0), "{}", text(&again));
    let stdout = String::from_utf8_lossy(&again.stdout);
    assert!(
        stdout.contains(&format!(
            "{} of 4 members already finished, {} to run",
            done.len(),
            4 - done.len()
        )),
        "{stdout}"
    );
    for (m, t, content) in &kept {
        let p = runs.join(m).join("summary.json");
        assert_eq!(mtime(&p), *t, "{m} was rerun");
        assert_eq!(
            &std::fs::read_to_string(&p).unwrap(),
            content,
            "{m} was rerun"
        );
        // Its log shows one launch only.
        let log = std::fs::read_to_string(out.join("logs").join(format!("{m}.log"))).unwrap();
        assert_eq!(
            log.lines().filter(|l| l.starts_with("== sweep")).count(),
            1,
            "{log}"
        );
    }
    // The interrupted member started over (a new run directory, not launch --resume).
    for m in &interrupted {
        let log = std::fs::read_to_string(out.join("logs").join(format!("{m}.log"))).unwrap();
        let headers: Vec<&str> = log.lines().filter(|l| l.starts_with("== sweep")).collect();
        assert_eq!(headers.len(), 2, "{log}");
        assert!(headers.iter().all(|h| h.contains("--run-dir ")), "{log}");
    }
    let rows = results(&out);
    assert_eq!(rows.len(), 4);
    assert!(rows.iter().all(|r| r["status"] == "finished"), "{rows:?}");
    check_rows_against_runs(&out, &rows);
    for p in ["steps_vs_learning_rate.png", "seconds_vs_learning_rate.png"] {
        png_size(&out.join(p));
    }
}

/// A member whose launch is killed is rerun once; killed again, it is reported as failed
/// (a row with status failed, exit code 1), and the other members still run.
#[test]
fn a_killed_member_is_rerun_once_then_reported_failed() {
    let _serial = serial();
    let tmp = TempDir::new("kill");
    let out = tmp.path().join("k");
    let mut child = sweep(&[
        "--grid",
        "learning_rate=0.001",
        "--seeds",
        "1-3",
        "--parallel",
        "1",
        "--out",
        out.to_str().unwrap(),
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("spawn sweep");
    let pid = child.id();
    // Launches in order: s1 (killed), s1 again (lives), s2 (killed), s2 again (killed), s3.
    let plan = [true, false, true, true];
    let mut seen: Vec<u32> = Vec::new();
    for kill_it in plan {
        wait_until(
            &mut child,
            "the next launch",
            Duration::from_secs(60),
            || launch_child(pid).is_some_and(|p| !seen.contains(&p)),
        );
        let l = launch_child(pid).unwrap();
        seen.push(l);
        if kill_it {
            std::thread::sleep(Duration::from_millis(150));
            kill(l, libc::SIGKILL);
        }
        wait_until(
            &mut child,
            "that launch to end",
            Duration::from_secs(60),
            || launch_child(pid) != Some(l),
        );
    }
    let o = wait(child, Duration::from_secs(120));
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let rows = results(&out);
    let status: Vec<(&str, &str, &str)> = rows
        .iter()
        .map(|r| {
            (
                r["member"].as_str(),
                r["status"].as_str(),
                r["attempts"].as_str(),
            )
        })
        .collect();
    assert_eq!(
        status,
        [
            ("c0-s1", "finished", "2"),
            ("c0-s2", "failed", "2"),
            ("c0-s3", "finished", "1")
        ],
        "{}",
        text(&o)
    );
    assert!(rows[0]["note"].contains("signal 9"), "{rows:?}");
    assert!(
        rows[1]["note"].contains("attempt 2 killed by signal 9"),
        "{rows:?}"
    );
    assert_eq!(rows[1]["env_steps"], "");
    check_rows_against_runs(&out, &rows);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("rerunning it once") && err.contains("reported as failed"),
        "{err}"
    );
    // The failed member counts in its configuration's n.
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("(1 failed)"), "{stdout}");
}

/// Bad input is one line on stderr and exit code 2, before any folder or process exists.
#[test]
fn bad_input_is_one_line_and_exit_2_before_anything_starts() {
    let tmp = TempDir::new("bad");
    let out = tmp.path().join("never");
    let out_s = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["--grid", "learnin_rate=0.001"],
            "did you mean learning_rate",
        ),
        (&["--grid", "learning_rate=fast"], "learning-rate"),
        (
            &["--grid", "learning_rate=0.001,2"],
            "learning_rate must be in (0, 1)",
        ),
        (&["--grid", "batch_size=64,99999"], "batch_size"),
        (
            &[
                "--random",
                "learning_rate=log_uniform:0:1",
                "--samples",
                "2",
            ],
            "log_uniform",
        ),
        (&["--grid", "seed=1,2"], "--seeds"),
        (&["--seeds", "2-1"], "empty"),
        (&["--env-id", "Nope-v0"], "env_id"),
        (&["--grid", "activation=tanh,sigmoid"], "sigmoid"),
    ];
    for (list, expect) in cases {
        let mut args = list.to_vec();
        args.extend(["--out", out_s]);
        let o = run(&mut sweep(&args), Duration::from_secs(30));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{list:?}: {}", text(&o));
        assert_eq!(err.trim().lines().count(), 1, "{list:?}: {err}");
        assert!(
            err.starts_with("sweep: error: ") && err.contains(expect),
            "{list:?}: expected '{expect}' in {err}"
        );
        assert!(!out.exists(), "{list:?} created {}", out.display());
    }
    // Flags sweep does not know are one line too.
    let o = run(
        &mut sweep(&["--grd", "x", "--out", out_s]),
        Duration::from_secs(30),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("'--grd'") && err.contains("'--grid'"), "{err}");
    // A missing launch binary is found before anything starts too.
    let o = run(
        Command::new(env!("CARGO_BIN_EXE_sweep")).args([
            "--launch",
            "/nonexistent/launch",
            "--out",
            out_s,
        ]),
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/launch not found"));
    assert!(!out.exists());
}

/// A random search from a TOML file: --dry-run lists the same members every time (the
/// sampler's seed decides them) and writes nothing; the values stay within their bounds.
#[test]
fn a_random_search_file_draws_the_same_members_every_time() {
    let tmp = TempDir::new("random");
    let file = tmp.path().join("sweep.toml");
    std::fs::write(
        &file,
        r#"
out = "out"
seeds = [1, 2]
[fixed]
env_id = "CartPole-v1"
max_env_steps = 50000
[grid]
ppo_steps = [4, 8]
[random]
samples = 3
seed = 7
learning_rate = { log_uniform = [1e-4, 3e-3] }
"#,
    )
    .unwrap();
    let dry = || {
        let o = run(
            &mut sweep(&["--file", file.to_str().unwrap(), "--dry-run"]),
            Duration::from_secs(30),
        );
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let a = dry();
    assert_eq!(a, dry());
    let commands: Vec<&str> = a.lines().filter(|l| l.contains("--seed=")).collect();
    assert_eq!(commands.len(), 2 * 3 * 2, "{a}");
    for c in &commands {
        assert!(
            c.contains("--env-id=CartPole-v1") && c.contains("--max-env-steps=50000"),
            "{c}"
        );
        let lr: f64 = c
            .split_whitespace()
            .find_map(|w| w.strip_prefix("--learning-rate="))
            .unwrap()
            .parse()
            .unwrap();
        assert!((1e-4..=3e-3).contains(&lr), "{c}");
        assert!(
            c.contains(&format!(
                "--run-dir {}",
                tmp.path().join("out/runs").display()
            )),
            "{c}"
        );
    }
    assert!(!tmp.path().join("out").exists());
    // Another sampler seed draws other values.
    let o = run(
        &mut sweep(&[
            "--file",
            file.to_str().unwrap(),
            "--sampler-seed",
            "8",
            "--dry-run",
        ]),
        Duration::from_secs(30),
    );
    assert_ne!(String::from_utf8_lossy(&o.stdout), a);
}

/// With --resume-interrupted, a member stopped by Ctrl-C continues from its checkpoint
/// (launch --resume): its metrics keep the rows from before the interruption.
#[test]
fn resume_interrupted_continues_a_member_from_its_checkpoint() {
    let _serial = serial();
    let tmp = TempDir::new("resume");
    let out = tmp.path().join("slow");
    let out_s = out.to_str().unwrap();
    // Small learning rates: runs that go on to the step budget, long enough to interrupt.
    let args = [
        "--grid",
        "learning_rate=0.00005,0.0001",
        "--max-env-steps",
        "40960",
        "--parallel",
        "1",
        "--out",
        out_s,
    ];
    let mut child = sweep(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sweep");
    let pid = child.id();
    let second = out.join("runs").join("c1-s1");
    let rows_of = |p: &Path| {
        std::fs::read_to_string(p.join("metrics.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    wait_until(
        &mut child,
        "the second member's third update",
        Duration::from_secs(120),
        || rows_of(&second) >= 3,
    );
    kill(pid, libc::SIGINT);
    let o = wait(child, Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let rows = results(&out);
    assert_eq!(rows[1]["member"], "c1-s1");
    assert_eq!(rows[1]["status"], "interrupted", "{rows:?}");
    assert!(
        second.join("checkpoint").join("state.json").exists(),
        "no checkpoint"
    );
    let metrics = std::fs::read_to_string(second.join("metrics.csv")).unwrap();
    let before: Vec<&str> = metrics.lines().collect();
    assert!(before.len() >= 4, "{metrics}");

    let mut again = args.to_vec();
    again.push("--resume-interrupted");
    let o = run(&mut sweep(&again), Duration::from_secs(240));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let rows = results(&out);
    assert!(rows.iter().all(|r| r["status"] == "finished"), "{rows:?}");
    assert!(rows[1]["note"].contains("continued"), "{rows:?}");
    check_rows_against_runs(&out, &rows);
    let log = std::fs::read_to_string(out.join("logs").join("c1-s1.log")).unwrap();
    let headers: Vec<&str> = log.lines().filter(|l| l.starts_with("== sweep")).collect();
    assert_eq!(headers.len(), 2, "{log}");
    assert!(headers[0].contains("--run-dir "), "{log}");
    assert!(
        headers[1].contains(&format!("--resume {}", second.display())),
        "{log}"
    );
    // The resumed run kept the updates it had done.
    let metrics = std::fs::read_to_string(second.join("metrics.csv")).unwrap();
    let after: Vec<&str> = metrics.lines().collect();
    assert!(after.len() > before.len(), "{metrics}");
    assert_eq!(after[..3], before[..3], "{metrics}");
}
