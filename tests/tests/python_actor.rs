//! The Python actor (`python/proxima_actor`) against the Rust side.
//!
//! - The wire format: this file writes what `proxima-protocol` says (header field offsets
//!   and sizes, rollout sections and their ranges, run-spec encodings, service names and
//!   settings, constants) to JSON, and `python/tests/test_wire.py` checks the Python
//!   definitions against it.
//! - Live services: this file creates the run's services through `proxima-protocol` and
//!   publishes a spec, weights and a stop; `python/tests/test_live.py` opens them with its
//!   own settings (iceoryx2 refuses other types or settings), compares their static
//!   configuration, receives everything, and publishes rollouts that this file validates with
//!   `validate_rollout` and whose behavior log-probabilities it recomputes with `HostPolicy`.
//! - The forward pass: `HostPolicy` outputs on random weights and observations for several
//!   architectures (the observation normaliser's among them), compared by
//!   `python/tests/test_policy.py`.
//! - The Python side's own tests (`python_unit_tests_pass`).
//! - Training: one Python actor started by hand and the real Rust learner solve CartPole-v1
//!   (Gymnasium's own implementation in the actor), with no rollout rejected; the saved
//!   policy, run by `python -m proxima_actor.evaluator`, plays Gymnasium's CartPole-v1.
//!
//! Each test first runs `scripts/python-actor-env`, which creates `python/.venv/` from PyPI
//! the first time (iceoryx2 0.9.3, gymnasium 1.4.0 with MuJoCo, numpy, pytest; about 30 s);
//! when it cannot, the test fails with the script's message.

use proxima_policy::{HostPolicy, PolicyArch};
use proxima_protocol::services::{names, settings};
use proxima_protocol::{
    layout::SECTIONS, ActionShape, ControlMessage, ControlPublisher, EvalRequest, EvalResultHeader,
    Received, RolloutHeader, RolloutLayout, RolloutReadyListener, RolloutSubscriber, RunSpec,
    RunSpecPublisher, ValidationContext, ValueBounds, WeightsHeader, WeightsPublisher,
    PROTOCOL_VERSION,
};
use proxima_tests::*;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The first call installs the venv (about 30 s on a fast link; generous for a slow one).
const VENV_TIMEOUT: Duration = Duration::from_secs(1200);
const PYTEST_TIMEOUT: Duration = Duration::from_secs(300);
const TRAIN_TIMEOUT: Duration = Duration::from_secs(300);

/// The venv's python, created once per test process by `scripts/python-actor-env`; panics
/// with the script's output when it cannot be created.
fn python() -> PathBuf {
    static VENV: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let made = VENV.get_or_init(|| {
        let root = workspace_root();
        let script = root.join("scripts/python-actor-env");
        if !script.exists() {
            return Err(format!("{} is missing", script.display()));
        }
        let child = std::process::Command::new(&script)
            .current_dir(&root)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", script.display()))?;
        let out = wait_with_timeout(child, VENV_TIMEOUT);
        if out.code() != Some(0) {
            return Err(format!(
                "{} exited with {:?}\nstdout:\n{}\nstderr:\n{}",
                script.display(),
                out.code(),
                out.stdout,
                out.stderr
            ));
        }
        let python = PathBuf::from(out.stdout.trim());
        if !python.exists() {
            return Err(format!(
                "{} printed {:?}, which is not a file",
                script.display(),
                out.stdout.trim()
            ));
        }
        Ok(python)
    });
    match made {
        Ok(p) => p.clone(),
        Err(e) => panic!(
            "the Python actor's venv could not be created (it needs python3 with venv and \
             pip, and PyPI for the first install):\n{e}"
        ),
    }
}

/// Runs `python -m pytest <args>` in the workspace root with `env`, fixtures required
/// (a test whose fixture is missing fails instead of skipping).
fn pytest(args: &[&str], env: &[(&str, &Path)]) -> Output {
    let mut cmd = Command::new(python());
    cmd.args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs"])
        .args(args)
        .env("PROXIMA_REQUIRE_FIXTURES", "1")
        .current_dir(workspace_root());
    for (k, v) in env {
        cmd.env(k, v);
    }
    run(&mut cmd, PYTEST_TIMEOUT)
}

fn assert_pytest_passed(what: &str, out: &Output) {
    assert_eq!(
        out.code(),
        Some(0),
        "{what}: pytest failed\nstdout:\n{}\nstderr:\n{}",
        out.stdout,
        out.stderr
    );
    assert!(
        out.stdout.contains(" passed"),
        "{what}: pytest ran no test\n{}",
        out.stdout
    );
}

fn field_size<T, F>(_: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

/// `{"name", "offset", "size"}` of each listed field of a `#[repr(C)]` struct.
macro_rules! fields {
    ($t:ty; $($f:ident),+ $(,)?) => {
        vec![$(json!({
            "name": stringify!($f),
            "offset": std::mem::offset_of!($t, $f),
            "size": field_size(|x: &$t| &x.$f),
        })),+]
    };
}

/// The pinned iceoryx2 type name of a wire type (iceoryx2 refuses a port of another name).
fn type_name<T: iceoryx2::prelude::ZeroCopySend>() -> &'static str {
    // SAFETY: type_name only returns the string the derive pinned.
    unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() }
}

fn struct_json(size: usize, align: usize, fields: Vec<Value>) -> Value {
    // The fields listed must cover the struct exactly (the wire types have no implicit
    // padding): a field added on the Rust side and not here fails this.
    let covered: u64 = fields.iter().map(|f| f["size"].as_u64().unwrap()).sum();
    assert_eq!(
        covered as usize, size,
        "a wire struct gained or lost a field: list it in tests/tests/python_actor.rs and in \
         python/proxima_actor/wire.py ({fields:?})"
    );
    json!({"size": size, "align": align, "fields": fields})
}

