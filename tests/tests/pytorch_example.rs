//! The checkpoint used from PyTorch: `examples/pytorch/load_policy.py` rebuilds a trained
//! policy in plain PyTorch from `policy.json` and `policy.safetensors` (the README's
//! description of the format) and solves Gymnasium's own environment with it: CartPole-v1
//! (categorical), and MountainCarContinuous-v0 and Pendulum-v1 (diagonal Gaussian, greedy =
//! the mean clipped to the box, observations normalised by the saved statistics). The first
//! run needs PyPI: `scripts/pytorch-env` creates `.venv/` (gymnasium, numpy, safetensors and
//! what `import torch` loads).

use proxima_tests::*;
use std::process::Command;
use std::time::Duration;

/// Training takes about a second (Pendulum-v1 to -180: ~60-70k steps, ~6 s; a fallback seed
/// up to 500k steps, ~60 s); the first `scripts/pytorch-env` call installs `.venv/` (about
/// a minute on a fast link, ~2.9 GB), later ones only start Python.
const TRAIN_TIMEOUT: Duration = Duration::from_secs(300);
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

/// `launch --actors 2 --env-id ENV --seed SEED [extra]` into `dir`: true when it solved
/// (exit 0), false when it stopped on its budget unsolved (exit 3); panics otherwise.
fn train(env_id: &str, seed: u32, extra: &[&str], dir: &std::path::Path) -> bool {
    let out = run(
        Command::new(bin("launch"))
            .args([
                "--actors",
                "2",
                "--env-id",
                env_id,
                "--seed",
                &seed.to_string(),
            ])
            .args(extra)
            .arg("--run-dir")
            .arg(dir),
        TRAIN_TIMEOUT,
    );
    match out.code() {
        Some(0) => true,
        Some(3) => false,
        _ => panic!(
            "launch {env_id} --seed {seed} failed:\n{}\n{}",
            out.stdout, out.stderr
        ),
    }
}

/// `load_policy.py CHECKPOINT args...`: its exit code and output.
fn load_policy(checkpoint: &std::path::Path, args: &[&str]) -> Output {
    let root = workspace_root();
    run(
        Command::new(root.join("scripts/pytorch-env"))
            .arg(root.join("examples/pytorch/load_policy.py"))
            .arg(checkpoint)
            .args(args)
            .current_dir(&root),
        PYTHON_TIMEOUT,
    )
}

/// The policy line says what was rebuilt: a Gaussian head and the normaliser.
fn assert_gaussian_normalised(out: &Output) {
    assert!(
        out.stdout
            .contains("diagonal Gaussian over 1 dimensions, observations normalised"),
        "{}",
        out.stdout
    );
}

