//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::sync::atomic::{AtomicU32, Ordering};

use proxima_protocol::{RunSpec, PROTOCOL_VERSION};

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A run name unique to this process and call: `t<pid>-<n>-<tag>` (keep tags short: run names
/// have at most MAX_RUN_NAME_LEN characters).
pub fn unique_run(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = format!("t{}-{}-{}", std::process::id(), n, tag);
    assert!(name.len() <= proxima_protocol::MAX_RUN_NAME_LEN, "{name}");
    name
}

/// Removes the run's files when dropped (declare it first so it drops after the nodes), so a
/// failing test leaves nothing behind either.
pub struct RunFiles(pub String);

impl Drop for RunFiles {
    fn drop(&mut self) {
        let _ = proxima_protocol::remove_run_files(&self.0);
    }
}

pub fn spec(run: &str, layout: (u32, u32, u32), num_params: u64) -> RunSpec {
    RunSpec {
        protocol_version: PROTOCOL_VERSION,
        run_name: run.to_string(),
        env_id: "CartPole-v1".into(),
        obs_dim: layout.2,
        action: proxima_protocol::ActionShape::Discrete { num_actions: 2 },
        policy_json: r#"{"hidden":[64,64],"activation":"tanh"}"#.into(),
        num_params,
        num_actors: 2,
        num_envs: layout.1,
        rollout_steps: layout.0,
        synchronous: false,
        segments_per_version: 2,
        seed: 7,
        learner_pid: std::process::id(),
        learner_start_unix_ms: 1_765_000_000_000,
    }
}