/// The range of a section through the layout's own method of that name.
fn range_by_method(l: &RolloutLayout, name: &str) -> std::ops::Range<usize> {
    match name {
        "observations" => l.observations(),
        "actions" => l.actions(),
        "behavior_log_probs" => l.behavior_log_probs(),
        "behavior_values" => l.behavior_values(),
        "rewards" => l.rewards(),
        "terminated" => l.terminated(),
        "truncated" => l.truncated(),
        "final_observations" => l.final_observations(),
        "episode_returns" => l.episode_returns(),
        "episode_lengths" => l.episode_lengths(),
        other => panic!(
            "the rollout payload has a new section {other:?}: write it in \
             python/proxima_actor/wire.py (and python/proxima_actor/collect.py) and here"
        ),
    }
}

fn sample_specs() -> Vec<RunSpec> {
    let base = RunSpec {
        protocol_version: PROTOCOL_VERSION,
        run_name: "demo_1-x".into(),
        env_id: "CartPole-v1".into(),
        obs_dim: 4,
        action: ActionShape::Discrete { num_actions: 2 },
        policy_json: r#"{"obs_dim":4,"hidden":64}"#.into(),
        num_params: 9155,
        num_actors: 2,
        num_envs: 8,
        rollout_steps: 64,
        synchronous: false,
        segments_per_version: 2,
        seed: 1,
        learner_pid: 4242,
        learner_start_unix_ms: 1_765_000_000_123,
    };
    vec![
        base.clone(),
        RunSpec {
            env_id: "my_envs.pendel:Pendel-ü-v0".into(),
            obs_dim: 300,
            action: ActionShape::Continuous { dim: 17 },
            policy_json: "x".repeat(70_000 / 10),
            num_params: (1 << 28) - 1,
            num_actors: 64,
            num_envs: 250,
            rollout_steps: 251,
            synchronous: true,
            segments_per_version: 65_536,
            seed: u64::MAX,
            learner_pid: u32::MAX,
            learner_start_unix_ms: u64::MAX - 1,
            ..base.clone()
        },
        RunSpec {
            seed: 0,
            num_params: 1,
            obs_dim: 65_535,
            num_envs: 1,
            rollout_steps: 1,
            action: ActionShape::Discrete {
                num_actions: 1 << 24,
            },
            ..base
        },
    ]
}

