//! Reliability: each test starts the real binaries, injects one fault, and checks the
//! promise named in its name and doc comment.

use proxima_tests::*;
use std::process::Command;
use std::time::{Duration, Instant};

const RUN_TIMEOUT: Duration = Duration::from_secs(180);

fn launch(dir: &TempDir, run: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("launch"));
    c.args(["--run", run])
        .arg("--run-dir")
        .arg(dir.path())
        .args(extra);
    c
}

fn actor_pids(launch_pid: u32) -> Vec<u32> {
    children_of(launch_pid)
        .into_iter()
        .filter(|(_, c)| c == "actor")
        .map(|(p, _)| p)
        .collect()
}

fn learner_pid(launch_pid: u32) -> Option<u32> {
    children_of(launch_pid)
        .into_iter()
        .find(|(_, c)| c == "learner")
        .map(|(p, _)| p)
}

/// Fault: actors are SIGKILLed three times at random moments during training.
/// Promise: launch restarts them (saying so), the learner goes on, the run still solves,
/// exits 0, and no iceoryx2 file of the run is left.
#[test]
fn killed_actors_are_restarted_and_the_run_still_solves() {
    let dir = TempDir::new("kact");
    let run = unique_run("kact");
    let child = spawn(&mut launch(
        &dir,
        &run,
        &["--actors", "2", "--seed", "21", "--max-actor-restarts", "5"],
    ));
    let pid = child.id();
    // A small xorshift picks the victims and the moments.
    let mut x = 0x9E37_79B9u32;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        x
    };
    let mut kills = 0;
    let start = Instant::now();
    while kills < 3 && start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(40 + (next() % 120) as u64));
        let actors = actor_pids(pid);
        if actors.is_empty() {
            continue;
        }
        kill(actors[next() as usize % actors.len()], libc::SIGKILL);
        kills += 1;
    }
    let out = wait_with_timeout(child, RUN_TIMEOUT);
    assert!(kills >= 1, "no actor was alive to kill");
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("restarting it"),
        "launch did not report a restart:\n{}",
        out.stderr
    );
    assert_eq!(summary(dir.path())["solved"], true);
    assert_no_leftovers(&run);
}

/// Fault: an actor keeps dying and `--max-actor-restarts 0` allows no restart.
/// Promise: launch gives up clearly (a message naming the actor), stops the learner and
/// exits non-zero, leaving no process and no iceoryx2 file behind.
#[test]
fn an_actor_that_keeps_dying_makes_launch_give_up_clearly() {
    let dir = TempDir::new("giveup");
    let run = unique_run("giveup");
    let child = spawn(&mut launch(
        &dir,
        &run,
        &[
            "--actors",
            "1",
            "--max-actor-restarts",
            "0",
            "--reward-threshold",
            "1e9",
        ],
    ));
    let pid = child.id();
    wait_until("an actor", Duration::from_secs(20), || {
        !actor_pids(pid).is_empty()
    });
    let learner = learner_pid(pid).expect("learner running");
    for a in actor_pids(pid) {
        kill(a, libc::SIGKILL);
    }
    let out = wait_with_timeout(child, Duration::from_secs(30));
    assert_eq!(out.code(), Some(1), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("actor 0 failed") && out.stderr.contains("giving up"),
        "{}",
        out.stderr
    );
    assert!(!alive(learner), "the learner outlived launch");
    assert_no_leftovers(&run);
}

/// Fault: the learner is SIGKILLed once it has written a checkpoint.
/// Promise: launch restarts it from the last checkpoint, the actors (not restarted) pick
/// up the new learner's weights, the run solves; at most `checkpoint_interval` (2)
/// updates are lost, and the metrics continue without a gap or a repeat.
#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_loses_at_most_the_interval() {
    let dir = TempDir::new("klearn");
    let run = unique_run("klearn");
    let child = spawn(&mut launch(
        &dir,
        &run,
        &[
            "--actors",
            "1",
            "--seed",
            "8",
            "--checkpoint-interval",
            "2",
            "--reward-threshold",
            "495",
        ],
    ));
    let pid = child.id();
    let state = dir.path().join("checkpoint").join("state.json");
    wait_until("the first checkpoint", Duration::from_secs(60), || {
        state.exists()
    });
    let actors_before = actor_pids(pid);
    let learner = learner_pid(pid).expect("learner running");
    kill(learner, libc::SIGKILL);
    wait_until("the learner to die", Duration::from_secs(5), || {
        !alive(learner)
    });
    let rows_at_kill = std::fs::read_to_string(dir.path().join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let out = wait_with_timeout(child, RUN_TIMEOUT);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr
            .contains("restarting it from its last checkpoint"),
        "{}",
        out.stderr
    );
    let resumed_at: usize = out
        .stdout
        .lines()
        .find_map(|l| l.strip_prefix("learner: resuming at update "))
        .and_then(|rest| rest.split(',').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no resume line in:\n{}", out.stdout));
    assert!(
        rows_at_kill >= resumed_at && rows_at_kill - resumed_at <= 2,
        "lost {} updates",
        rows_at_kill - resumed_at
    );
    // The actors were not restarted: the same processes served both learners.
    assert!(
        !out.stderr.contains("actor 0 ended"),
        "an actor was restarted:\n{}",
        out.stderr
    );
    assert!(!actors_before.is_empty());
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let updates: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(
        updates,
        (1..=updates.len() as u64).collect::<Vec<_>>(),
        "metrics have a gap or a repeat"
    );
    let s = summary(dir.path());
    assert_eq!(s["solved"], true);
    assert_eq!(s["updates_run"].as_u64().unwrap(), updates.len() as u64);
    assert_no_leftovers(&run);
}

