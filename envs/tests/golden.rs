//! Golden tests: replay the Gymnasium-recorded `CartPole-v1-*.json` episodes (format in
//! `envs/golden/README.md`) and require bit-exact equality.
//!
//! Folder: `$GOLDEN_DIR` if set, else `envs/golden/` of this repository. A folder without
//! any CartPole-v1 episode is a failure, not a skip.

use std::path::{Path, PathBuf};

use proxima_envs::{Action, CartPole, Env};
use serde::Deserialize;

#[derive(Deserialize, Debug)]
struct Episode {
    env: String,
    max_episode_steps: u32,
    initial_state: [f64; 4],
    initial_obs: [f64; 4],
    steps: Vec<Step>,
}

#[derive(Deserialize, Debug)]
struct Step {
    t: u32,
    state_before: [f64; 4],
    action: i64,
    state_after: [f64; 4],
    obs: [f64; 4],
    reward: f64,
    terminated: bool,
    truncated: bool,
}

const PREFIX: &str = "CartPole-v1-";

fn golden_dir() -> PathBuf {
    match std::env::var_os("GOLDEN_DIR") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("golden"),
    }
}

/// Every `CartPole-v1-*.json` in `dir`, parsed, sorted by file name. Errors if the folder
/// can't be read, a file doesn't parse, or there is no such file at all.
fn load_cartpole_episodes(dir: &Path) -> Result<Vec<(String, Episode)>, String> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| format!("cannot read golden folder {}: {e}", dir.display()))?;
    let mut out = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| format!("reading {}: {e}", dir.display()))?
            .path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_owned();
        if !(name.starts_with(PREFIX) && name.ends_with(".json")) {
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("reading {}: {e}", path.display()))?;
        let ep: Episode =
            serde_json::from_str(&text).map_err(|e| format!("parsing {}: {e}", path.display()))?;
        out.push((name, ep));
    }
    if out.is_empty() {
        return Err(format!(
            "no {PREFIX}*.json golden episode in {} (set GOLDEN_DIR to a folder of recorded episodes)",
            dir.display()
        ));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

fn load() -> Vec<(String, Episode)> {
    load_cartpole_episodes(&golden_dir()).unwrap_or_else(|e| panic!("{e}"))
}

fn bits(s: [f64; 4]) -> [u64; 4] {
    s.map(f64::to_bits)
}

/// The recorded float32 values (printed as f64) as f32, checking that each is exactly an f32.
fn recorded_f32(v: [f64; 4], what: &str) -> [f32; 4] {
    v.map(|x| {
        let f = x as f32;
        assert_eq!(
            (f as f64).to_bits(),
            x.to_bits(),
            "{what}: recorded value {x} is not a float32"
        );
        f
    })
}

#[test]
fn loader_fails_on_folder_without_episodes() {
    let dir =
        std::env::temp_dir().join(format!("proxima-envs-golden-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Another env's file doesn't count.
    std::fs::write(dir.join("Acrobot-v1-seed0.json"), "{}").unwrap();
    let err = load_cartpole_episodes(&dir).unwrap_err();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        err.contains("no CartPole-v1-*.json golden episode"),
        "{err}"
    );
    let missing = load_cartpole_episodes(Path::new("/nonexistent/proxima-golden")).unwrap_err();
    assert!(missing.contains("cannot read golden folder"), "{missing}");
}

#[test]
fn golden_files_are_sane() {
    for (name, ep) in load() {
        assert_eq!(ep.env, "CartPole-v1", "{name}");
        assert_eq!(ep.max_episode_steps, 500, "{name}");
        assert!(!ep.steps.is_empty(), "{name}: no steps");
        for (k, st) in ep.steps.iter().enumerate() {
            assert_eq!(st.t as usize, k + 1, "{name}: step numbering");
        }
        let last = ep.steps.last().unwrap();
        assert!(
            last.terminated || last.truncated,
            "{name}: episode does not end"
        );
    }
}

#[test]
fn golden_one_step_from_each_recorded_state() {
    let mut env = CartPole::new();
    let mut checked = 0;
    for (name, ep) in load() {
        for st in &ep.steps {
            let at = format!("{name} step t={}", st.t);
            env.reset_to(st.state_before);
            let (obs, reward, terminated, _truncated) = env.step_discrete(st.action).unwrap();
            assert_eq!(
                bits(env.state()),
                bits(st.state_after),
                "{at}: state_after {:?} vs recorded {:?}",
                env.state(),
                st.state_after
            );
            assert_eq!(obs, recorded_f32(st.obs, &at), "{at}: obs");
            assert_eq!(reward as f64, st.reward, "{at}: reward");
            assert_eq!(terminated, st.terminated, "{at}: terminated");
            checked += 1;
        }
    }
    assert!(checked > 0);
}

#[test]
fn golden_full_replay() {
    for (name, ep) in load() {
        let mut env = CartPole::new();
        let obs0 = env.reset_to(ep.initial_state);
        assert_eq!(
            obs0,
            recorded_f32(ep.initial_obs, &format!("{name} initial_obs")),
            "{name}: initial_obs"
        );
        assert_eq!(
            obs0,
            ep.initial_state.map(|x| x as f32),
            "{name}: initial_obs vs initial_state"
        );
        let n = ep.steps.len();
        for (k, st) in ep.steps.iter().enumerate() {
            let at = format!("{name} step t={}", st.t);
            assert_eq!(
                bits(env.state()),
                bits(st.state_before),
                "{at}: state_before"
            );
            // Through the trait, like a user would.
            let r = env
                .step(Action::Discrete(st.action))
                .unwrap_or_else(|e| panic!("{at}: {e}"));
            let (obs, reward, terminated, truncated) =
                (r.obs.to_vec(), r.reward, r.terminated, r.truncated);
            assert_eq!(
                bits(env.state()),
                bits(st.state_after),
                "{at}: state_after {:?} vs recorded {:?}",
                env.state(),
                st.state_after
            );
            assert_eq!(obs, recorded_f32(st.obs, &at).to_vec(), "{at}: obs");
            assert_eq!(reward as f64, st.reward, "{at}: reward");
            assert_eq!(terminated, st.terminated, "{at}: terminated");
            assert_eq!(truncated, st.truncated, "{at}: truncated");
            assert_eq!(env.elapsed_steps(), st.t, "{at}: elapsed steps");
            assert_eq!(env.needs_reset(), k + 1 == n, "{at}: episode end");
        }
    }
}
