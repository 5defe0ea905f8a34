//! End-to-end tests of a run across hosts: two iceoryx2 domains of one machine stand for two
//! hosts (the learner's host in the default domain, the other one with `PROXIMA_DOMAIN`), each
//! with its own bridge, Zenoh over 127.0.0.1 on a port picked free for the test. The real
//! `launch --listen` and `launch --join` start everything.

use proxima_tests::*;
use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

const RUN_TIMEOUT: Duration = Duration::from_secs(150);

/// A TCP port free right now on 127.0.0.1.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().unwrap().port()
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// What a run leaves in one domain: `/dev/shm/px_<run>[+<domain>].*` and its root.
fn leftovers_in(run: &str, domain: Option<&str>) -> Vec<PathBuf> {
    let prefix = proxima_protocol::shm_prefix_in(run, domain);
    let mut out: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    let root = proxima_protocol::run_root_in(run, domain);
    if root.exists() {
        out.push(root);
    }
    out
}

fn assert_clean(run: &str, domain: Option<&str>) {
    let left = leftovers_in(run, domain);
    assert!(
        left.is_empty(),
        "run {run} (domain {domain:?}) left files: {left:?}"
    );
}

/// Removes what a SIGKILLed host left (a relaunch on that host would do it too).
fn remove_in(run: &str, domain: Option<&str>) {
    for p in leftovers_in(run, domain) {
        if p.is_dir() {
            let _ = std::fs::remove_dir_all(&p);
        } else {
            let _ = std::fs::remove_file(&p);
        }
    }
}

fn learner_host(run: &str, dir: &TempDir, port: u16, local: u32, remote: u32) -> Command {
    let mut c = Command::new(bin("launch"));
    c.args(["--run", run, "--actors", &local.to_string()])
        .args(["--listen", &endpoint(port)])
        .args(["--remote-actors", &remote.to_string()])
        .arg("--run-dir")
        .arg(dir.path())
        .env_remove(proxima_protocol::DOMAIN_ENV);
    c
}

fn other_host(run: &str, domain: &str, port: u16, actors: u32) -> Command {
    let mut c = Command::new(bin("launch"));
    c.args(["--run", run, "--join", &endpoint(port)])
        .args(["--actors", &actors.to_string()])
        .args(["--host", domain])
        .env(proxima_protocol::DOMAIN_ENV, domain);
    c
}

fn hosts_of(dir: &TempDir) -> Vec<serde_json::Value> {
    summary(dir.path())["hosts"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

fn host_row<'a>(hosts: &'a [serde_json::Value], name: &str) -> &'a serde_json::Value {
    hosts
        .iter()
        .find(|h| h["host"] == name)
        .unwrap_or_else(|| panic!("no host {name} in {hosts:?}"))
}

/// Pids of the bridges of `run` started with `flag` (`--listen` or `--join`).
fn bridge_pids(run: &str, flag: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_bridge = args.first().is_some_and(|a| a.ends_with("/bridge"));
        if is_bridge
            && args.iter().any(|a| a == run)
            && args.iter().any(|a| a == flag)
            && alive(pid)
        {
            out.push(pid);
        }
    }
    out
}