/// What `proxima-protocol` says about the wire format, for `python/tests/test_wire.py`.
fn wire_description() -> Value {
    let mut structs = json!({
        "WeightsHeader": struct_json(
            std::mem::size_of::<WeightsHeader>(),
            std::mem::align_of::<WeightsHeader>(),
            fields!(WeightsHeader; protocol_version, _reserved, version, num_params, learner_start_unix_ms),
        ),
        "RolloutHeader": struct_json(
            std::mem::size_of::<RolloutHeader>(),
            std::mem::align_of::<RolloutHeader>(),
            fields!(RolloutHeader; protocol_version, actor_id, seq, policy_version, num_steps,
                num_envs, obs_dim, num_episodes, learner_start_unix_ms, action_dim, reserved),
        ),
        "ControlMessage": struct_json(
            std::mem::size_of::<ControlMessage>(),
            std::mem::align_of::<ControlMessage>(),
            fields!(ControlMessage; protocol_version, command, learner_start_unix_ms, reason, _reserved),
        ),
        "EvalRequest": struct_json(
            std::mem::size_of::<EvalRequest>(),
            std::mem::align_of::<EvalRequest>(),
            fields!(EvalRequest; protocol_version, num_episodes, learner_start_unix_ms,
                request_id, policy_version, first_seed, num_params),
        ),
        "EvalResultHeader": struct_json(
            std::mem::size_of::<EvalResultHeader>(),
            std::mem::align_of::<EvalResultHeader>(),
            fields!(EvalResultHeader; protocol_version, evaluator_id, learner_start_unix_ms,
                request_id, policy_version, num_results, done, episodes_played, _reserved),
        ),
    });
    for (name, t) in [
        ("WeightsHeader", type_name::<WeightsHeader>()),
        ("RolloutHeader", type_name::<RolloutHeader>()),
        ("ControlMessage", type_name::<ControlMessage>()),
        ("EvalRequest", type_name::<EvalRequest>()),
        ("EvalResultHeader", type_name::<EvalResultHeader>()),
    ] {
        structs[name]["type_name"] = json!(t);
    }
    let sections: Vec<Value> = SECTIONS
        .iter()
        .map(|(name, size)| json!([name, format!("{size:?}")]))
        .collect();
    let layouts: Vec<Value> = [(3, 2, 4, 1), (64, 8, 4, 1), (7, 3, 11, 3), (1, 1, 1, 1)]
        .iter()
        .map(|&(t, e, d, a)| {
            let l = RolloutLayout::new(t, e, d, a).unwrap();
            let ranges: serde_json::Map<String, Value> = SECTIONS
                .iter()
                .map(|(name, _)| {
                    let r = range_by_method(&l, name);
                    (name.to_string(), json!([r.start, r.end]))
                })
                .collect();
            json!({"num_steps": t, "num_envs": e, "obs_dim": d, "action_dim": a,
                   "payload_len": l.payload_len(), "ranges": ranges})
        })
        .collect();
    let specs: Vec<Value> = sample_specs()
        .iter()
        .map(|s| {
            let bytes = s.encode().expect("sample spec encodes");
            json!({"hex": hex(&bytes), "fields": serde_json::to_value(s).unwrap()})
        })
        .collect();
    let domain_root = proxima_protocol::run_root_in("demo_1-x", Some("h2"))
        .display()
        .to_string();
    use proxima_protocol::stop_reason;
    let stop_reasons: serde_json::Map<String, Value> = (0..5)
        .map(|r| (r.to_string(), json!(stop_reason::name(r))))
        .collect();
    json!({
        "protocol_version": PROTOCOL_VERSION,
        "max_actors": proxima_protocol::MAX_ACTORS,
        "command_stop": proxima_protocol::COMMAND_STOP,
        "command_refill": proxima_protocol::COMMAND_REFILL,
        "stop_reasons": stop_reasons,
        "max_rollout_floats": proxima_protocol::layout::MAX_ROLLOUT_FLOATS,
        "structs": structs,
        "sections": sections,
        "layouts": layouts,
        "specs": specs,
        "spec_limits": {
            "MAX_RUN_SPEC_BYTES": proxima_protocol::spec::MAX_RUN_SPEC_BYTES,
            "MAX_PARAMS": proxima_protocol::spec::MAX_PARAMS,
            "MAX_ACTIONS": proxima_protocol::spec::MAX_ACTIONS,
            "MAX_ENV_ID_LEN": proxima_protocol::spec::MAX_ENV_ID_LEN,
            "MAX_ACTION_DIM": proxima_protocol::spec::MAX_ACTION_DIM,
        },
        "run": {
            "name": "demo_1-x",
            "shm_prefix": proxima_protocol::shm_prefix_in("demo_1-x", None),
            "run_root": proxima_protocol::run_root_in("demo_1-x", None).display().to_string(),
            "domain": "h2",
            "domain_shm_prefix": proxima_protocol::shm_prefix_in("demo_1-x", Some("h2")),
            "domain_run_root": domain_root,
            "domain_env": proxima_protocol::DOMAIN_ENV,
            "max_run_name_len": proxima_protocol::MAX_RUN_NAME_LEN,
            "max_node_name_len": proxima_protocol::MAX_NODE_NAME_LEN,
        },
        "names": {
            "RUN_SPEC": names::RUN_SPEC, "WEIGHTS": names::WEIGHTS, "ROLLOUTS": names::ROLLOUTS,
            "CONTROL": names::CONTROL, "ROLLOUT_READY": names::ROLLOUT_READY,
            "WEIGHTS_READY": names::WEIGHTS_READY,
            "EVAL_REQUESTS": names::EVAL_REQUESTS, "EVAL_RESULTS": names::EVAL_RESULTS,
        },
        "settings": {
            "MAX_NODES": settings::MAX_NODES,
            "BROADCAST_MAX_SUBSCRIBERS": settings::BROADCAST_MAX_SUBSCRIBERS,
            "RUN_SPEC_MAX_PUBLISHERS": settings::RUN_SPEC_MAX_PUBLISHERS,
            "RUN_SPEC_MAX_BYTES": settings::RUN_SPEC_MAX_BYTES,
            "WEIGHTS_MAX_PUBLISHERS": settings::WEIGHTS_MAX_PUBLISHERS,
            "WEIGHTS_MAX_BORROWED": settings::WEIGHTS_MAX_BORROWED,
            "ROLLOUT_MAX_PUBLISHERS": settings::ROLLOUT_MAX_PUBLISHERS,
            "ROLLOUT_MAX_SUBSCRIBERS": settings::ROLLOUT_MAX_SUBSCRIBERS,
            "ROLLOUT_BUFFER": settings::ROLLOUT_BUFFER,
            "ROLLOUT_MAX_BORROWED": settings::ROLLOUT_MAX_BORROWED,
            "CONTROL_MAX_PUBLISHERS": settings::CONTROL_MAX_PUBLISHERS,
            "ROLLOUT_READY_MAX_NOTIFIERS": settings::ROLLOUT_READY_MAX_NOTIFIERS,
            "ROLLOUT_READY_MAX_LISTENERS": settings::ROLLOUT_READY_MAX_LISTENERS,
            "WEIGHTS_READY_MAX_NOTIFIERS": settings::WEIGHTS_READY_MAX_NOTIFIERS,
            "WEIGHTS_READY_MAX_LISTENERS": settings::WEIGHTS_READY_MAX_LISTENERS,
            "EVAL_REQUESTS_MAX_PUBLISHERS": settings::EVAL_REQUESTS_MAX_PUBLISHERS,
            "EVAL_REQUESTS_MAX_SUBSCRIBERS": settings::EVAL_REQUESTS_MAX_SUBSCRIBERS,
            "EVAL_RESULTS_MAX_PUBLISHERS": settings::EVAL_RESULTS_MAX_PUBLISHERS,
            "EVAL_RESULTS_MAX_SUBSCRIBERS": settings::EVAL_RESULTS_MAX_SUBSCRIBERS,
            "EVAL_RESULTS_BUFFER": settings::EVAL_RESULTS_BUFFER,
            "EVAL_RESULTS_MAX_BORROWED": settings::EVAL_RESULTS_MAX_BORROWED,
        },
    })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A small deterministic generator for weights and observations (no dependency).
struct Lcg(u64);
impl Lcg {
    /// Uniform in [-1, 1).
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// Random weights for `arch`, by parameter name: the observation normaliser's statistics
/// (names `obs_rms.*`) get a positive variance and count, everything else small values.
fn random_weights(arch: &PolicyArch, rng: &mut Lcg) -> Vec<f32> {
    let mut flat = vec![0f32; arch.num_params()];
    for p in arch.layout() {
        for (k, v) in flat[p.offset..p.offset + p.len].iter_mut().enumerate() {
            let u = rng.next();
            *v = match p.name.as_str() {
                "obs_rms.mean" => u,
                // Every third variance tiny, so that those components clip at +-10.
                "obs_rms.var" if k % 3 == 0 => 1e-3,
                n if n.starts_with("obs_rms.") => 1.25 + 0.75 * u,
                "log_std" => 0.5 * u,
                _ => 0.4 * u,
            };
        }
    }
    flat
}

/// `HostPolicy` on random weights and observations for several architectures, with
/// log-probabilities, entropies and greedy actions of its distributions.
fn policy_cases() -> Value {
    let archs = [
        json!({"obs_dim": 4, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 64,
               "activation": "tanh", "dropout": 0.0, "shared_backbone": false,
               "init": "orthogonal", "log_std_init": 0.0}),
        json!({"obs_dim": 6, "action": {"kind": "categorical", "num_actions": 3}, "hidden": 16,
               "activation": "relu", "dropout": 0.0, "shared_backbone": true,
               "init": "torch_default", "log_std_init": 0.0}),
        json!({"obs_dim": 5, "action": {"kind": "categorical", "num_actions": 10}, "hidden": 64,
               "activation": "relu", "dropout": 0.0, "shared_backbone": false,
               "init": "torch_default", "log_std_init": 0.0}),
        json!({"obs_dim": 11, "action": {"kind": "diag_gaussian", "action_dim": 3}, "hidden": 64,
               "activation": "tanh", "dropout": 0.0, "shared_backbone": false,
               "init": "orthogonal", "log_std_init": -0.5}),
        // The observation normaliser (ignored by a PolicyArch without the field).
        json!({"obs_dim": 4, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 64,
               "activation": "tanh", "dropout": 0.0, "shared_backbone": false,
               "init": "orthogonal", "log_std_init": 0.0, "normalize_observations": true}),
        json!({"obs_dim": 5, "action": {"kind": "diag_gaussian", "action_dim": 2}, "hidden": 16,
               "activation": "relu", "dropout": 0.0, "shared_backbone": true,
               "init": "orthogonal", "log_std_init": 0.0, "normalize_observations": true}),
        json!({"obs_dim": 3, "action": {"kind": "diag_gaussian", "action_dim": 1}, "hidden": 32,
               "activation": "tanh", "dropout": 0.0, "shared_backbone": true,
               "init": "orthogonal", "log_std_init": 0.0}),
    ];
    let mut rng = Lcg(0x5eed);
    let cases: Vec<Value> = archs
        .iter()
        .map(|a| {
            let arch: PolicyArch = serde_json::from_value(a.clone()).unwrap_or_else(|e| {
                panic!("PolicyArch no longer reads {a}: {e} (update tests/tests/python_actor.rs)")
            });
            let mut host = HostPolicy::new(&arch).unwrap();
            let weights = random_weights(&arch, &mut rng);
            host.load_flat(&weights).unwrap();
            let n = 13;
            let d = arch.obs_dim;
            let obs: Vec<f32> = (0..n * d).map(|_| 2.0 * rng.next()).collect();
            let dist = arch.action;
            let (p, ad) = (dist.param_dim(), dist.action_dim());
            let mut params = vec![0f32; n * p];
            let mut values = vec![0f32; n];
            host.infer(&obs, n, false, &mut params, &mut values);
            let mut actions = vec![0f32; n * ad];
            let (mut log_probs, mut entropies, mut greedy) =
                (vec![0f32; n], vec![0f32; n], vec![0f32; n * ad]);
            for r in 0..n {
                let row = &params[r * p..(r + 1) * p];
                let act = &mut actions[r * ad..(r + 1) * ad];
                if dist.is_discrete() {
                    act[0] = (r % dist.head_outputs()) as f32;
                } else {
                    for (j, a) in act.iter_mut().enumerate() {
                        *a = row[j] + 0.7 * ((r * 3 + j) as f32).sin();
                    }
                }
                log_probs[r] = dist.log_prob(row, act);
                entropies[r] = dist.entropy(row);
                dist.greedy(row, &mut greedy[r * ad..(r + 1) * ad]);
            }
            json!({
                "policy_json": serde_json::to_string(&arch).unwrap(),
                "num_params": arch.num_params(),
                "layout": serde_json::to_value(arch.layout()).unwrap(),
                "weights": weights, "n": n, "obs": obs, "params": params, "values": values,
                "actions": actions, "log_probs": log_probs, "entropies": entropies,
                "greedy": greedy,
            })
        })
        .collect();
    json!({ "cases": cases })
}

fn write_json(dir: &TempDir, name: &str, v: &Value) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, serde_json::to_string(v).unwrap()).unwrap();
    p
}

