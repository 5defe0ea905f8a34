//! Shared by the golden tests (`tests/golden*.rs`): loading the Gymnasium-recorded episodes
//! (format in `envs/golden/README.md`) and the two checks, one-step and full replay, with
//! bit-exact equality. Each test file implements [`Golden`] for its environment and calls
//! the generic checks.
//!
//! Folder: `$GOLDEN_DIR` if set, else `envs/golden/` of this repository. A folder without
//! any episode of the environment is a failure, not a skip.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use proxima_envs::{Action, ActionScalar, Env, EnvError};
use serde::Deserialize;

#[derive(Deserialize, Debug)]
pub struct Episode {
    pub env: String,
    pub max_episode_steps: u32,
    pub initial_state: Vec<f64>,
    pub initial_obs: Vec<f64>,
    /// How Box actions were given to Gymnasium's `step`: `"float32"` or `"float64"` (numpy
    /// arrays of that dtype) or `"list"` (Python floats). Absent in the committed files,
    /// which were recorded with lists (see `envs/golden/README.md`).
    #[serde(default)]
    pub action_type: Option<String>,
    pub steps: Vec<Step>,
}

impl Episode {
    /// `action_type`, `"list"` when absent.
    pub fn action_type(&self) -> &str {
        self.action_type.as_deref().unwrap_or("list")
    }
}

/// A recorded action as the env under test takes it.
#[derive(Debug, Clone, PartialEq)]
pub enum GoldenAction {
    Discrete(i64),
    /// Each component typed as Gymnasium received it.
    Box(Vec<ActionScalar>),
}

impl GoldenAction {
    pub fn discrete(&self, what: &str) -> i64 {
        match self {
            GoldenAction::Discrete(a) => *a,
            GoldenAction::Box(v) => panic!("{what}: continuous action {v:?} for a Discrete space"),
        }
    }

    /// The one component of a one-dimensional Box action.
    pub fn scalar(&self, what: &str) -> ActionScalar {
        match self {
            GoldenAction::Box(v) if v.len() == 1 => v[0],
            other => panic!("{what}: expected a one-component Box action, got {other:?}"),
        }
    }
}

/// The recorded action typed by the episode's `action_type`.
pub fn golden_action(ep: &Episode, a: &RecordedAction, what: &str) -> GoldenAction {
    match a {
        RecordedAction::Discrete(d) => GoldenAction::Discrete(*d),
        RecordedAction::Continuous(v) => GoldenAction::Box(match ep.action_type() {
            "float32" => recorded_f32(v, what)
                .into_iter()
                .map(ActionScalar::F32)
                .collect(),
            "float64" => v.iter().map(|&x| ActionScalar::F64(x)).collect(),
            "list" => v.iter().map(|&x| ActionScalar::PyFloat(x)).collect(),
            other => panic!("{what}: unknown action_type {other:?}"),
        }),
    }
}

/// An int for Discrete spaces, a list of float32 values (printed as f64) for Box spaces.
#[derive(Deserialize, Debug, Clone)]
#[serde(untagged)]
pub enum RecordedAction {
    Discrete(i64),
    Continuous(Vec<f64>),
}

#[derive(Deserialize, Debug)]
pub struct Step {
    pub t: u32,
    pub state_before: Vec<f64>,
    pub action: RecordedAction,
    pub state_after: Vec<f64>,
    pub obs: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
}

/// What one step gives: `(obs, reward, terminated, truncated)`.
pub type Outcome = (Vec<f32>, f64, bool, bool);

/// An environment under golden test.
pub trait Golden: Env + Sized {
    const ID: &'static str;
    fn fresh() -> Self;
    /// Puts the env in the recorded state right after reset; returns the observation.
    fn reset_to_initial(&mut self, state: &[f64]) -> Vec<f32>;
    /// Puts the env in `state_before` of step `t` (1-based; `t == 1` is the reset state).
    fn set_state_before(&mut self, state: &[f64], t: u32);
    /// One step with the inherent method that takes every recorded action as Gymnasium
    /// took it (discrete: `step_discrete`; continuous: `step_unbounded`, typed).
    fn step_inherent(&mut self, action: &GoldenAction) -> Result<Outcome, EnvError>;
    fn state(&self) -> Vec<f64>;
    fn elapsed_steps(&self) -> u32;
    fn needs_reset(&self) -> bool;
}

pub fn golden_dir() -> PathBuf {
    match std::env::var_os("GOLDEN_DIR") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("golden"),
    }
}

