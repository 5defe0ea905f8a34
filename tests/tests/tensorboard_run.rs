//! A run's TensorBoard files read back by TensorBoard's own reader (the `tensorboard`
//! Python package's EventAccumulator, through `tensorboard/tests/read_tensorboard.py`):
//! every documented tag, with the steps and values of metrics.csv, for a fresh run and
//! after it was resumed (no gap, no duplicate step).
//!
//! The Python is `$PROXIMA_PYTHON`, else the project's `.venv/` (`./run test` makes it with
//! `scripts/pytorch-env`, which installs tensorboard); without either the test fails.

use proxima_tests::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const RUN_TIMEOUT: Duration = Duration::from_secs(120);

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("PROXIMA_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = workspace_root().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "no Python with tensorboard: set PROXIMA_PYTHON or create {} with scripts/pytorch-env -c pass",
        venv.display()
    );
    venv
}

/// Tag -> [(step, value)] as TensorBoard reads the folder.
fn tensorboard_scalars(dir: &Path) -> BTreeMap<String, Vec<(u64, f32)>> {
    let script = workspace_root().join("tensorboard/tests/read_tensorboard.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(dir)
        .output()
        .expect("runs the TensorBoard reader");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let folder = json
        .as_object()
        .unwrap()
        .values()
        .next()
        .expect("one folder")
        .clone();
    folder["scalars"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(tag, points)| {
            let points = points
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    (
                        p[0].as_u64().unwrap(),
                        f32::from_bits(p[2].as_u64().unwrap() as u32),
                    )
                })
                .collect();
            (tag.clone(), points)
        })
        .collect()
}

/// metrics.csv as column name -> values (as written).
fn metrics(dir: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: BTreeMap<String, Vec<f64>> = header.iter().map(|h| (h.clone(), vec![])).collect();
    for line in lines {
        for (h, v) in header.iter().zip(line.split(',')) {
            cols.get_mut(h).unwrap().push(v.parse().unwrap());
        }
    }
    cols
}

/// Every documented tag against its metrics.csv column: same steps (env_steps), same
/// values to the precision the CSV prints.
fn assert_matches_metrics(dir: &Path) {
    let tb = tensorboard_scalars(&dir.join("tensorboard"));
    let csv = metrics(dir);
    let steps: Vec<u64> = csv["env_steps"].iter().map(|&s| s as u64).collect();
    let pairs = [
        ("rollout/ep_rew_mean", "train_return_mean", 5e-4),
        ("train/policy_gradient_loss", "policy_loss", 5e-6),
        ("train/value_loss", "value_loss", 5e-6),
        ("train/approx_kl", "approx_kl", 5e-6),
        ("train/clip_fraction", "clip_fraction", 5e-6),
        ("train/explained_variance", "explained_variance", 5e-6),
        ("train/n_epochs", "epochs", 0.0),
        ("time/iterations", "update", 0.0),
        ("time/time_elapsed", "wall_seconds", 5e-5),
        ("rollout/rejected_rollouts", "rejected_rollouts", 0.0),
    ];
    for (tag, column, precision) in pairs {
        let points = tb
            .get(tag)
            .unwrap_or_else(|| panic!("no tag {tag}; tags: {:?}", tb.keys()));
        let tb_steps: Vec<u64> = points.iter().map(|p| p.0).collect();
        assert_eq!(tb_steps, steps, "{tag}: steps differ from metrics.csv");
        for ((_, v), want) in points.iter().zip(&csv[column]) {
            let tol = precision + 1e-6 * want.abs();
            assert!(
                (*v as f64 - want).abs() <= tol,
                "{tag}: {v} against {column} {want}"
            );
        }
    }
    assert!(tb.contains_key("train/entropy_loss") && tb.contains_key("time/fps"));
}

#[test]
fn tensorboard_files_match_metrics_for_a_fresh_and_a_resumed_run() {
    let dir = TempDir::new("tb");
    // An unreachable threshold: the run stops on its budget, then is resumed for more.
    let first = run(
        Command::new(bin("launch"))
            .args(["--actors", "1", "--quiet", "--seed", "7"])
            .args(["--reward-threshold", "1000", "--max-env-steps", "6144"])
            .arg("--run-dir")
            .arg(dir.path()),
        RUN_TIMEOUT,
    );
    assert_eq!(first.code(), Some(3), "{}\n{}", first.stdout, first.stderr);
    assert_matches_metrics(dir.path());
    let rows_before = metrics(dir.path())["update"].len();
    let second = run(
        Command::new(bin("launch"))
            .args(["--actors", "1", "--quiet", "--max-env-steps", "12288"])
            .arg("--resume")
            .arg(dir.path()),
        RUN_TIMEOUT,
    );
    assert_eq!(
        second.code(),
        Some(3),
        "{}\n{}",
        second.stdout,
        second.stderr
    );
    let csv = metrics(dir.path());
    assert!(
        csv["update"].len() > rows_before,
        "the resume added no update"
    );
    // Steps strictly increase across the resume: no duplicate, no gap in the updates.
    assert!(csv["env_steps"].windows(2).all(|w| w[0] < w[1]));
    assert!(csv["update"]
        .iter()
        .enumerate()
        .all(|(i, &u)| u as usize == i + 1));
    assert_matches_metrics(dir.path());
}
