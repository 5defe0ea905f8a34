//! The checkpoint used from PyTorch: `examples/pytorch/load_policy.py` rebuilds a trained
//! policy in plain PyTorch from `policy.json` and `policy.safetensors` and solves
//! Gymnasium's own CartPole-v1 with it. The first run needs PyPI: `scripts/pytorch-env`
//! creates `.venv/` (gymnasium, numpy, safetensors and what `import torch` loads).

use proxima_tests::*;
use std::process::Command;
use std::time::Duration;

/// Training takes about a second; the first `scripts/pytorch-env` call installs `.venv/`
/// (about a minute on a fast link, ~2.9 GB), later ones only start Python.
const TRAIN_TIMEOUT: Duration = Duration::from_secs(120);
const PYTHON_TIMEOUT: Duration = Duration::from_secs(1200);

/// The `mean return: X` line of the example's output.
fn mean_return(stdout: &str) -> Option<f64> {
    stdout
        .lines()
        .find_map(|l| l.strip_prefix("mean return:"))
        .and_then(|v| v.trim().parse().ok())
}

#[test]
fn pytorch_rebuilds_the_trained_policy_and_solves_gymnasium_cartpole() {
    let dir = TempDir::new("pytorch");
    // Trained to 490 rather than 475: a policy that just reaches 475 on the learner's 100
    // evaluation episodes can fall a few points short on another 100 episodes (the return's
    // standard deviation is about 40, so the mean's is about 4); the margin keeps this
    // test's 475 a check of the loading, not a coin flip.
    let out = run(
        Command::new(bin("launch"))
            .args(["--actors", "1", "--seed", "3", "--reward-threshold", "490"])
            .arg("--run-dir")
            .arg(dir.path()),
        TRAIN_TIMEOUT,
    );
    assert_eq!(
        out.code(),
        Some(0),
        "launch failed:\n{}\n{}",
        out.stdout,
        out.stderr
    );
    let root = workspace_root();
    let out = run(
        Command::new(root.join("scripts/pytorch-env"))
            .arg(root.join("examples/pytorch/load_policy.py"))
            .arg(dir.path().join("checkpoint"))
            .args(["--episodes", "100", "--require-solved"])
            .current_dir(&root),
        PYTHON_TIMEOUT,
    );
    assert_eq!(
        out.code(),
        Some(0),
        "load_policy.py failed:\n{}\n{}",
        out.stdout,
        out.stderr
    );
    let mean = mean_return(&out.stdout)
        .unwrap_or_else(|| panic!("no 'mean return:' line in:\n{}", out.stdout));
    assert!(mean >= 475.0, "mean {mean} < 475:\n{}", out.stdout);
    assert!(
        out.stdout.contains("episodes: 100 on gymnasium"),
        "{}",
        out.stdout
    );
}