/// Every `<env_id>-*.json` in `dir`, parsed, sorted by file name. Errors if the folder
/// can't be read, a file doesn't parse, or there is no such file at all.
pub fn load_episodes(dir: &Path, env_id: &str) -> Result<Vec<(String, Episode)>, String> {
    let prefix = format!("{env_id}-");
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
        if !(name.starts_with(&prefix) && name.ends_with(".json")) {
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
            "no {prefix}*.json golden episode in {} (set GOLDEN_DIR to a folder of recorded episodes)",
            dir.display()
        ));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

pub fn load(env_id: &str) -> Vec<(String, Episode)> {
    load_episodes(&golden_dir(), env_id).unwrap_or_else(|e| panic!("{e}"))
}

pub fn bits(s: &[f64]) -> Vec<u64> {
    s.iter().map(|v| v.to_bits()).collect()
}

pub fn bits32(s: &[f32]) -> Vec<u32> {
    s.iter().map(|v| v.to_bits()).collect()
}

/// The recorded float32 values (printed as f64) as f32, checking that each is exactly an f32.
pub fn recorded_f32(v: &[f64], what: &str) -> Vec<f32> {
    v.iter()
        .map(|&x| {
            let f = x as f32;
            assert_eq!(
                (f as f64).to_bits(),
                x.to_bits(),
                "{what}: recorded value {x} is not a float32"
            );
            f
        })
        .collect()
}

/// The loader refuses a folder without episodes of `env_id` (another env's file doesn't
/// count) and a folder that doesn't exist.
pub fn check_loader_fails_without_episodes(env_id: &str) {
    let dir = std::env::temp_dir().join(format!(
        "proxima-envs-golden-empty-{env_id}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let other = if env_id == "CartPole-v1" {
        "Acrobot-v1"
    } else {
        "CartPole-v1"
    };
    std::fs::write(dir.join(format!("{other}-seed0.json")), "{}").unwrap();
    let err = load_episodes(&dir, env_id).unwrap_err();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        err.contains(&format!("no {env_id}-*.json golden episode")),
        "{err}"
    );
    let missing = load_episodes(Path::new("/nonexistent/proxima-golden"), env_id).unwrap_err();
    assert!(missing.contains("cannot read golden folder"), "{missing}");
}

/// Each file is one well-formed episode of `E` with `E`'s time limit.
pub fn check_files_are_sane<E: Golden>() {
    let env = E::fresh();
    let spec = env.spec();
    for (name, ep) in load(E::ID) {
        assert_eq!(ep.env, E::ID, "{name}");
        assert_eq!(ep.max_episode_steps, spec.max_episode_steps, "{name}");
        assert_eq!(ep.initial_obs.len(), spec.observation_space.dim(), "{name}");
        assert!(!ep.steps.is_empty(), "{name}: no steps");
        let n = ep.steps.len();
        for (k, st) in ep.steps.iter().enumerate() {
            assert_eq!(st.t as usize, k + 1, "{name}: step numbering");
            assert_eq!(st.state_before.len(), ep.initial_state.len(), "{name}");
            assert_eq!(st.state_after.len(), ep.initial_state.len(), "{name}");
            let ends = st.terminated || st.truncated;
            assert_eq!(ends, k + 1 == n, "{name} t={}: episode end", st.t);
            if k > 0 {
                assert_eq!(
                    bits(&st.state_before),
                    bits(&ep.steps[k - 1].state_after),
                    "{name} t={}: state_before is the previous state_after",
                    st.t
                );
            }
        }
        assert_eq!(
            bits(&ep.steps[0].state_before),
            bits(&ep.initial_state),
            "{name}"
        );
    }
}

fn assert_outcome(at: &str, st: &Step, state: &[f64], got: &Outcome) {
    let (obs, reward, terminated, _) = got;
    assert_eq!(
        bits(state),
        bits(&st.state_after),
        "{at}: state_after {state:?} vs recorded {:?}",
        st.state_after
    );
    assert_eq!(
        bits32(obs),
        bits32(&recorded_f32(&st.obs, at)),
        "{at}: obs {obs:?} vs recorded {:?}",
        st.obs
    );
    assert_eq!(
        reward.to_bits(),
        st.reward.to_bits(),
        "{at}: reward {reward:?} vs recorded {:?}",
        st.reward
    );
    assert_eq!(*terminated, st.terminated, "{at}: terminated");
}