/// The Python tests that need no Rust fixture: the run-spec codec, the collector on
/// Gymnasium's environments (termination and truncation, final observations, seeding,
/// clipping), the command line (exit codes, signals, a raising environment) against a
/// stand-in learner, and the evaluator.
#[test]
fn python_unit_tests_pass() {
    let out = pytest(
        &[
            "python/tests/test_spec.py",
            "python/tests/test_collect.py",
            "python/tests/test_cli.py",
            "python/tests/test_evaluator.py",
        ],
        &[],
    );
    assert_pytest_passed("Python unit tests", &out);
    assert!(
        !out.stdout.contains("skipped"),
        "a Python unit test was skipped:\n{}",
        out.stdout
    );
}

/// Every Python definition of the wire format equals what `proxima-protocol` says.
#[test]
fn python_wire_format_matches_the_protocol_crate() {
    let dir = TempDir::new("pywire");
    let wire = write_json(&dir, "wire.json", &wire_description());
    let out = pytest(
        &["python/tests/test_wire.py"],
        &[("PROXIMA_WIRE_JSON", wire.as_path())],
    );
    assert_pytest_passed("test_wire.py", &out);
}

/// The numpy forward pass and distributions equal `HostPolicy`'s on the same weights and
/// observations (and the Python parameter layout equals `PolicyArch::layout`).
#[test]
fn python_forward_pass_matches_host_policy() {
    let dir = TempDir::new("pypolicy");
    let cases = write_json(&dir, "policy.json", &policy_cases());
    let out = pytest(
        &["python/tests/test_policy.py"],
        &[("PROXIMA_POLICY_JSON", cases.as_path())],
    );
    assert_pytest_passed("test_policy.py", &out);
}