/// Fault: SIGINT (Ctrl-C) to launch in the middle of a run that would not end by itself.
/// Promise: every process stops within 2 seconds, a final checkpoint is saved, the exit
/// code says interrupted (130), and no iceoryx2 file is left.
#[test]
fn ctrl_c_stops_every_process_within_two_seconds_with_a_final_checkpoint() {
    let dir = TempDir::new("sigint");
    let run = unique_run("sigint");
    let child = spawn(&mut launch(
        &dir,
        &run,
        &[
            "--actors",
            "2",
            "--reward-threshold",
            "1e9",
            "--max-env-steps",
            "100000000",
        ],
    ));
    let pid = child.id();
    wait_until("training to start", Duration::from_secs(30), || {
        std::fs::read_to_string(dir.path().join("metrics.csv"))
            .map(|t| t.lines().count() > 3)
            .unwrap_or(false)
    });
    let mut procs = actor_pids(pid);
    procs.extend(learner_pid(pid));
    assert_eq!(procs.len(), 3);
    let t = Instant::now();
    kill(pid, libc::SIGINT);
    let out = wait_with_timeout(child, Duration::from_secs(10));
    let took = t.elapsed();
    assert!(took < Duration::from_secs(2), "shutdown took {took:?}");
    assert!(procs.iter().all(|&p| !alive(p)), "a child outlived launch");
    assert_eq!(out.code(), Some(130), "{}\n{}", out.stdout, out.stderr);
    assert!(
        dir.path().join("checkpoint").join("state.json").exists(),
        "no final checkpoint"
    );
    assert_eq!(summary(dir.path())["stop_reason"], "interrupted");
    assert_no_leftovers(&run);
}

/// Fault: SIGTERM, then a second signal right away.
/// Promise: the second one forces the stop at once (well under the 2 s grace), and still
/// nothing of the run is left in shared memory.
#[test]
fn a_second_signal_forces_the_stop() {
    let dir = TempDir::new("force");
    let run = unique_run("force");
    let child = spawn(&mut launch(
        &dir,
        &run,
        &[
            "--actors",
            "1",
            "--reward-threshold",
            "1e9",
            "--max-env-steps",
            "100000000",
        ],
    ));
    let pid = child.id();
    wait_until("training to start", Duration::from_secs(30), || {
        dir.path().join("metrics.csv").exists()
    });
    let t = Instant::now();
    kill(pid, libc::SIGTERM);
    kill(pid, libc::SIGINT);
    let out = wait_with_timeout(child, Duration::from_secs(10));
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "forced stop took {:?}",
        t.elapsed()
    );
    assert!(
        matches!(out.code(), Some(130) | Some(0) | Some(3)),
        "{:?}\n{}",
        out.code(),
        out.stderr
    );
    assert_no_leftovers(&run);
}

