//! Runs the benchmark binary once with `--quick` sizes: every section works, the JSON has
//! its rows, and no shared-memory file of a benchmark run is left behind. Not a timed test:
//! the numbers are not checked.
//!
//! The time section starts `target/release/launch` (build the binaries first:
//! `cargo build --release --workspace --bins`; `./run test` does); it fails, not skips,
//! when launch is missing.

use std::path::PathBuf;
use std::process::Command;

fn bench() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_proxima-bench"))
}

#[test]
fn every_section_runs_once_with_tiny_sizes() {
    let out = std::env::temp_dir().join(format!("proxima-bench-smoke-{}.json", std::process::id()));
    let launch = bench().with_file_name("launch");
    assert!(
        launch.is_file(),
        "{} is missing: build the binaries first (cargo build --release --workspace --bins)",
        launch.display()
    );
    let child = Command::new(bench())
        .args(["--quick", "--seeds", "1", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let output = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "proxima-bench failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.contains("machine: nproc"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    let rows = json["rows"].as_array().unwrap();
    for section in ["time", "actor", "learner", "floor", "transport", "tunnel"] {
        assert!(
            rows.iter().any(|r| r["section"] == section),
            "no {section} rows in {json}"
        );
    }
    assert!(json["machine"]["nproc"].as_u64().unwrap() >= 1);
    // Transport runs are named bench-<pid>-<k>, k counting from 0.
    for k in 0..32 {
        let run = format!("bench-{pid}-{k}");
        let left = proxima_protocol::leftover_files(&run);
        assert!(left.is_empty(), "{run} left {left:?}");
        // The tunnel section's runs, in both of their domains.
        let run = format!("bt-{}-{k}", pid % 1_000_000);
        for domain in [None, Some("tb")] {
            let root = proxima_protocol::run_root_in(&run, domain);
            assert!(!root.exists(), "{run} left {}", root.display());
        }
    }
}

#[test]
fn sections_are_selectable() {
    let out = std::env::temp_dir().join(format!("proxima-bench-only-{}.json", std::process::id()));
    let output = Command::new(bench())
        .args(["--quick", "--only", "learner", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    let rows = json["rows"].as_array().unwrap();
    assert!(!rows.is_empty());
    assert!(rows.iter().all(|r| r["section"] == "learner"), "{json}");

    let bad = Command::new(bench())
        .args(["--only", "nope"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
}

/// The suite section (not part of the default run): `--only suite --quick` runs
/// `launch --actors 2 --env-id X` once per task with a 2-update budget and writes proxima's
/// rows for all five tasks; without --peers or --suite-peers no SB3 run starts.
#[test]
fn suite_section_runs_every_task_once_with_tiny_budgets() {
    let out = std::env::temp_dir().join(format!("proxima-bench-suite-{}.json", std::process::id()));
    let launch = bench().with_file_name("launch");
    assert!(
        launch.is_file(),
        "{} is missing: build the binaries first (cargo build --release --workspace --bins)",
        launch.display()
    );
    let output = Command::new(bench())
        .args(["--quick", "--only", "suite", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "proxima-bench --only suite failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    let rows = json["rows"].as_array().unwrap();
    assert!(rows.iter().all(|r| r["section"] == "suite"), "{json}");
    for env in [
        "CartPole-v1",
        "Acrobot-v1",
        "MountainCar-v0",
        "MountainCarContinuous-v0",
        "Pendulum-v1",
    ] {
        let solved = rows
            .iter()
            .find(|r| r["case"] == env && r["metric"] == "proxima solved")
            .unwrap_or_else(|| panic!("no proxima row for {env} in {json}"));
        assert_eq!(
            solved["text"].as_str().unwrap().split('/').nth(1),
            Some("1")
        );
        assert!(rows
            .iter()
            .any(|r| r["case"] == env && r["metric"] == "rl-zoo budget (n_timesteps)"));
    }
    assert!(!rows
        .iter()
        .any(|r| r["metric"].as_str().unwrap().starts_with("sb3")));
    // The default run leaves the suite out.
    let help = Command::new(bench()).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("--suite-seeds") && help.contains("--suite-peers"),
        "{help}"
    );
}

/// The sustained section (not part of the default run): `--only sustained --quick` runs
/// `launch --actors 2` on a 20,000-step budget for CartPole and Acrobot and reads the
/// learner's timings back from summary.json: each environment has its rows, the learner's
/// fractions of its time add up, the actors' share of a core lies in [0, 1], and the runs
/// with `--update-threads auto` have their rows and their ratio to one thread.
#[test]
fn sustained_section_reads_the_learners_timings() {
    let out = std::env::temp_dir().join(format!(
        "proxima-bench-sustained-{}.json",
        std::process::id()
    ));
    let output = Command::new(bench())
        .args(["--quick", "--only", "sustained", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "proxima-bench --only sustained failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    let rows = json["rows"].as_array().unwrap();
    assert!(rows.iter().all(|r| r["section"] == "sustained"), "{json}");
    for env in ["CartPole-v1", "Acrobot-v1"] {
        let of = |metric: &str| {
            rows.iter()
                .find(|r| r["case"].as_str().unwrap().starts_with(env) && r["metric"] == metric)
                .unwrap_or_else(|| panic!("no {metric} row for {env} in {json}"))["median"]
                .as_f64()
                .unwrap()
        };
        assert!(of("env steps/s (learner clock)") > 0.0);
        let parts = [
            "learner: updates",
            "learner: building batches",
            "learner: publishing weights",
            "learner: inline evaluation",
        ];
        let busy: f64 = parts.iter().map(|m| of(m)).sum();
        assert!(
            of("learner: updates") > 0.0 && busy <= 1.0,
            "{env}: busy {busy}"
        );
        assert!((busy + of("learner: rest (waiting, receiving, logging)") - 1.0).abs() < 1e-9);
        assert!((0.0..=1.0).contains(&of("actors on a core (CPU / actors × wall)")));
        // The default settings, 1 and auto, each seed with both: auto's ratio to 1 thread.
        let ratio = of("env steps/s, --update-threads auto / 1 update thread (same seed)");
        assert!(ratio.is_finite() && ratio > 0.0, "{env}: ratio {ratio}");
        let auto_case = |r: &&serde_json::Value| {
            r["case"].as_str().unwrap().starts_with(env)
                && r["case"]
                    .as_str()
                    .unwrap()
                    .ends_with("--update-threads auto")
        };
        assert!(
            rows.iter()
                .filter(auto_case)
                .any(|r| r["metric"] == "steps on the main thread while the evaluator played"),
            "{env}: no auto rows in {json}"
        );
    }
}