/// The Python side opens the services the Rust side created (same types and settings),
/// receives the spec, weights and stop it published, and publishes two rollouts that pass
/// the learner's validation and behavior check.
#[test]
fn python_ports_talk_to_rust_ports() {
    let dir = TempDir::new("pylive");
    let run = unique_run("pylive");
    let arch: PolicyArch = serde_json::from_value(json!({
        "obs_dim": 4, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 64,
        "activation": "tanh", "dropout": 0.0, "shared_backbone": false,
        "init": "orthogonal", "log_std_init": 0.0}))
    .unwrap();
    let weights = random_weights(&arch, &mut Lcg(7));
    let (version, stamp) = (3u64, proxima_protocol::unix_ms_now());
    let spec = RunSpec {
        protocol_version: PROTOCOL_VERSION,
        run_name: run.clone(),
        env_id: "CartPole-v1".into(),
        obs_dim: 4,
        action: ActionShape::Discrete { num_actions: 2 },
        policy_json: serde_json::to_string(&arch).unwrap(),
        num_params: arch.num_params() as u64,
        num_actors: 1,
        num_envs: 4,
        rollout_steps: 32,
        synchronous: false,
        segments_per_version: 2,
        seed: 5,
        learner_pid: std::process::id(),
        learner_start_unix_ms: stamp,
    };
    let layout = spec.layout().unwrap();
    let node = proxima_protocol::open_node(&run, "rust-side").unwrap();
    let mut spec_pub = RunSpecPublisher::new(&node).unwrap();
    let mut weights_pub = WeightsPublisher::new(&node, arch.num_params(), stamp).unwrap();
    let mut control = ControlPublisher::new(&node, stamp).unwrap();
    let mut rollouts = RolloutSubscriber::new(&node).unwrap();
    let mut ready = RolloutReadyListener::new(&node).unwrap();
    spec_pub.publish(&spec).unwrap();
    weights_pub.publish(version, &weights).unwrap();
    control
        .send_stop(proxima_protocol::stop_reason::SOLVED)
        .unwrap();

    let expect = write_json(
        &dir,
        "live.json",
        &json!({"run": run, "spec": serde_json::to_value(&spec).unwrap(),
                "weights_version": version, "weights": weights, "num_rollouts": 2}),
    );
    let done = dir.path().join("received");
    let mut cmd = Command::new(python());
    cmd.args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs"])
        .arg("python/tests/test_live.py")
        .env("PROXIMA_REQUIRE_FIXTURES", "1")
        .env("PROXIMA_LIVE_JSON", &expect)
        .env("PROXIMA_LIVE_DONE", &done)
        .current_dir(workspace_root());
    let child = spawn(&mut cmd);

    // Receive the Python actor's rollouts while it waits (it keeps its publisher, and so
    // the samples' memory, until `done` exists).
    let bounds = ValueBounds {
        obs_low: vec![-4.8, f32::NEG_INFINITY, -0.418_879_04, f32::NEG_INFINITY],
        obs_high: vec![4.8, f32::INFINITY, 0.418_879_04, f32::INFINITY],
        reward_low: 0.0,
        reward_high: 1.0,
        max_episode_steps: 500,
    };
    let ctx = ValidationContext {
        layout,
        action: spec.action,
        num_actors: 1,
        current_policy_version: version,
        learner_start_unix_ms: stamp,
        bounds,
    };
    let mut host = HostPolicy::new(&arch).unwrap();
    host.load_flat(&weights).unwrap();
    let mut got = Vec::new();
    let start = Instant::now();
    while got.len() < 2 && start.elapsed() < PYTEST_TIMEOUT {
        spec_pub.republish().unwrap();
        weights_pub.republish().unwrap();
        control.republish().unwrap();
        ready.wait(Duration::from_millis(20)).unwrap();
        while let Some(r) = rollouts.receive(&ctx).unwrap() {
            match r {
                Received::Valid(v) => {
                    let h = *v.header();
                    let s = v.sections();
                    let n = layout.steps_envs();
                    let mut params = vec![0f32; n * 2];
                    let mut values = vec![0f32; n];
                    host.infer(&s.observations[..n * 4], n, false, &mut params, &mut values);
                    let mut worst_lp = 0f32;
                    let mut worst_v = 0f32;
                    for i in 0..n {
                        let lp = arch
                            .action
                            .log_prob(&params[i * 2..i * 2 + 2], &s.actions[i..i + 1]);
                        worst_lp = worst_lp.max((lp - s.behavior_log_probs[i]).abs());
                        worst_v = worst_v.max((values[i] - s.behavior_values[i]).abs());
                    }
                    got.push((h, worst_lp, worst_v, s.episode_returns.len()));
                }
                Received::Rejected(why) => {
                    let _ = std::fs::write(&done, b"rejected");
                    panic!(
                        "a Python rollout was rejected: {why} (header {:?})",
                        rollouts.last_rejected_header()
                    );
                }
            }
        }
    }
    std::fs::write(&done, b"ok").unwrap();
    let out = wait_with_timeout(child, PYTEST_TIMEOUT);
    assert_pytest_passed("test_live.py", &out);
    assert_eq!(got.len(), 2, "rollouts received: {got:?}\n{}", out.stdout);
    for (i, (h, worst_lp, worst_v, _)) in got.iter().enumerate() {
        assert_eq!(h.seq, i as u64, "{h:?}");
        assert_eq!(h.policy_version, version);
        assert_eq!(h.learner_start_unix_ms, stamp);
        assert_eq!(h.actor_id, 0);
        assert!(*worst_lp < 1e-4, "log-probs differ by {worst_lp}");
        assert!(*worst_v < 1e-4, "values differ by {worst_v}");
    }
    drop((spec_pub, weights_pub, control, rollouts, ready));
    drop(node);
    let _ = proxima_protocol::leave_run(&run);
    assert_no_leftovers(&run);
}