/// MountainCarContinuous-v0 (a Gaussian policy with observation normalisation, the fast
/// preset solves it in ~10k steps): the PyTorch rebuild averages >= 90 on Gymnasium's own
/// environment, and the same policy without its saved statistics does not (so the test
/// would catch a loader that forgot them: the velocity is ~30 times smaller than what the
/// network was trained on). `evaluate --json --gif` on the same checkpoint: one JSON object
/// with every field, the GIF written.
#[test]
fn pytorch_rebuilds_a_normalised_gaussian_policy_and_solves_gymnasium_mountain_car_continuous() {
    let dir = TempDir::new("pt-mcc");
    assert!(
        train("MountainCarContinuous-v0", 21, &[], dir.path()),
        "not solved"
    );
    let checkpoint = dir.path().join("checkpoint");
    let out = load_policy(&checkpoint, &["--episodes", "100", "--require-solved"]);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert_gaussian_normalised(&out);
    assert!(
        out.stdout.contains("episodes: 100 on gymnasium"),
        "{}",
        out.stdout
    );
    let mean = mean_return(&out.stdout).expect("a mean return line");
    assert!(mean >= 90.0, "mean {mean} < 90:\n{}", out.stdout);
    // Without the statistics: far from solved.
    let out = load_policy(
        &checkpoint,
        &["--episodes", "10", "--without-normalization"],
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let unnormalised = mean_return(&out.stdout).expect("a mean return line");
    assert!(unnormalised < 90.0, "{}", out.stdout);

    // evaluate --json: one object on stdout, nothing else.
    let gif = dir.path().join("episode.gif");
    let out = run(
        Command::new(bin("evaluate"))
            .arg("--checkpoint")
            .arg(dir.path())
            .args(["--episodes", "20", "--seed", "7", "--json", "--gif"])
            .arg(&gif),
        Duration::from_secs(60),
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert_eq!(out.stdout.trim().lines().count(), 1, "{}", out.stdout);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert_eq!(v["env_id"], "MountainCarContinuous-v0", "{v}");
    assert_eq!(v["checkpoint"], checkpoint.to_str().unwrap(), "{v}");
    assert_eq!(v["episodes"], 20, "{v}");
    let seeds: Vec<u64> = (7..27).collect();
    assert_eq!(v["seeds"], serde_json::json!(seeds), "{v}");
    assert_eq!(v["returns"].as_array().unwrap().len(), 20, "{v}");
    assert!(v["mean"].as_f64().unwrap() >= 90.0, "{v}");
    for k in ["std", "min", "max"] {
        assert!(v[k].is_number(), "{k}: {v}");
    }
    assert_eq!(v["arch"]["normalize_observations"], true, "{v}");
    assert_eq!(v["gif"]["seed"], 7, "{v}");
    assert!(v["gif"]["steps"].as_u64().unwrap() > 0, "{v}");
    let bytes = std::fs::read(&gif).unwrap();
    assert!(bytes.starts_with(b"GIF89a"), "not a GIF");
}

/// `evaluate --checkpoint DIR --episodes N --seed SEED --json`: the mean return.
fn proxima_mean(dir: &std::path::Path, episodes: u32, seed: u64) -> f64 {
    let out = run(
        Command::new(bin("evaluate"))
            .arg("--checkpoint")
            .arg(dir)
            .args([
                "--episodes",
                &episodes.to_string(),
                "--seed",
                &seed.to_string(),
            ])
            .arg("--json"),
        Duration::from_secs(120),
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    v["mean"].as_f64().unwrap()
}

/// Pendulum-v1 (Gaussian, normalised observations and rewards), trained by the real launch
/// (synchronous, so a seed gives the same policy every time): the PyTorch rebuild averages
/// >= -200 (proxima's threshold) over 2000 of Gymnasium's own episodes.
///
/// How the policy is chosen. Pendulum's returns spread widely (standard deviation 115-160:
/// a swing-up from hanging costs far more than a start near the top) and a run stops at the
/// first evaluation above its threshold, so the policy's true mean lies below what the run
/// reported: of seven runs solved at -200 (seeds 22, 24-29) four averaged -204 to -211 over
/// 5000 fresh episodes. So the run trains to -180 and the policy must average >= -190 over
/// 5000 of proxima's own episodes (`evaluate --json`) before PyTorch plays it; 2000
/// Gymnasium episodes then put the mean's standard deviation near 3.5. Synchronous seed 25
/// does so here in 71,680 steps with the gamma-0.95 preset (6 s; 5000-episode mean -179.5,
/// Gymnasium's 2000 -179.7; seeds 26 and 27: 57,344 and 59,392 steps, -164.6 and -178.6);
/// seeds 26 and 27 are the fallbacks should a change of the learner move seed 25's run
/// (synchronous seeds 22 and 24 did not reach -180 in 500k steps at gamma 0.9). The test
/// checks the loading; the suite's solve rates are measured elsewhere.
#[test]
fn pytorch_rebuilds_a_normalised_gaussian_policy_and_solves_gymnasium_pendulum() {
    let dir = TempDir::new("pt-pend");
    let seeds = [25, 26, 27];
    let mut tried = Vec::new();
    let chosen = seeds.iter().copied().find(|&seed| {
        let run_dir = dir.path().join(format!("seed-{seed}"));
        let solved = train(
            "Pendulum-v1",
            seed,
            &[
                "--reward-threshold=-180",
                "--synchronous",
                "true",
                "--max-policy-lag",
                "0",
            ],
            &run_dir,
        );
        let mean = solved.then(|| proxima_mean(&run_dir, 5000, 100_000));
        tried.push((seed, mean));
        mean.is_some_and(|m| m >= -190.0)
    });
    let seed = chosen.unwrap_or_else(|| {
        panic!("no seed gave a policy averaging -190 (seed, 5000-episode mean): {tried:?}")
    });
    let checkpoint = dir.path().join(format!("seed-{seed}")).join("checkpoint");
    let out = load_policy(&checkpoint, &["--episodes", "2000", "--require-solved"]);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert_gaussian_normalised(&out);
    assert!(
        out.stdout.contains("solved (mean >= -200): yes"),
        "{}",
        out.stdout
    );
    let mean = mean_return(&out.stdout).expect("a mean return line");
    eprintln!(
        "Pendulum-v1 trained with seed {seed} ({tried:?}); in PyTorch on Gymnasium:\n{}",
        out.stdout
    );
    assert!(mean >= -200.0, "mean {mean} < -200:\n{}", out.stdout);
}
