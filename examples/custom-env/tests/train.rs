//! The example trains from a clone by the README's route: its own program, proxima's roles.

use std::process::Command;

#[test]
fn corridor_trains_with_launch_and_two_actors() {
    let dir = std::env::temp_dir().join(format!("proxima-corridor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_custom-env"))
        .args([
            "launch",
            "--actors",
            "2",
            "--quiet",
            "--env-id",
            "Corridor-v0",
        ])
        .args([
            "--seed",
            "3",
            "--run",
            &format!("corr{}", std::process::id()),
        ])
        .arg("--run-dir")
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["solved"], true, "{summary}");
    assert!(
        summary["eval_mean_return"].as_f64().unwrap() >= -10.0,
        "{summary}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