/// One Python actor started by hand (before the learner, so Python creates the services)
/// and the real Rust learner solve CartPole-v1, with no rollout rejected; both exit 0 and
/// the run leaves no file behind.
#[test]
fn python_actor_and_rust_learner_solve_cartpole() {
    let dir = TempDir::new("pysolve");
    let run = unique_run("pysolve");
    let actor = spawn(
        Command::new(python())
            .args(["-m", "proxima_actor", "--run", &run, "--actor-id", "0"])
            .args(["--learner-timeout", "120"])
            .current_dir(workspace_root()),
    );
    // Wait until the actor's node and its four services exist (run spec, control, weights,
    // weights_ready), so that Python created them.
    let services = proxima_protocol::run_root(&run).join("services");
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30)
        && std::fs::read_dir(&services).map_or(0, |d| d.count()) < 4
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let learner = spawn(
        Command::new(bin("learner"))
            .args(["--run", &run, "--actors", "1", "--seed", "1"])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    let learner_out = wait_with_timeout(learner, TRAIN_TIMEOUT);
    let actor_out = wait_with_timeout(actor, Duration::from_secs(30));
    assert_eq!(
        learner_out.code(),
        Some(0),
        "learner:\n{}\n{}\nPython actor:\n{}",
        learner_out.stdout,
        learner_out.stderr,
        actor_out.stderr
    );
    assert_eq!(
        actor_out.code(),
        Some(0),
        "Python actor:\n{}\n{}",
        actor_out.stdout,
        actor_out.stderr
    );
    assert!(
        learner_out.stdout.contains("Reached reward threshold"),
        "{}",
        learner_out.stdout
    );
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert!(s["eval_mean_return"].as_f64().unwrap() >= 475.0, "{s}");
    assert_eq!(
        s["rejected_rollouts"], 0,
        "the learner rejected rollouts: {s}"
    );
    assert_no_leftovers(&run);
    // The saved policy, read and run by the Python side, plays Gymnasium's CartPole-v1 (450:
    // a margin under the 475 the learner confirmed on 400 other episodes).
    let out = proxima_tests::run(
        Command::new(python())
            .args(["-m", "proxima_actor.evaluator", "--episodes", "100"])
            .arg("--checkpoint")
            .arg(dir.path())
            .current_dir(workspace_root()),
        PYTEST_TIMEOUT,
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let mean: f64 = out
        .stdout
        .lines()
        .find_map(|l| l.strip_prefix("mean return:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no 'mean return:' line in:\n{}", out.stdout));
    assert!(mean >= 450.0, "mean {mean}:\n{}", out.stdout);
}

/// Without a learner the Python actor gives up after --learner-timeout with a clear
/// message and exit code 1, and removes the run's files.
#[test]
fn python_actor_gives_up_without_a_learner() {
    let run_name = unique_run("pylone");
    let start = Instant::now();
    let out = run(
        Command::new(python())
            .args([
                "-m",
                "proxima_actor",
                "--run",
                &run_name,
                "--learner-timeout",
                "1",
            ])
            .current_dir(workspace_root()),
        Duration::from_secs(60),
    );
    assert_eq!(out.code(), Some(1), "{}\n{}", out.stdout, out.stderr);
    let last = out.stderr.trim_end().lines().last().unwrap_or_default();
    assert!(
        last.contains("actor 0: error:") && last.contains("no learner appeared"),
        "{}",
        out.stderr
    );
    assert!(start.elapsed() < Duration::from_secs(30));
    assert_no_leftovers(&run_name);
}

/// A synchronous by-hand run with two Python actors, one SIGKILLed after the first update:
/// the Python actor that remains follows the learner's refill requests (the control
/// message the Rust actor follows too), so the batch fills and the run solves.
#[test]
fn python_actor_fills_the_batch_of_a_vanished_one() {
    let dir = TempDir::new("pyrefill");
    let run = unique_run("pyrefill");
    let learner = spawn(
        Command::new(bin("learner"))
            .args(["--run", &run, "--actors", "2", "--seed", "6", "--quiet"])
            .args(["--synchronous", "true", "--max-seconds", "200"])
            .arg("--run-dir")
            .arg(dir.path()),
    );
    let actor = |id: &str| {
        spawn(
            Command::new(python())
                .args(["-m", "proxima_actor", "--run", &run, "--actor-id", id])
                .args(["--learner-timeout", "120", "--quiet"])
                .current_dir(workspace_root()),
        )
    };
    let (a0, mut a1) = (actor("0"), actor("1"));
    wait_until("the first update's row", TRAIN_TIMEOUT, || {
        metrics_rows(dir.path()) >= 1
    });
    kill(a1.id(), libc::SIGKILL);
    let _ = a1.wait();
    let updates_at_kill = metrics_rows(dir.path()) as u64;
    let learner_out = wait_with_timeout(learner, TRAIN_TIMEOUT);
    let actor_out = wait_with_timeout(a0, Duration::from_secs(30));
    assert_eq!(
        learner_out.code(),
        Some(0),
        "learner:\n{}\n{}\nPython actor 0:\n{}",
        learner_out.stdout,
        learner_out.stderr,
        actor_out.stderr
    );
    assert_eq!(actor_out.code(), Some(0), "{}", actor_out.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert!(s["updates_run"].as_u64().unwrap() > updates_at_kill, "{s}");
    assert!(s["refills"].as_u64().unwrap() >= 1, "{s}");
    assert_no_leftovers(&run);
}

/// The learner is SIGKILLed once it has written a checkpoint and a new one resumes the run:
/// the Python actor (not restarted) follows the new learner's spec and the run solves.
#[test]
fn python_actor_follows_a_restarted_learner() {
    let dir = TempDir::new("pyrestart");
    let run = unique_run("pyrestart");
    // Through the venv's console script, the program launch would start: the same flags
    // as the Rust actor's.
    let actor = spawn(
        Command::new(python().with_file_name("proxima-actor"))
            .args(["--run", &run, "--actor-id", "0", "--learner-timeout", "120"])
            .current_dir(std::env::temp_dir()),
    );
    let learner = |extra: &[&str]| {
        let mut c = Command::new(bin("learner"));
        c.args(["--run", &run, "--actors", "1", "--quiet"])
            .arg("--run-dir")
            .arg(dir.path())
            .args(extra);
        spawn(&mut c)
    };
    let first = learner(&[
        "--seed",
        "8",
        "--checkpoint-interval",
        "2",
        "--reward-threshold",
        "495",
    ]);
    let state = dir.path().join("checkpoint").join("state.json");
    wait_until("the first checkpoint", Duration::from_secs(120), || {
        state.exists()
    });
    let pid = first.id();
    kill(pid, libc::SIGKILL);
    let _ = wait_with_timeout(first, Duration::from_secs(10));
    let second = learner(&["--resume"]);
    let out = wait_with_timeout(second, TRAIN_TIMEOUT);
    let actor_out = wait_with_timeout(actor, Duration::from_secs(30));
    assert_eq!(
        out.code(),
        Some(0),
        "resumed learner:\n{}\n{}\nPython actor:\n{}",
        out.stdout,
        out.stderr,
        actor_out.stderr
    );
    assert_eq!(actor_out.code(), Some(0), "{}", actor_out.stderr);
    assert!(
        actor_out.stderr.contains("a new learner took over"),
        "{}",
        actor_out.stderr
    );
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    // A rollout the actor was collecting for the killed learner may reach the new one,
    // which refuses it as another incarnation's; nothing else may be rejected.
    let rejections = s["rejections"].as_object().cloned().unwrap_or_default();
    assert!(
        rejections.keys().all(|k| k == "wrong_learner_incarnation"),
        "{s}"
    );
    assert_no_leftovers(&run);
}

/// A few updates of the Rust learner on Gymnasium's Pendulum-v1 (a Gaussian policy: the
/// behavior log-densities of unclipped samples are replayed by the learner) and Acrobot-v1
/// (three actions, six observations) with one Python actor: nothing rejected, the budget
/// ends the run (exit 3) and the actor exits 0.
#[test]
fn python_actor_serves_continuous_and_other_discrete_environments() {
    for env in ["Pendulum-v1", "Acrobot-v1"] {
        let dir = TempDir::new("pyenvs");
        let run = unique_run("pyenvs");
        let actor = spawn(
            Command::new(python())
                .args(["-m", "proxima_actor", "--run", &run, "--quiet"])
                .args(["--learner-timeout", "60"])
                .current_dir(workspace_root()),
        );
        let learner = spawn(
            Command::new(bin("learner"))
                .args(["--run", &run, "--actors", "1", "--quiet", "--env-id", env])
                .args(["--max-updates", "3"])
                // No evaluation, so the budget is what ends the run: Acrobot's preset can
                // reach -100 within 3 updates on a lucky seed (seed 5 with a Rust actor: -103
                // after 2).
                .args(["--eval-interval", "1000"])
                .arg("--run-dir")
                .arg(dir.path()),
        );
        let out = wait_with_timeout(learner, TRAIN_TIMEOUT);
        let actor_out = wait_with_timeout(actor, Duration::from_secs(30));
        assert_eq!(
            out.code(),
            Some(3),
            "{env}: learner:\n{}\n{}\nPython actor:\n{}",
            out.stdout,
            out.stderr,
            actor_out.stderr
        );
        assert_eq!(actor_out.code(), Some(0), "{env}: {}", actor_out.stderr);
        let s = summary(dir.path());
        assert_eq!(s["updates"], 3, "{env}: {s}");
        assert_eq!(s["rejected_rollouts"], 0, "{env}: {s}");
        assert_no_leftovers(&run);
    }
}

/// `launch --actor-program` starts the Python actor (the venv's console script) in place of
/// the Rust actor, restarts and supervises it like one: two Python actors train CartPole-v1
/// to solved and the run leaves nothing behind.
#[test]
fn launch_starts_python_actors() {
    let program = python()
        .parent()
        .expect("the venv's bin folder")
        .join("proxima-actor");
    let dir = TempDir::new("py-launch");
    let run_name = unique_run("pyl");
    let out = proxima_tests::run(
        Command::new(bin("launch"))
            .args([
                "--actors", "2", "--quiet", "--seed", "3", "--run", &run_name,
            ])
            .arg("--actor-program")
            .arg(&program)
            .arg("--run-dir")
            .arg(dir.path()),
        Duration::from_secs(180),
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert_eq!(s["rejected_rollouts"], 0, "{s}");
    assert_no_leftovers(&run_name);
}

/// `launch` on a Python environment, made by its entry point in Python's `PYTHONPATH`.
fn launch_python_env(dir: &TempDir, run_name: &str, env: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("launch"));
    c.args(["--run", run_name, "--env-id", env])
        .args(["--max-episode-steps", "50", "--seed", "3"])
        .args(extra)
        .arg("--python")
        .arg(python())
        .arg("--run-dir")
        .arg(dir.path())
        .env("PYTHONPATH", workspace_root().join("python/tests"))
        .current_dir(std::env::temp_dir());
    c
}

/// An environment only Python has (`toy_envs:Corridor`, a `gymnasium.Env` registered
/// nowhere, by its entry point): launch describes it with Python, the learner builds its run
/// spec and bounds from that, two Python actors collect, and the Python evaluator plays the
/// greedy evaluations over the evaluation services: solved by the same rule (100 greedy
/// episodes and their confirmation at the threshold), nothing rejected, nothing left behind.
#[test]
fn launch_trains_an_environment_only_python_has() {
    let dir = TempDir::new("py-only");
    let run_name = unique_run("pyonly");
    let out = run(
        &mut launch_python_env(
            &dir,
            &run_name,
            "toy_envs:Corridor",
            &["--actors", "2", "--reward-threshold", "0.95"],
        ),
        TRAIN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stdout
            .contains("toy_envs:Corridor is a Python environment"),
        "{}",
        out.stdout
    );
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    // Corridor's best return is 0.96-0.98 (start cell 0-2): 0.95 needs the shortest walk
    // nearly always.
    assert!(s["eval_mean_return"].as_f64().unwrap() >= 0.95, "{s}");
    assert_eq!(s["rejected_rollouts"], 0, "{s}");
    let described: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("env.json")).unwrap())
            .unwrap();
    assert_eq!(described["env_id"], "toy_envs:Corridor");
    assert_eq!(described["max_episode_steps"], 50);
    // The evaluations were the evaluator's: a policy that never reaches the end would
    // return -0.5, so a recorded greedy mean >= 0.95 came from played episodes.
    let metrics = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let header: Vec<&str> = metrics.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "test_episodes").unwrap();
    assert!(
        metrics
            .lines()
            .skip(1)
            .any(|l| l.split(',').nth(col) == Some("100")),
        "{metrics}"
    );
    assert_no_leftovers(&run_name);
}

