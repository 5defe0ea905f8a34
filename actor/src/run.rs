//! The actor process: follow the run spec, hold the newest weights, publish rollouts.
//!
//! [`run_actor`] is the driver: open the run's ports, wait for a learner's spec, follow it
//! until the learner stops the run (or a new learner takes over, and the actor follows
//! that one). Each step is a function or method below, in the order the driver calls them.

use anyhow::{bail, Context, Result};
use proxima_policy::{HostPolicy, PolicyArch};
use proxima_protocol::{
    open_node, shutdown, ControlSubscriber, Node, RolloutLayout, RolloutPublisher, RunSpec,
    RunSpecSubscriber, WeightsReadyListener, WeightsSubscriber, PROTOCOL_VERSION,
};
use proxima_rollout::{action_shape, actor_seed, distribution_for, Collector};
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

/// How following one learner ended.
enum Followed {
    Exit(ActorExit),
    /// A restarted learner published a new spec: follow it.
    NewLearner,
}

/// Runs one actor until the learner stops the run or a signal arrives.
pub fn run_actor(opts: &ActorOptions) -> Result<ActorExit> {
    let mut ports = Ports::open(opts)?;
    loop {
        let Some(spec) = ports.wait_for_spec(opts)? else {
            return Ok(ActorExit::Interrupted);
        };
        let mut follower = Follower::new(&spec, opts, &ports.node)?;
        match follower.collect_and_publish(&mut ports, opts)? {
            Followed::Exit(exit) => return Ok(exit),
            Followed::NewLearner => {
                if !opts.quiet {
                    eprintln!(
                        "actor {}: a new learner took over run '{}'; following it",
                        opts.actor_id, opts.run
                    );
                }
            }
        }
    }
}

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
    let space = &env.spec().action_space;
    let dist = distribution_for(space);
    if action_shape(dist) != spec.action {
        return Err(SpecMismatch(format!(
            "{} actions here are {space}, the learner says {}",
            spec.env_id, spec.action
        )));
    }
    let arch: PolicyArch = serde_json::from_str(&spec.policy_json)
        .map_err(|e| SpecMismatch(format!("cannot read the policy architecture: {e}")))?;
    if arch.obs_dim != obs_dim || arch.action != dist {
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

/// The ports an actor keeps across learners. Field order is drop order: the ports go
/// before their node.
struct Ports {
    spec_sub: RunSpecSubscriber,
    control: ControlSubscriber,
    weights_ready: WeightsReadyListener,
    weights_sub: WeightsSubscriber,
    node: Node,
}

impl Ports {
    fn open(opts: &ActorOptions) -> Result<Self> {
        let node = open_node(&opts.run, &format!("actor-{}", opts.actor_id))?;
        Ok(Self {
            spec_sub: RunSpecSubscriber::new(&node)?,
            control: ControlSubscriber::new(&node)?,
            weights_ready: WeightsReadyListener::new(&node)?,
            weights_sub: WeightsSubscriber::new(&node)?,
            node,
        })
    }

    /// Waits for a learner's spec (either start order works); `None` on a signal.
    fn wait_for_spec(&mut self, opts: &ActorOptions) -> Result<Option<RunSpec>> {
        let waited = Instant::now();
        let mut told = false;
        loop {
            if shutdown::requested() {
                return Ok(None);
            }
            if let Some(s) = self.spec_sub.latest()? {
                return Ok(Some(s));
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
            self.weights_ready.wait(Duration::from_millis(20))?;
        }
    }
}

/// Following one learner: its spec, the network, the environments, the publisher and the
/// weights version held.
struct Follower {
    spec: RunSpec,
    layout: RolloutLayout,
    policy: HostPolicy,
    weights: Vec<f32>,
    publisher: RolloutPublisher,
    collector: Collector,
    /// The policy version held (none before the first weights).
    version: Option<u64>,
    published_with_version: u32,
    seq: u64,
    last_weights: Instant,
}

impl Follower {
    /// Checks the spec and builds what following it needs.
    fn new(spec: &RunSpec, opts: &ActorOptions, node: &Node) -> Result<Self> {
        let arch = check_spec(spec, opts.actor_id)?;
        let mut policy = HostPolicy::new(&arch)?;
        policy.seed_dropout(actor_seed(spec.seed, opts.actor_id) ^ 0xd0);
        let layout = spec.layout()?;
        Ok(Self {
            spec: spec.clone(),
            layout,
            weights: vec![0f32; arch.num_params()],
            publisher: RolloutPublisher::new(node, layout)?,
            collector: Collector::new(
                &spec.env_id,
                spec.num_envs as usize,
                arch.action,
                actor_seed(spec.seed, opts.actor_id),
                arch.dropout > 0.0,
            )?,
            policy,
            version: None,
            published_with_version: 0,
            seq: 0,
            last_weights: Instant::now(),
        })
    }

    /// The actor's loop for one learner: pick up the newest weights, collect a rollout
    /// straight into shared memory, publish it; wait when the learner has enough rollouts
    /// of the version held.
    fn collect_and_publish(&mut self, ports: &mut Ports, opts: &ActorOptions) -> Result<Followed> {
        loop {
            if shutdown::requested() {
                return Ok(Followed::Exit(ActorExit::Interrupted));
            }
            if self.stop_requested(ports)? {
                return Ok(Followed::Exit(ActorExit::Stopped));
            }
            if self.learner_replaced(ports)? {
                return Ok(Followed::NewLearner);
            }
            self.take_newest_weights(ports)?;
            self.follow_refill(ports);
            let Some(version) = self.version else {
                ports.weights_ready.wait(Duration::from_millis(20))?;
                continue;
            };
            if self.published_with_version >= self.spec.segments_per_version {
                // Enough rollouts of this version: wait for the learner's next weights.
                if self.last_weights.elapsed() > opts.learner_timeout {
                    bail!(
                        "the learner of run '{}' sent no new weights for {:?}",
                        opts.run,
                        opts.learner_timeout
                    );
                }
                ports.weights_ready.wait(Duration::from_millis(20))?;
                continue;
            }
            self.publish_one_rollout(version, opts.actor_id)?;
        }
    }

    /// Whether this learner asked the run to stop.
    fn stop_requested(&self, ports: &mut Ports) -> Result<bool> {
        Ok(ports.control.stop_requested()?
            && ports
                .control
                .stop_message()
                .is_some_and(|m| m.learner_start_unix_ms == self.spec.learner_start_unix_ms))
    }

    /// A refill request for the version held lets this actor publish another
    /// `segments_per_version` rollouts of it: the learner is short of rollouts (an actor or a
    /// host vanished, a rollout was lost) and the actors that remain fill its batch. Read by
    /// the [`Self::stop_requested`] just before.
    fn follow_refill(&mut self, ports: &mut Ports) {
        let short_of = ports.control.take_refill(self.spec.learner_start_unix_ms);
        if short_of.is_some() && short_of == self.version {
            self.published_with_version = 0;
        }
    }

    /// Whether another learner incarnation published its spec.
    fn learner_replaced(&self, ports: &mut Ports) -> Result<bool> {
        Ok(ports
            .spec_sub
            .latest()?
            .is_some_and(|newer| newer.learner_start_unix_ms != self.spec.learner_start_unix_ms))
    }

    /// Loads weights newer than the version held, if this learner sent any.
    fn take_newest_weights(&mut self, ports: &mut Ports) -> Result<()> {
        if let Some(v) = ports
            .weights_sub
            .receive_newer(self.version, &mut self.weights)?
        {
            if ports.weights_sub.learner_start_unix_ms() == Some(self.spec.learner_start_unix_ms) {
                self.policy.load_flat(&self.weights)?;
                self.version = Some(v);
                self.published_with_version = 0;
                self.last_weights = Instant::now();
            }
        }
        Ok(())
    }

    /// Collects T steps of the E environments into a loaned sample and sends it.
    fn publish_one_rollout(&mut self, version: u64, actor_id: u32) -> Result<()> {
        let mut loan = self.publisher.loan_full()?;
        self.collector.collect(
            &mut self.policy,
            self.layout.num_steps() as usize,
            &mut loan.sections_mut(),
        )?;
        loan.set_episodes(
            self.collector
                .episodes
                .iter()
                .map(|e| (e.episode_return as f32, e.length as f32)),
        )?;
        let h = loan.header_mut();
        h.actor_id = actor_id;
        h.seq = self.seq;
        h.policy_version = version;
        h.learner_start_unix_ms = self.spec.learner_start_unix_ms;
        loan.send().context("publishing a rollout")?;
        self.seq += 1;
        self.published_with_version += 1;
        Ok(())
    }
}
