//! The actor process: follow the run spec, hold the newest weights, publish rollouts.

use crate::actor_seed;
use crate::collect::Collector;
use anyhow::{bail, Context, Result};
use proxima_envs::Space;
use proxima_policy::{HostPolicy, PolicyArch};
use proxima_protocol::{
    open_node, shutdown, ControlSubscriber, RolloutPublisher, RunSpec, RunSpecSubscriber,
    WeightsReadyListener, WeightsSubscriber, PROTOCOL_VERSION,
};
use std::time::{Duration, Instant};

/// How the actor process ended.
#[derive(Debug, PartialEq, Eq)]
pub enum ActorExit {
    /// The learner asked the run to stop.
    Stopped,
    /// SIGINT or SIGTERM.
    Interrupted,
}

/// Options of one actor process.
#[derive(Debug, Clone)]
pub struct ActorOptions {
    pub run: String,
    pub actor_id: u32,
    /// Give up when no learner shows up (or the learner goes silent) for this long.
    pub learner_timeout: Duration,
    pub quiet: bool,
}

/// A run spec this actor cannot follow: the message says what differs.
#[derive(Debug, thiserror::Error)]
#[error("run spec mismatch: {0}")]
pub struct SpecMismatch(pub String);

/// Checks the learner's spec against what this actor can run, and builds its network.
pub fn check_spec(spec: &RunSpec, actor_id: u32) -> Result<PolicyArch, SpecMismatch> {
    if spec.protocol_version != PROTOCOL_VERSION {
        return Err(SpecMismatch(format!(
            "the learner speaks protocol version {} and this actor {}; run binaries of the same build",
            spec.protocol_version, PROTOCOL_VERSION
        )));
    }
    let env =
        proxima_envs::make(&spec.env_id).map_err(|e| SpecMismatch(format!("environment: {e}")))?;
    let obs_dim = env.spec().observation_space.dim();
    if obs_dim != spec.obs_dim as usize {
        return Err(SpecMismatch(format!(
            "{} observations have {} values here, the learner says {}",
            spec.env_id, obs_dim, spec.obs_dim
        )));
    }
    match env.spec().action_space {
        Space::Discrete { n } if n == spec.num_actions as usize => {}
        ref other => {
            return Err(SpecMismatch(format!(
                "{} actions here are {other}, the learner says Discrete({})",
                spec.env_id, spec.num_actions
            )))
        }
    }
    let arch: PolicyArch = serde_json::from_str(&spec.policy_json)
        .map_err(|e| SpecMismatch(format!("cannot read the policy architecture: {e}")))?;
    if arch.obs_dim != obs_dim || arch.num_actions != spec.num_actions as usize {
        return Err(SpecMismatch(
            "the policy architecture does not fit the environment".into(),
        ));
    }
    arch.validate().map_err(SpecMismatch)?;
    if arch.num_params() as u64 != spec.num_params {
        return Err(SpecMismatch(format!(
            "the architecture has {} parameters here, the learner says {}",
            arch.num_params(),
            spec.num_params
        )));
    }
    if actor_id >= spec.num_actors {
        return Err(SpecMismatch(format!(
            "actor id {actor_id} is out of range: the learner expects actors 0..{} (start it with --actors {})",
            spec.num_actors,
            actor_id + 1
        )));
    }
    Ok(arch)
}

/// Runs one actor until the learner stops the run or a signal arrives.
pub fn run_actor(opts: &ActorOptions) -> Result<ActorExit> {
    let node = open_node(&opts.run, &format!("actor-{}", opts.actor_id))?;
    let mut spec_sub = RunSpecSubscriber::new(&node)?;
    let mut control = ControlSubscriber::new(&node)?;
    let mut weights_ready = WeightsReadyListener::new(&node)?;
    let mut weights_sub = WeightsSubscriber::new(&node)?;

    'incarnation: loop {
        // Wait for a learner's spec (either start order works).
        let waited = Instant::now();
        let mut told = false;
        let spec = loop {
            if shutdown::requested() {
                return Ok(ActorExit::Interrupted);
            }
            if let Some(s) = spec_sub.latest()? {
                break s;
            }
            if !told && waited.elapsed() > Duration::from_secs(1) && !opts.quiet {
                eprintln!(
                    "actor {}: waiting for the learner of run '{}'",
                    opts.actor_id, opts.run
                );
                told = true;
            }
            if waited.elapsed() > opts.learner_timeout {
                bail!(
                    "no learner appeared for run '{}' within {:?}",
                    opts.run,
                    opts.learner_timeout
                );
            }
            weights_ready.wait(Duration::from_millis(20))?;
        };
        let arch = check_spec(&spec, opts.actor_id)?;
        let mut policy = HostPolicy::new(&arch)?;
        policy.seed_dropout(actor_seed(spec.seed, opts.actor_id) ^ 0xd0);
        let mut weights = vec![0f32; arch.num_params()];
        let layout = spec.layout()?;
        let mut publisher = RolloutPublisher::new(&node, layout)?;
        let mut collector = Collector::new(
            &spec.env_id,
            spec.num_envs as usize,
            spec.num_actions as usize,
            actor_seed(spec.seed, opts.actor_id),
            arch.dropout > 0.0,
        )?;
        let mut version: Option<u64> = None;
        let mut published_with_version = 0u32;
        let mut seq = 0u64;
        let mut last_weights = Instant::now();
        loop {
            if shutdown::requested() {
                return Ok(ActorExit::Interrupted);
            }
            if control.stop_requested()? {
                if let Some(m) = control.stop_message() {
                    if m.learner_start_unix_ms == spec.learner_start_unix_ms {
                        return Ok(ActorExit::Stopped);
                    }
                }
            }
            // A restarted learner publishes a new spec: follow it.
            if let Some(newer) = spec_sub.latest()? {
                if newer.learner_start_unix_ms != spec.learner_start_unix_ms {
                    if !opts.quiet {
                        eprintln!(
                            "actor {}: a new learner took over run '{}'; following it",
                            opts.actor_id, opts.run
                        );
                    }
                    continue 'incarnation;
                }
            }
            if let Some(v) = weights_sub.receive_newer(version, &mut weights)? {
                if weights_sub.learner_start_unix_ms() == Some(spec.learner_start_unix_ms) {
                    policy.load_flat(&weights)?;
                    version = Some(v);
                    published_with_version = 0;
                    last_weights = Instant::now();
                }
            }
            let Some(v) = version else {
                weights_ready.wait(Duration::from_millis(20))?;
                continue;
            };
            if published_with_version >= spec.segments_per_version {
                // Enough rollouts of this version: wait for the learner's next weights.
                if last_weights.elapsed() > opts.learner_timeout {
                    bail!(
                        "the learner of run '{}' sent no new weights for {:?}",
                        opts.run,
                        opts.learner_timeout
                    );
                }
                weights_ready.wait(Duration::from_millis(20))?;
                continue;
            }
            let mut loan = publisher.loan_full()?;
            collector.collect(
                &mut policy,
                layout.num_steps() as usize,
                &mut loan.sections_mut(),
            )?;
            loan.set_episodes(
                collector
                    .episodes
                    .iter()
                    .map(|e| (e.episode_return as f32, e.length as f32)),
            )?;
            let h = loan.header_mut();
            h.actor_id = opts.actor_id;
            h.seq = seq;
            h.policy_version = v;
            h.learner_start_unix_ms = spec.learner_start_unix_ms;
            loan.send().context("publishing a rollout")?;
            seq += 1;
            published_with_version += 1;
        }
    }
}