/// A Python actor, or the Python evaluator, SIGKILLed mid-run is restarted by launch and
/// the run goes on: in synchronous mode every update needs both actors' rollouts and waits
/// for its judgement, so reaching the update budget means the restarted process delivered
/// (a restarted evaluator takes the request under way from the request service's history).
#[test]
fn launch_restarts_a_killed_python_actor_and_evaluator() {
    for (who, evaluator) in [("actor 0", false), ("the evaluator", true)] {
        let dir = TempDir::new("py-kill");
        let run_name = unique_run("pykill");
        let mut child = Some(spawn(&mut launch_python_env(
            &dir,
            &run_name,
            "toy_envs:Corridor",
            &[
                "--actors",
                "2",
                "--reward-threshold",
                "5",
                "--synchronous",
                "true",
                "--max-policy-lag",
                "0",
                "--max-updates",
                "30",
            ],
        )));
        let launch_pid = child.as_ref().unwrap().id();
        let metrics = dir.path().join("metrics.csv");
        wait_for_child_until(
            "the first update",
            &mut child,
            Duration::from_secs(60),
            || std::fs::read_to_string(&metrics).is_ok_and(|m| m.lines().count() >= 2),
        );
        let child = child.unwrap();
        let cmdline = |pid: u32| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
                .unwrap_or_default()
        };
        let target = children_of(launch_pid)
            .into_iter()
            .map(|(pid, _)| pid)
            .find(|&pid| {
                let cmd = cmdline(pid);
                cmd.contains("proxima_actor")
                    && cmd.contains("--evaluator") == evaluator
                    && cmd.contains("--actor-id 0")
            })
            .unwrap_or_else(|| panic!("launch's {who}"));
        kill(target, libc::SIGKILL);
        let out = wait_with_timeout(child, TRAIN_TIMEOUT);
        assert_eq!(out.code(), Some(3), "{who}: {}\n{}", out.stdout, out.stderr);
        assert!(
            out.stderr
                .contains(&format!("launch: {who} ended (signal 9); restarting it")),
            "{}",
            out.stderr
        );
        assert!(
            !out.stderr.contains("the learner ended") && !out.stderr.contains("evaluation failed"),
            "{who}: the learner did not wait for the restarted process: {}",
            out.stderr
        );
        let s = summary(dir.path());
        assert_eq!(s["updates"], 30, "{who}: {s}");
        assert!(
            s["rejections"]
                .as_object()
                .is_none_or(|r| r.keys().all(|k| k == "wrong_learner_incarnation")),
            "{who}: {s}"
        );
        assert_no_leftovers(&run_name);
    }
}