/// Fault: a run crashed (every process SIGKILLed), leaving its shared memory behind.
/// Promise: a new run with the same name cleans the stale resources and runs normally.
#[test]
fn a_run_with_the_name_of_a_crashed_one_cleans_up_and_starts() {
    let run = unique_run("stale");
    let dir1 = TempDir::new("stale1");
    let l = spawn(
        Command::new(bin("learner"))
            .args(["--run", &run, "--actors", "1", "--quiet"])
            .arg("--run-dir")
            .arg(dir1.path()),
    );
    let a = spawn(Command::new(bin("actor")).args(["--run", &run, "--quiet"]));
    wait_until("the crashed run's files", Duration::from_secs(20), || {
        proxima_protocol::leftover_files(&run).len() > 10
    });
    kill(a.id(), libc::SIGKILL);
    kill(l.id(), libc::SIGKILL);
    let _ = wait_with_timeout(a, Duration::from_secs(5));
    let _ = wait_with_timeout(l, Duration::from_secs(5));
    assert!(
        !proxima_protocol::leftover_files(&run).is_empty(),
        "the crash left nothing to clean"
    );
    let dir2 = TempDir::new("stale2");
    let out = proxima_tests::run(
        &mut launch(&dir2, &run, &["--actors", "1", "--seed", "6", "--quiet"]),
        RUN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert_eq!(summary(dir2.path())["solved"], true);
    assert_no_leftovers(&run);
}

/// Fault: bad arguments and bad configuration.
/// Promise: each gets an error naming the problem and a non-zero exit, before any
/// process or file (the run directory) is created.
#[test]
fn bad_arguments_and_configuration_fail_before_anything_is_created() {
    let tmp = TempDir::new("badargs");
    let bad_toml = tmp.path().join("bad.toml");
    std::fs::write(&bad_toml, "learnin_rate = 0.1\n").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--learning-rate=-0.001".into()], "learning_rate"),
        (vec!["--epsilon".into(), "1.5".into()], "epsilon"),
        (vec!["--batch-size".into(), "100000".into()], "batch_size"),
        (vec!["--actors".into(), "0".into()], "--actors"),
        (vec!["--run".into(), "no spaces allowed".into()], "run name"),
        (vec!["--env-id".into(), "Pong-v5".into()], "env_id"),
        (
            vec!["--config".into(), bad_toml.display().to_string()],
            "learnin_rate",
        ),
        (
            vec!["--config".into(), "/nonexistent/x.toml".into()],
            "cannot read config file",
        ),
        (
            vec!["--learning-rate".into(), "fast".into()],
            "--learning-rate",
        ),
    ];
    // A GPU device with the CPU-only libtorch that CI installs: a bad argument, found before
    // anything starts (with a CUDA build and a GPU, the device is fine).
    let mut cases = cases;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    if root.join(".libtorch/.installed-cpu").exists() {
        cases.push((vec!["--device".into(), "cuda".into()], "CPU-only build"));
    }
    for (i, (args, needle)) in cases.iter().enumerate() {
        let run_dir = tmp.path().join(format!("run{i}"));
        let out = run(
            Command::new(bin("launch"))
                .args(args)
                .arg("--run-dir")
                .arg(&run_dir),
            Duration::from_secs(20),
        );
        assert!(
            matches!(out.code(), Some(c) if c != 0),
            "{args:?} was accepted"
        );
        let first = out.stderr.lines().next().unwrap_or("");
        assert!(
            first.contains("error"),
            "{args:?}: first line is not an error: {}",
            out.stderr
        );
        assert!(
            out.stderr.contains(needle),
            "{args:?}: the message does not name '{needle}': {}",
            out.stderr
        );
        assert!(!run_dir.exists(), "{args:?} created the run directory");
    }
}