/// Waits for `n` rows in metrics.csv; fails at once, with its output, when `learner` (the
/// learner host's launch) ends first.
fn wait_for_rows(dir: &TempDir, n: usize, timeout: Duration, learner: &mut Option<Child>) {
    let start = Instant::now();
    while metrics_rows(dir.path()) < n {
        if let Some(c) = learner.as_mut() {
            if c.try_wait().ok().flatten().is_some() {
                let out = wait_with_timeout(learner.take().unwrap(), Duration::from_secs(5));
                panic!(
                    "the learner's host ended before {n} updates ({} rows):\n{}\n{}",
                    metrics_rows(dir.path()),
                    out.stdout,
                    out.stderr
                );
            }
        }
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {n} metrics rows ({} so far)",
            metrics_rows(dir.path())
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Hyperparameters of a run that trains on (it does not solve) until its update budget.
const LONG_RUN: [&str; 6] = [
    "--learning-rate",
    "0.0000001",
    "--max-env-steps",
    "50000000",
    "--max-updates",
    "",
];

fn long_run(c: &mut Command, updates: u32) -> &mut Command {
    let mut args = LONG_RUN.map(String::from);
    args[5] = updates.to_string();
    c.args(args)
}

/// Only remote actors: the learner's host runs none of its own; two actors of the other
/// host train CartPole-v1 to solved through the bridges; both sides exit 0, summary.json says
/// that host's two actors delivered everything, and no file of either domain remains.
#[test]
fn remote_actors_alone_solve_cartpole() {
    let dir = TempDir::new("brem");
    let run = unique_run("brem");
    let port = free_port();
    let learner = spawn(learner_host(&run, &dir, port, 0, 2).args(["--seed", "21"]));
    let remote = spawn(&mut other_host(&run, "hostb", port, 2));
    let l = wait_with_timeout(learner, RUN_TIMEOUT);
    let r = wait_with_timeout(remote, RUN_TIMEOUT);
    assert_eq!(
        l.code(),
        Some(0),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert_eq!(r.code(), Some(0), "other host:\n{}\n{}", r.stdout, r.stderr);
    assert!(
        l.stdout.contains("Reached reward threshold"),
        "{}",
        l.stdout
    );
    assert!(l.stderr.contains("host 'hostb' joined"), "{}", l.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert_eq!(
        s["rejected_rollouts"]["total"].as_u64().unwrap_or(0),
        0,
        "{s}"
    );
    let hosts = hosts_of(&dir);
    let b = host_row(&hosts, "hostb");
    assert_eq!(b["actors"], 2, "{b}");
    assert_eq!(b["actors_contributed"], 2, "{b}");
    assert!(b["rollouts"].as_u64().unwrap() > 0, "{b}");
    assert_clean(&run, None);
    assert_clean(&run, Some("hostb"));
}

/// One local actor plus two of another host: all three contribute, the run solves.
#[test]
fn local_and_remote_actors_solve_cartpole_together() {
    let dir = TempDir::new("bmix");
    let run = unique_run("bmix");
    let port = free_port();
    let learner = spawn(learner_host(&run, &dir, port, 1, 2).args(["--seed", "22"]));
    let remote = spawn(&mut other_host(&run, "hostc", port, 2));
    let l = wait_with_timeout(learner, RUN_TIMEOUT);
    let r = wait_with_timeout(remote, RUN_TIMEOUT);
    assert_eq!(
        l.code(),
        Some(0),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert_eq!(r.code(), Some(0), "other host:\n{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("actors 1..3"), "{}", r.stdout);
    let hosts = hosts_of(&dir);
    assert_eq!(hosts.len(), 2, "{hosts:?}");
    let local = hosts.iter().find(|h| h["learner_host"] == true).unwrap();
    assert_eq!(local["actors_contributed"], 1, "{local}");
    assert_eq!(
        host_row(&hosts, "hostc")["actors_contributed"],
        2,
        "{hosts:?}"
    );
    assert_eq!(summary(dir.path())["solved"], true);
    assert_clean(&run, None);
    assert_clean(&run, Some("hostc"));
}

/// A bridge SIGKILLed on either side is restarted by its launch and the run goes on: with
/// remote actors only, every update after the kill came through the restarted bridges.
#[test]
fn killed_bridges_are_restarted_and_the_run_goes_on() {
    let dir = TempDir::new("bkill");
    let run = unique_run("bkill");
    let port = free_port();
    let mut learner = Some(spawn(long_run(
        &mut learner_host(&run, &dir, port, 0, 2),
        400,
    )));
    let remote = spawn(&mut other_host(&run, "hostd", port, 2));
    wait_for_rows(&dir, 20, Duration::from_secs(60), &mut learner);
    let pids = bridge_pids(&run, "--listen");
    assert_eq!(pids.len(), 1, "{pids:?}");
    kill(pids[0], libc::SIGKILL);
    let after = metrics_rows(dir.path());
    wait_for_rows(&dir, after + 20, Duration::from_secs(60), &mut learner);
    let pids = bridge_pids(&run, "--join");
    assert_eq!(pids.len(), 1, "{pids:?}");
    kill(pids[0], libc::SIGKILL);
    let after = metrics_rows(dir.path());
    wait_for_rows(&dir, after + 20, Duration::from_secs(60), &mut learner);
    let l = wait_with_timeout(learner.unwrap(), RUN_TIMEOUT);
    let r = wait_with_timeout(remote, RUN_TIMEOUT);
    // 3: the update budget was spent (it was not meant to solve).
    assert_eq!(
        l.code(),
        Some(3),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert_eq!(r.code(), Some(0), "other host:\n{}\n{}", r.stdout, r.stderr);
    assert!(
        l.stderr.contains("the bridge ended (signal 9)"),
        "{}",
        l.stderr
    );
    assert!(
        r.stderr.contains("the bridge ended (signal 9)"),
        "{}",
        r.stderr
    );
    assert_eq!(summary(dir.path())["updates"], 400);
    assert_clean(&run, None);
    assert_clean(&run, Some("hostd"));
}

fn kill_tree(pid: u32) {
    for (child, _) in children_of(pid) {
        kill(child, libc::SIGKILL);
    }
    kill(pid, libc::SIGKILL);
}

/// Every process of the other host SIGKILLed at once: the learner's host says that host
/// left and trains on with its own actors to the end of its budget. (Here its own actors can
/// fill a batch alone; the next test is the case where they cannot.)
#[test]
fn a_vanished_host_leaves_the_learner_training_with_the_others() {
    let dir = TempDir::new("bgone");
    let run = unique_run("bgone");
    let port = free_port();
    let mut learner = Some(spawn(long_run(
        &mut learner_host(&run, &dir, port, 2, 1),
        300,
    )));
    let remote = spawn(&mut other_host(&run, "hoste", port, 1));
    wait_for_rows(&dir, 30, Duration::from_secs(60), &mut learner);
    kill_tree(remote.id());
    let r = wait_with_timeout(remote, Duration::from_secs(10));
    assert_eq!(r.code(), None, "killed");
    let l = wait_with_timeout(learner.unwrap(), RUN_TIMEOUT);
    assert_eq!(
        l.code(),
        Some(3),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert!(
        l.stderr.contains("host 'hoste' left"),
        "learner's host:\n{}",
        l.stderr
    );
    assert_eq!(summary(dir.path())["updates"], 300);
    assert_clean(&run, None);
    remove_in(&run, Some("hoste"));
}

/// A synchronous run whose local actor cannot fill a batch alone (each actor publishes one
/// rollout per version, the batch needs two): the other host is SIGKILLed, and the learner,
/// after a quiet spell, asks the local actor for another rollout of each version (refills),
/// says so, and trains to the end of its budget. Before refills this run hung until its
/// stall deadline.
#[test]
fn a_vanished_host_whose_share_the_others_cannot_fill_is_made_up_by_refills() {
    let dir = TempDir::new("brefill");
    let run = unique_run("brefill");
    let port = free_port();
    let mut cmd = learner_host(&run, &dir, port, 1, 1);
    long_run(&mut cmd, 20).args(["--synchronous", "true"]);
    let mut learner = Some(spawn(&mut cmd));
    let remote = spawn(&mut other_host(&run, "hostg", port, 1));
    wait_for_rows(&dir, 5, Duration::from_secs(60), &mut learner);
    kill_tree(remote.id());
    let _ = wait_with_timeout(remote, Duration::from_secs(10));
    let l = wait_with_timeout(learner.unwrap(), RUN_TIMEOUT);
    assert_eq!(
        l.code(),
        Some(3),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert!(
        l.stderr.contains("asked the actors for more"),
        "{}",
        l.stderr
    );
    let s = summary(dir.path());
    assert_eq!(s["updates"], 20, "{s}");
    assert!(s["refills"].as_u64().unwrap() >= 1, "{s}");
    assert_clean(&run, None);
    // The other host was SIGKILLed whole: nothing of it is left to clean its domain.
    remove_in(&run, Some("hostg"));
}

/// With no actor of its own, a learner whose only other host vanished stops on the stall
/// deadline with a clear message, instead of waiting for ever.
#[test]
fn a_learner_left_without_actors_stops_on_its_deadline() {
    let dir = TempDir::new("bstall");
    let run = unique_run("bstall");
    let port = free_port();
    let mut cmd = learner_host(&run, &dir, port, 0, 1);
    long_run(&mut cmd, 100_000).args(["--stall-timeout", "4"]);
    let mut learner = Some(spawn(&mut cmd));
    let remote = spawn(&mut other_host(&run, "hostf", port, 1));
    wait_for_rows(&dir, 10, Duration::from_secs(60), &mut learner);
    let killed_at = Instant::now();
    kill_tree(remote.id());
    let _ = wait_with_timeout(remote, Duration::from_secs(10));
    let l = wait_with_timeout(learner.unwrap(), RUN_TIMEOUT);
    assert_eq!(
        l.code(),
        Some(1),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert!(l.stderr.contains("no update for 4 s"), "{}", l.stderr);
    assert!(killed_at.elapsed() < Duration::from_secs(30));
    assert!(dir.path().join("checkpoint").join("state.json").exists());
    assert_clean(&run, None);
    remove_in(&run, Some("hostf"));
}

/// A host started with another run name is refused with a message naming both runs (exit
/// 2), the learner's host logs the refusal, and the run, trained by its local actor, solves
/// with nothing from that host.
#[test]
fn a_host_of_another_run_is_refused() {
    let dir = TempDir::new("bwrong");
    let run = unique_run("bwrong");
    let port = free_port();
    let learner = spawn(learner_host(&run, &dir, port, 1, 1).args(["--seed", "23"]));
    let other_run = unique_run("other");
    let wrong = run_cmd_timeout(&mut other_host(&other_run, "hostg", port, 1));
    assert_eq!(wrong.code(), Some(2), "{}\n{}", wrong.stdout, wrong.stderr);
    assert!(
        wrong.stderr.contains(&format!("serves run '{run}'"))
            && wrong
                .stderr
                .contains(&format!("started for run '{other_run}'")),
        "{}",
        wrong.stderr
    );
    // The learner waits for its remote actor; let the right host join and finish the run.
    let right = spawn(&mut other_host(&run, "hosth", port, 1));
    let l = wait_with_timeout(learner, RUN_TIMEOUT);
    let r = wait_with_timeout(right, RUN_TIMEOUT);
    assert_eq!(l.code(), Some(0), "{}\n{}", l.stdout, l.stderr);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
    assert!(
        l.stderr.contains("refused host 'hostg'"),
        "learner's host:\n{}",
        l.stderr
    );
    let hosts = hosts_of(&dir);
    assert!(hosts.iter().all(|h| h["host"] != "hostg"), "{hosts:?}");
    assert_clean(&run, None);
    assert_clean(&other_run, Some("hostg"));
    assert_clean(&run, Some("hosth"));
}

fn run_cmd_timeout(cmd: &mut Command) -> Output {
    run(cmd, Duration::from_secs(60))
}

/// Ctrl-C on the learner's host (SIGINT to its launch) stops the other host too: the
/// learner's stop crosses the bridges, that host's actors exit, its launch ends with 0; the
/// learner's host ends with 130, its checkpoint kept.
#[test]
fn ctrl_c_on_the_learner_host_stops_the_other_hosts() {
    let dir = TempDir::new("bintr");
    let run = unique_run("bintr");
    let port = free_port();
    let mut learner = Some(spawn(long_run(
        &mut learner_host(&run, &dir, port, 1, 2),
        100_000,
    )));
    let remote = spawn(&mut other_host(&run, "hosti", port, 2));
    wait_for_rows(&dir, 20, Duration::from_secs(60), &mut learner);
    let learner = learner.unwrap();
    kill(learner.id(), libc::SIGINT);
    let l = wait_with_timeout(learner, Duration::from_secs(30));
    let r = wait_with_timeout(remote, Duration::from_secs(30));
    assert_eq!(
        l.code(),
        Some(130),
        "learner's host:\n{}\n{}",
        l.stdout,
        l.stderr
    );
    assert_eq!(r.code(), Some(0), "other host:\n{}\n{}", r.stdout, r.stderr);
    assert!(dir.path().join("checkpoint").join("state.json").exists());
    assert_clean(&run, None);
    assert_clean(&run, Some("hosti"));
}

/// A throwaway certificate authority with a certificate for the learner's host (localhost,
/// 127.0.0.1) and one for a joining host, made with the `openssl` command.
fn make_certificates(dir: &std::path::Path) {
    let sh = |args: &str| {
        let out = Command::new("sh")
            .arg("-c")
            .arg(args)
            .current_dir(dir)
            .output()
            .expect("sh");
        assert!(
            out.status.success(),
            "{args}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let key = "openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out";
    sh(&format!("{key} ca.key"));
    sh("openssl req -x509 -new -key ca.key -days 2 -subj /CN=proxima-test-ca -out ca.pem");
    for (name, san) in [
        ("learner", "subjectAltName=DNS:localhost,IP:127.0.0.1"),
        ("joiner", "subjectAltName=DNS:joiner"),
    ] {
        sh(&format!("{key} {name}.key"));
        sh(&format!(
            "openssl req -new -key {name}.key -subj /CN={name} -out {name}.csr"
        ));
        sh(&format!(
            "printf '{san}\\n' > {name}.ext && openssl x509 -req -in {name}.csr -CA ca.pem -CAkey ca.key \
             -CAcreateserial -days 2 -extfile {name}.ext -out {name}.pem"
        ));
    }
}

/// Mutual TLS between the hosts: with every certificate in place the remote actors solve
/// CartPole-v1; a joining host without a client certificate gets no connection at all and
/// gives up on its deadline.
#[test]
fn mutual_tls_admits_only_hosts_with_a_certificate() {
    if Command::new("openssl").arg("version").output().is_err() {
        panic!("this test needs the openssl command to make its certificates");
    }
    let certs = TempDir::new("certs");
    make_certificates(certs.path());
    let c = |f: &str| certs.path().join(f);
    let dir = TempDir::new("btls");
    let run = unique_run("btls");
    let port = free_port();
    let tls_ep = format!("tls/localhost:{port}");
    let mut learner_cmd = Command::new(bin("launch"));
    learner_cmd
        .args(["--run", &run, "--actors", "0", "--remote-actors", "2"])
        .args(["--listen", &tls_ep, "--mtls", "--seed", "24"])
        .arg("--tls-cert")
        .arg(c("learner.pem"))
        .arg("--tls-key")
        .arg(c("learner.key"))
        .arg("--tls-ca")
        .arg(c("ca.pem"))
        .arg("--run-dir")
        .arg(dir.path())
        .env_remove(proxima_protocol::DOMAIN_ENV);
    let learner = spawn(&mut learner_cmd);
    // No client certificate: the learner's host closes the connection during the handshake.
    let no_cert = proxima_tests::run(
        Command::new(bin("launch"))
            .args(["--run", &run, "--join", &tls_ep, "--actors", "2"])
            .args(["--host", "nocert", "--mtls", "--learner-timeout", "4"])
            .arg("--tls-ca")
            .arg(c("ca.pem"))
            .env(proxima_protocol::DOMAIN_ENV, "nocert"),
        Duration::from_secs(60),
    );
    assert_ne!(
        no_cert.code(),
        Some(0),
        "{}\n{}",
        no_cert.stdout,
        no_cert.stderr
    );
    assert!(
        no_cert.stderr.contains("certificate")
            || no_cert.stderr.contains("no learner's host answered"),
        "{}",
        no_cert.stderr
    );
    let remote = spawn(
        Command::new(bin("launch"))
            .args(["--run", &run, "--join", &tls_ep, "--actors", "2"])
            .args(["--host", "hostj", "--mtls"])
            .arg("--tls-ca")
            .arg(c("ca.pem"))
            .arg("--tls-cert")
            .arg(c("joiner.pem"))
            .arg("--tls-key")
            .arg(c("joiner.key"))
            .env(proxima_protocol::DOMAIN_ENV, "hostj"),
    );
    let l = wait_with_timeout(learner, RUN_TIMEOUT);
    let r = wait_with_timeout(remote, RUN_TIMEOUT);
    assert_eq!(l.code(), Some(0), "{}\n{}", l.stdout, l.stderr);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
    assert_eq!(summary(dir.path())["solved"], true);
    assert_eq!(host_row(&hosts_of(&dir), "hostj")["actors_contributed"], 2);
    assert_clean(&run, None);
    assert_clean(&run, Some("hostj"));
    assert_clean(&run, Some("nocert"));
}

/// Two network namespaces joined by a veth pair, made (and removed) by this test, with
/// addresses of their own (10.231.N.1 and .2); `None` when they cannot be made here (not
/// root, no `ip`).
struct Netns {
    a: String,
    b: String,
    addr_a: String,
}

impl Netns {
    fn create() -> Option<Netns> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return None;
        }
        let n = std::process::id() % 200 + 20;
        let (a, b) = (format!("pxta{n}"), format!("pxtb{n}"));
        let (va, vb) = (format!("pxva{n}"), format!("pxvb{n}"));
        let addr_a = format!("10.231.{n}.1");
        let ns = Netns {
            a: a.clone(),
            b: b.clone(),
            addr_a: addr_a.clone(),
        };
        let ip = |args: &[&str]| {
            Command::new("ip")
                .args(args)
                .output()
                .map(|o| o.status.success())
                .unwrap_or(false)
        };
        let _ = ip(&["netns", "del", &a]);
        let _ = ip(&["netns", "del", &b]);
        let ok = ip(&["netns", "add", &a])
            && ip(&["netns", "add", &b])
            && ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])
            && ip(&["link", "set", &va, "netns", &a])
            && ip(&["link", "set", &vb, "netns", &b])
            && ip(&["-n", &a, "addr", "add", &format!("{addr_a}/30"), "dev", &va])
            && ip(&[
                "-n",
                &b,
                "addr",
                "add",
                &format!("10.231.{n}.2/30"),
                "dev",
                &vb,
            ])
            && ip(&["-n", &a, "link", "set", &va, "up"])
            && ip(&["-n", &b, "link", "set", &vb, "up"])
            && ip(&["-n", &a, "link", "set", "lo", "up"])
            && ip(&["-n", &b, "link", "set", "lo", "up"]);
        // Dropping `ns` removes whatever was made.
        ok.then_some(ns)
    }

    fn exec(&self, ns: &str, program: &std::path::Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]).arg(program);
        c
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).output();
        }
    }
}

/// The same run across two network namespaces joined by a veth pair (root only; the test
/// makes and removes them): one local and two remote actors solve CartPole-v1, the other host
/// reaching the learner's only at the learner namespace's own address.
#[test]
fn a_run_across_two_network_namespaces_solves_cartpole() {
    let Some(ns) = Netns::create() else {
        eprintln!("skipped: network namespaces cannot be made here (needs root and `ip netns`)");
        return;
    };
    let dir = TempDir::new("bnetns");
    let run = unique_run("bnetns");
    let ep = format!("tcp/{}:7447", ns.addr_a);
    let mut l = ns.exec(&ns.a, &bin("launch"));
    l.args(["--run", &run, "--actors", "1", "--remote-actors", "2"])
        .args(["--listen", &ep, "--seed", "25"])
        .arg("--run-dir")
        .arg(dir.path())
        .env_remove(proxima_protocol::DOMAIN_ENV);
    let learner = spawn(&mut l);
    let mut r = ns.exec(&ns.b, &bin("launch"));
    r.args([
        "--run", &run, "--join", &ep, "--actors", "2", "--host", "nsb",
    ])
    .env(proxima_protocol::DOMAIN_ENV, "nsb");
    let remote = spawn(&mut r);
    let l = wait_with_timeout(learner, RUN_TIMEOUT);
    let r = wait_with_timeout(remote, RUN_TIMEOUT);
    assert_eq!(l.code(), Some(0), "{}\n{}", l.stdout, l.stderr);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
    assert_eq!(summary(dir.path())["solved"], true);
    assert_eq!(host_row(&hosts_of(&dir), "nsb")["actors_contributed"], 2);
    assert_clean(&run, None);
    assert_clean(&run, Some("nsb"));
    drop(ns);
}

/// A host that joins a run already under way gets the newest weights (the learner's bridge
/// resends them) and its actor contributes; the learner's host prints every host's share.
#[test]
fn a_host_joining_late_gets_the_newest_weights_and_contributes() {
    let dir = TempDir::new("blate");
    let run = unique_run("blate");
    let port = free_port();
    let mut learner = Some(spawn(long_run(
        &mut learner_host(&run, &dir, port, 2, 1),
        500,
    )));
    wait_for_rows(&dir, 40, Duration::from_secs(60), &mut learner);
    let remote = spawn(&mut other_host(&run, "hostk", port, 1));
    let l = wait_with_timeout(learner.unwrap(), RUN_TIMEOUT);
    let r = wait_with_timeout(remote, RUN_TIMEOUT);
    assert_eq!(l.code(), Some(3), "{}\n{}", l.stdout, l.stderr);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.stdout, r.stderr);
    let k = host_row(&hosts_of(&dir), "hostk").clone();
    assert_eq!(k["actors_contributed"], 1, "{k}");
    assert!(k["rollouts"].as_u64().unwrap() > 0, "{k}");
    assert!(
        l.stdout.contains("contributions by host:") && l.stdout.contains("'hostk' 1/1 actors"),
        "{}",
        l.stdout
    );
    assert_clean(&run, None);
    assert_clean(&run, Some("hostk"));
}