/// An environment that raises ends its Python actor, and launch's message carries the
/// Python traceback's last line; with no restarts allowed launch gives up on the run (exit
/// 1) instead of hanging.
#[test]
fn a_raising_python_environment_ends_the_run_with_its_traceback() {
    let dir = TempDir::new("py-raise");
    let run_name = unique_run("pyraise");
    let out = run(
        &mut launch_python_env(
            &dir,
            &run_name,
            "toy_envs:Exploding",
            &[
                "--actors",
                "1",
                "--reward-threshold",
                "0.9",
                "--max-actor-restarts",
                "0",
            ],
        ),
        TRAIN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(1), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("Traceback (most recent call last)"),
        "{}",
        out.stderr
    );
    let want = "launch: actor 0 failed 1 times (last: exit code 1: actor 0: error: environment \
                toy_envs:Exploding raised RuntimeError: the simulator exploded); giving up on the run";
    assert!(out.stderr.contains(want), "{}", out.stderr);
    assert_no_leftovers(&run_name);
}

/// Rollouts of a Python environment that breaks its own declared bounds are rejected by the
/// learner's validation against the bounds Python described (observations in [0, 1]; this
/// one sends 2.0): nothing is trained on and the time budget ends the run.
#[test]
fn rollouts_outside_a_python_environments_bounds_are_rejected() {
    let dir = TempDir::new("py-bounds");
    let run_name = unique_run("pybounds");
    let out = run(
        &mut launch_python_env(
            &dir,
            &run_name,
            "toy_envs:Escaping",
            &[
                "--actors",
                "1",
                "--reward-threshold",
                "0.9",
                "--max-seconds",
                "3",
            ],
        ),
        TRAIN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(3), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("observation_out_of_range"),
        "{}",
        out.stderr
    );
    let s = summary(dir.path());
    assert_eq!(s["updates"], 0, "{s}");
    assert!(s["rejected_rollouts"].as_u64().unwrap() > 0, "{s}");
    let rejections = s["rejections"].as_object().cloned().unwrap_or_default();
    assert!(
        rejections.keys().all(|k| k == "observation_out_of_range"),
        "{s}"
    );
    assert_no_leftovers(&run_name);
}

/// An env_id neither proxima nor Python knows is a bad argument with Python's reason, and
/// nothing is started.
#[test]
fn launch_refuses_an_environment_python_cannot_make() {
    let dir = TempDir::new("py-nope");
    let run_name = unique_run("pynope");
    let out = run(
        &mut launch_python_env(&dir, &run_name, "no_such_module:Env", &[]),
        Duration::from_secs(60),
    );
    assert_eq!(out.code(), Some(2), "{}\n{}", out.stdout, out.stderr);
    let line = out.stderr.trim();
    assert!(
        line.starts_with("launch: error: env_id 'no_such_module:Env' is neither")
            && line.contains("ModuleNotFoundError")
            && line.lines().count() == 1,
        "{line}"
    );
    assert!(!dir.path().join("config.toml").exists());
}

/// README "Python environments": the example `gymnasium.Env` of examples/python-env/,
/// registered nowhere, trains with the README's command (run from the repository's root).
#[test]
fn the_readme_python_environment_example_trains() {
    let dir = TempDir::new("py-readme");
    let run_name = unique_run("pyreadme");
    let _ = python(); // the venv the README's first command makes
    let out = run(
        Command::new(bin("launch"))
            .args([
                "--env-id",
                "grid_goal:GridGoal",
                "--max-episode-steps",
                "50",
            ])
            .args(["--reward-threshold", "0.9", "--actors", "2", "--quiet"])
            .args(["--run", &run_name])
            .arg("--run-dir")
            .arg(dir.path())
            .env("PYTHONPATH", "examples/python-env")
            .current_dir(workspace_root()),
        TRAIN_TIMEOUT,
    );
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    let s = summary(dir.path());
    assert_eq!(s["solved"], true, "{s}");
    assert!(s["eval_mean_return"].as_f64().unwrap() >= 0.9, "{s}");
    assert_eq!(s["rejected_rollouts"], 0, "{s}");
    assert_no_leftovers(&run_name);
}