/// One-step check: from every `state_before`, one step with `action` gives `state_after`,
/// `obs`, `reward` and `terminated` exactly as recorded. Returns (episodes, steps) checked.
pub fn check_one_step<E: Golden>() -> (usize, usize) {
    let mut env = E::fresh();
    let (mut episodes, mut checked) = (0, 0);
    for (name, ep) in load(E::ID) {
        for st in &ep.steps {
            let at = format!("{name} step t={}", st.t);
            env.set_state_before(&st.state_before, st.t);
            let got = env
                .step_inherent(&golden_action(&ep, &st.action, &at))
                .unwrap_or_else(|e| panic!("{at}: {e}"));
            assert_outcome(&at, st, &env.state(), &got);
            checked += 1;
        }
        episodes += 1;
    }
    assert!(checked > 0);
    eprintln!(
        "{}: one-step check, {checked} steps of {episodes} episodes matched exactly ({})",
        E::ID,
        golden_dir().display()
    );
    (episodes, checked)
}

/// Replay check: from `initial_state`, the recorded actions in order give every recorded
/// `state_after`, `obs`, `reward`, `terminated` and `truncated`, to the last step. Steps go
/// through the [`Env`] trait where it can take the action (discrete actions; float32 Box
/// actions in the action space); a float32 action outside the space must be refused by the
/// trait (changing nothing) and goes to the inherent step, as do actions of other types
/// (float64 arrays, lists), which the trait's `f32` cannot express. Returns
/// `(episodes, steps, steps through the inherent step)`.
pub fn check_replay<E: Golden>() -> (usize, usize, usize) {
    let (mut episodes, mut steps, mut inherent) = (0, 0, 0);
    for (name, ep) in load(E::ID) {
        let mut env = E::fresh();
        let obs0 = env.reset_to_initial(&ep.initial_state);
        assert_eq!(
            bits32(&obs0),
            bits32(&recorded_f32(
                &ep.initial_obs,
                &format!("{name} initial_obs")
            )),
            "{name}: initial_obs {obs0:?} vs recorded {:?}",
            ep.initial_obs
        );
        let n = ep.steps.len();
        let space = env.spec().action_space.clone();
        for (k, st) in ep.steps.iter().enumerate() {
            let at = format!("{name} step t={}", st.t);
            assert_eq!(
                bits(&env.state()),
                bits(&st.state_before),
                "{at}: state_before"
            );
            let action = golden_action(&ep, &st.action, &at);
            let as_f32: Option<Vec<f32>> = match &action {
                GoldenAction::Box(v) => v
                    .iter()
                    .map(|a| match a {
                        ActionScalar::F32(x) => Some(*x),
                        _ => None,
                    })
                    .collect(),
                GoldenAction::Discrete(_) => None,
            };
            let trait_action = match (&action, &as_f32) {
                (GoldenAction::Discrete(a), _) => Some(Action::Discrete(*a)),
                (GoldenAction::Box(_), Some(v)) => Some(Action::Continuous(v)),
                (GoldenAction::Box(_), None) => None,
            };
            let got = match trait_action {
                Some(a) if space.contains(&a) => {
                    let r = env.step(a).unwrap_or_else(|e| panic!("{at}: {e}"));
                    (r.obs.to_vec(), r.reward, r.terminated, r.truncated)
                }
                other => {
                    if let Some(a) = other {
                        let before = env.state();
                        let err = env.step(a).err();
                        assert!(
                            matches!(err, Some(EnvError::InvalidAction { .. })),
                            "{at}: the trait should refuse {a}, gave {err:?}"
                        );
                        assert_eq!(
                            bits(&env.state()),
                            bits(&before),
                            "{at}: refused action changed the state"
                        );
                    }
                    inherent += 1;
                    env.step_inherent(&action)
                        .unwrap_or_else(|e| panic!("{at}: {e}"))
                }
            };
            assert_outcome(&at, st, &env.state(), &got);
            assert_eq!(got.3, st.truncated, "{at}: truncated");
            assert_eq!(env.elapsed_steps(), st.t, "{at}: elapsed steps");
            assert_eq!(env.needs_reset(), k + 1 == n, "{at}: episode end");
            steps += 1;
        }
        episodes += 1;
    }
    eprintln!(
        "{}: replay check, {episodes} episodes ({steps} steps, {} through the Env trait, \
         {inherent} through the inherent step) matched exactly ({})",
        E::ID,
        steps - inherent,
        golden_dir().display()
    );
    (episodes, steps, inherent)
}
