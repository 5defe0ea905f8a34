//! The action-distribution seam proved on a continuous test environment that lives in the
//! test code (`src/bin/point-env.rs`, a point moved to the origin by a 1-D Box action), not
//! in the registry: it trains through the same collector, protocol, learner and actor code
//! as CartPole, in process and with one actor process, served by proxima's own roles.

use proxima_tests::*;
use std::process::Command;
use std::time::Duration;

const RUN_TIMEOUT: Duration = Duration::from_secs(120);

fn point_env() -> Command {
    Command::new(env!("CARGO_BIN_EXE_point-env"))
}

/// In process: the Gaussian policy's greedy return rises from a random policy's (about -25)
/// to the threshold (-3).
#[test]
fn a_continuous_test_environment_learns_in_process() {
    let dir = TempDir::new("point-ip");
    let out = run(
        point_env()
            .args(["learner", "--run", "point-ip", "--in-process", "--quiet"])
            .args(["--env-id", "Point-v0", "--seed", "3"])
            .arg("--run-dir")
            .arg(dir.path()),
        RUN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert!(s["eval_mean_return"].as_f64().unwrap() >= -3.0, "{s}");
    // The first evaluation was below the threshold: either its mean, or it stopped early
    // because the threshold was out of reach (test_complete 0; its mean is then that of the
    // episodes it finished, NaN when none had): the return rose.
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let first: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let (first_test, first_complete): (f64, u8) =
        (first[5].parse().unwrap(), first[7].parse().unwrap());
    assert!(
        first_complete == 0 || first_test < -3.0,
        "already solved at the first update: {first_test} (complete {first_complete})"
    );
}

/// With one actor process, started by `point-env launch` as `point-env actor`: the run
/// solves and leaves nothing behind.
#[test]
fn a_continuous_test_environment_learns_with_an_actor_process() {
    let dir = TempDir::new("point-act");
    let run_name = unique_run("point");
    let out = run(
        point_env()
            .args(["launch", "--actors", "1", "--quiet", "--run", &run_name])
            .args(["--env-id", "Point-v0", "--seed", "5"])
            .arg("--run-dir")
            .arg(dir.path()),
        RUN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert_eq!(s["rejected_rollouts"], 0, "{s}");
    assert_no_leftovers(&run_name);
    // The saved policy is a Gaussian one with its log-std.
    let policy: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("checkpoint").join("policy.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        policy["arch"]["action"]["kind"], "diag_gaussian",
        "{policy}"
    );
    assert!(
        policy["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["name"] == "log_std"),
        "{policy}"
    );
}

/// An unknown role, or none, is a one-line error with exit code 2.
#[test]
fn the_role_program_refuses_unknown_roles() {
    for args in [&["evaluate"][..], &[]] {
        let out = run(point_env().args(args), Duration::from_secs(10));
        assert_eq!(out.code(), Some(2), "{args:?}: {}", out.stderr);
        assert_eq!(out.stderr.trim().lines().count(), 1, "{}", out.stderr);
        assert!(
            out.stderr.contains("launch|learner|actor"),
            "{}",
            out.stderr
        );
    }
}