/// Fault: another user (`nobody`) starts an actor against a running run.
/// Promise: it can neither read the weights nor inject rollouts: it fails to open the
/// run, the learner receives nothing from it; the run's shared memory and files are
/// readable and writable by their own user only.
#[test]
fn another_user_can_neither_read_the_weights_nor_inject_rollouts() {
    if unsafe { libc::geteuid() } != 0 {
        panic!("this test switches to user nobody and must run as root (as CI does)");
    }
    let dir = TempDir::new("perm");
    let run = unique_run("perm");
    let l = spawn(
        Command::new(bin("learner"))
            .args([
                "--run",
                &run,
                "--actors",
                "1",
                "--quiet",
                "--max-seconds",
                "4",
            ])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    wait_until("the learner's files", Duration::from_secs(20), || {
        proxima_protocol::leftover_files(&run).len() > 5
    });
    use std::os::unix::fs::PermissionsExt;
    // Every file is its owner's alone, and the run's folder cannot even be entered by others.
    for f in proxima_protocol::leftover_files(&run) {
        if let Ok(m) = std::fs::symlink_metadata(&f) {
            if !m.is_dir() {
                assert_eq!(
                    m.permissions().mode() & 0o077,
                    0,
                    "{} is open to others: {:o}",
                    f.display(),
                    m.permissions().mode()
                );
            }
        }
    }
    let root = std::fs::metadata(proxima_protocol::run_root(&run))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(
        root & 0o077,
        0,
        "the run's iceoryx2 root is open to others: {root:o}"
    );
    let out = proxima_tests::run(
        Command::new("setpriv")
            .args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
            .arg(bin("actor"))
            .args(["--run", &run, "--learner-timeout", "2"]),
        Duration::from_secs(20),
    );
    assert_ne!(out.code(), Some(0), "nobody's actor ran: {}", out.stderr);
    let lo = wait_with_timeout(l, Duration::from_secs(30));
    assert_eq!(lo.code(), Some(3), "{}", lo.stderr);
    let s = summary(dir.path());
    assert_eq!(
        s["env_steps"], 0,
        "the learner trained on rollouts of another user: {s}"
    );
    let mode = std::fs::metadata(dir.path().join("checkpoint").join("policy.safetensors"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(
        mode & 0o077,
        0,
        "the checkpoint is readable by others: {mode:o}"
    );
    // The learner, the run's only process, removed its files as it left.
    assert_no_leftovers(&run);
}

/// Kinds of malformed rollouts the flood below sends, in turn.
const KINDS: u64 = 15;

/// Fault: a process opens the run's rollout service and publishes thousands of malformed
/// rollouts while the run trains: NaN and infinite values, out-of-range and fractional
/// actions, unknown actor ids, future policy versions, a wrong protocol version, random
/// header bytes, rollouts of the wrong shape and length, finite but absurd values
/// (log-probs of -1000 and -3e38, a reward of 1e38, an observation of 1e30, an episode
/// return of 1.2e37) and stale rollouts.
/// Promise: the learner never panics, never restarts and never trains on them, counts
/// each rejection, counts no step of them, and the run still solves.
#[test]
fn malformed_rollouts_are_rejected_counted_and_the_run_still_solves() {
    let dir = TempDir::new("garbage");
    let run = unique_run("garbage");
    // launch first: it refuses to start a run that another live process already holds.
    let child = spawn(&mut launch(&dir, &run, &["--actors", "1", "--seed", "13"]));
    wait_until("the run to exist", Duration::from_secs(30), || {
        proxima_protocol::leftover_files(&run).len() > 5
    });
    let node = proxima_protocol::open_node(&run, "garbage-tool").unwrap();
    let good = proxima_protocol::RolloutLayout::new(64, 8, 4, 1).unwrap();
    let wrong = proxima_protocol::RolloutLayout::new(3, 2, 4, 1).unwrap();
    let mut pubs = [
        proxima_protocol::RolloutPublisher::new(&node, good).unwrap(),
        proxima_protocol::RolloutPublisher::new(&node, wrong).unwrap(),
    ];
    let mut spec_sub = proxima_protocol::RunSpecSubscriber::new(&node).unwrap();
    // The learner's newest weights version, so that the rollouts whose fault only the
    // behavior check can see are not dropped as stale first.
    let mut weights_sub = proxima_protocol::WeightsSubscriber::new(&node).unwrap();
    let mut weights = vec![0f32; 1];
    let mut newest: Option<u64> = None;
    // Learn the learner's incarnation from its spec, so that each fault below is the only
    // thing wrong with its rollout.
    let mut incarnation = 0;
    wait_until("the run spec", Duration::from_secs(30), || {
        if let Ok(Some(spec)) = spec_sub.latest() {
            incarnation = spec.learner_start_unix_ms;
        }
        incarnation != 0
    });
    let mut x = 0x1234_5678_9abc_def0u64;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut sent = 0u64;
    let mut child = Some(child);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        if let Some(c) = child.as_mut() {
            if c.try_wait().unwrap().is_some() {
                break;
            }
        }
        if weights.len() == 1 {
            if let Ok(Some(spec)) = spec_sub.latest() {
                weights = vec![0f32; spec.num_params as usize];
            }
        }
        if let Ok(Some(v)) = weights_sub.receive_newer(newest, &mut weights) {
            newest = Some(v);
        }
        for _ in 0..20 {
            // Every kind in turn, so each reaches the learner whatever it drains.
            let kind = sent % KINDS;
            let p = &mut pubs[(kind == 8) as usize];
            let mut loan = p.loan_full().unwrap();
            {
                let s = loan.sections_mut();
                s.observations.fill(0.01);
                s.actions.fill(1.0);
                s.behavior_log_probs.fill(-0.69);
                s.behavior_values.fill(0.5);
                s.rewards.fill(1.0);
                s.terminated.fill(0.0);
                s.truncated.fill(0.0);
                s.final_observations.fill(0.0);
                match kind {
                    0 => s.rewards[rnd() as usize % s.rewards.len()] = f32::NAN,
                    1 => s.observations[rnd() as usize % s.observations.len()] = f32::INFINITY,
                    2 => s.actions[rnd() as usize % s.actions.len()] = 7.0,
                    3 => s.actions[0] = 0.5,
                    4 => s.terminated[3] = 0.3,
                    // Finite but absurd: structurally valid, impossible for the policy
                    // that acted or for CartPole.
                    9 => {
                        s.behavior_log_probs[rnd() as usize % s.behavior_log_probs.len()] = -1000.0
                    }
                    10 => s.behavior_log_probs[0] = -3e38,
                    11 => s.rewards[rnd() as usize % s.rewards.len()] = 1e38,
                    12 => s.observations[rnd() as usize % s.observations.len()] = 1e30,
                    13 => {
                        s.terminated[0] = 1.0;
                        s.final_observations[..4].fill(0.01);
                    }
                    _ => {}
                }
            }
            let _ = if kind == 13 {
                loan.set_episodes([(1.2e37f32, 5.0f32)].into_iter())
            } else {
                loan.set_episodes(std::iter::empty())
            };
            let h = loan.header_mut();
            h.seq = sent;
            h.actor_id = if kind == 5 {
                1000 + (rnd() % 1000) as u32
            } else {
                0
            };
            h.policy_version = match kind {
                6 => 1_000_000 + rnd() % 1000,
                9 | 10 => newest.unwrap_or(0),
                _ => 0,
            };
            if kind == 7 {
                // Random bytes in every header field.
                h.protocol_version = rnd() as u32;
                h.actor_id = rnd() as u32;
                h.seq = rnd();
                h.policy_version = rnd();
                h.num_steps = rnd() as u32;
                h.num_envs = rnd() as u32;
                h.obs_dim = rnd() as u32;
                h.num_episodes = rnd() as u32;
                h.learner_start_unix_ms = rnd();
            } else {
                h.learner_start_unix_ms = incarnation;
            }
            let _ = loan.send();
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let out = wait_with_timeout(child.take().unwrap(), RUN_TIMEOUT);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    assert!(
        !out.stderr.contains("restarting it"),
        "the learner had to be restarted:\n{}",
        out.stderr
    );
    let s = summary(dir.path());
    assert_eq!(s["solved"], true);
    assert_eq!(s["learner_restarts"], 0, "{s}");
    // Only rollouts that were trained on count: every update's batch is the same number of
    // steps, so the step count is exactly updates times that (stale and rejected ones add
    // nothing).
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let first_row_steps: u64 = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        s["updates_run"].as_u64().unwrap() * first_row_steps,
        s["env_steps_run"].as_u64().unwrap(),
        "{s}"
    );
    assert!(
        s["stale_rollouts"].as_u64().unwrap() > 0,
        "no stale rollout was counted: {s}"
    );
    // The final policy scores as a solved one on fresh episodes (nothing absurd trained in).
    assert!(s["eval_mean_return"].as_f64().unwrap() >= 475.0, "{s}");
    let rejected = s["rejected_rollouts"].as_u64().unwrap();
    assert!(sent >= 1000, "only {sent} malformed rollouts were sent");
    assert!(
        rejected > 0 && rejected <= sent,
        "{rejected} of {sent} malformed rollouts were rejected"
    );
    // Each kind of fault was caught for what it is: the learner's final counts name them all.
    let counts = out
        .stdout
        .lines()
        .find(|l| l.contains("rollouts rejected"))
        .unwrap_or_else(|| panic!("no rejection counts in:\n{}", out.stdout));
    for reason in [
        "non_finite",
        "action_out_of_range",
        "non_integer_action",
        "bad_flag",
        "unknown_actor",
        "future_policy_version",
        "wrong_protocol_version",
        "wrong_shape",
        "behavior_mismatch",
        "reward_out_of_range",
        "observation_out_of_range",
        "episode_return_out_of_range",
    ] {
        assert!(
            counts.contains(reason),
            "no '{reason}' rejection in: {counts}"
        );
    }
    assert!(
        out.stderr.contains("rejected a rollout"),
        "rejections were not logged:\n{}",
        out.stderr
    );
    // Rate-limited: far fewer log lines than rejections.
    let lines = out
        .stderr
        .lines()
        .filter(|l| l.contains("rejected a rollout"))
        .count() as u64;
    assert!(
        lines < rejected / 4 + 20,
        "{lines} log lines for {rejected} rejections"
    );
    // The flooding test process is one of the run's processes: it leaves the run as every
    // proxima process does, and whoever leaves last removes the run's files.
    drop((pubs, spec_sub, weights_sub));
    drop(node);
    proxima_protocol::leave_run(&run).unwrap();
    assert_no_leftovers(&run);
}
