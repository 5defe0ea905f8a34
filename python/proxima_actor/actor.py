"""The actor process (``actor/src/run.rs``): follow the run spec, hold the newest weights,
publish rollouts.

:func:`run_actor` opens the run's ports, waits for a learner's spec, follows it until the
learner stops the run (or a restarted learner publishes a new spec, which it then
follows), and returns how it ended. The steps are the Rust actor's, in the same order.
"""

from __future__ import annotations

import gc
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from . import policy as pol
from . import services as svc
from .collect import Collector, Interrupted
from .envs import EnvMismatch, distribution_for, make_vec_env, obs_dim_of
from .run import leave_run, open_node
from .spec import RunSpec
from .wire import PROTOCOL_VERSION

#: How long one wait on weights_ready lasts before the loop checks everything again.
POLL_S = 0.02

STOPPED = "stopped"
INTERRUPTED = "interrupted"


class SpecMismatch(RuntimeError):
    """A run spec this actor cannot follow (exit code 2)."""


class ActorError(RuntimeError):
    """An expected way to fail (no learner, a silent learner): one line, no traceback."""


def actor_seed(run_seed: int, actor_id: int) -> int:
    """``proxima_rollout::actor_seed``: SplitMix64 of the run's seed and the actor id."""
    m = (1 << 64) - 1
    z = (run_seed ^ (((actor_id + 1) * 0x9E37_79B9_7F4A_7C15) & m)) & m
    z = ((z ^ (z >> 30)) * 0xBF58_476D_1CE4_E5B9) & m
    z = ((z ^ (z >> 27)) * 0x94D0_49BB_1331_11EB) & m
    return z ^ (z >> 31)


class Shutdown:
    """SIGINT/SIGTERM only set a flag; the loops check it (as ``protocol::shutdown``)."""

    requested = False
    signals = 0

    @classmethod
    def install(cls) -> None:
        def on_signal(signum, frame):
            cls.requested = True
            cls.signals += 1

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)


@dataclass
class ActorOptions:
    run: str
    actor_id: int = 0
    #: Give up when no learner shows up (or the learner sends no new weights) for this long.
    learner_timeout_s: float = 60.0
    quiet: bool = False
    #: The environment to make instead of the spec's env_id (a user's entry point, say).
    env_override: Optional[str] = None
    #: Caps episodes at this many steps (a TimeLimit) where the environment has none.
    max_episode_steps: Optional[int] = None
    #: Filled in while running (for tests and the benchmark).
    stats: dict = field(default_factory=dict)


def log(opts: ActorOptions, msg: str) -> None:
    if not opts.quiet:
        print(f"actor {opts.actor_id}: {msg}", file=sys.stderr, flush=True)


def check_spec(spec: RunSpec, opts: ActorOptions):
    """Checks the learner's spec against what this actor can run (the environment's spaces,
    the architecture, the parameter count, the actor id); returns (arch, layout)."""
    if spec.protocol_version != PROTOCOL_VERSION:
        raise SpecMismatch(
            f"the learner speaks protocol version {spec.protocol_version} and this actor "
            f"{PROTOCOL_VERSION}; use a Python actor of the same checkout"
        )
    env_id = opts.env_override or spec.env_id
    try:
        probe = make_vec_env(env_id, 1, opts.max_episode_steps)
    except EnvMismatch as e:
        raise SpecMismatch(f"environment: {e}") from None
    except Exception as e:
        raise SpecMismatch(f"environment {env_id}: {type(e).__name__}: {e}") from None
    try:
        obs_space, act_space = probe.single_observation_space, probe.single_action_space
        try:
            obs_dim = obs_dim_of(obs_space)
            dist = distribution_for(act_space)
        except EnvMismatch as e:
            raise SpecMismatch(f"{env_id}: {e}") from None
    finally:
        probe.close()
    if obs_dim != spec.obs_dim:
        raise SpecMismatch(
            f"{env_id} observations have {obs_dim} values here, the learner says {spec.obs_dim}"
        )
    wire_kind = "discrete" if dist.is_discrete else "continuous"
    if (wire_kind, dist.size) != (spec.action.kind, spec.action.size):
        raise SpecMismatch(f"{env_id} actions here are {act_space}, the learner says {spec.action}")
    try:
        arch = pol.PolicyArch.from_json(spec.policy_json)
    except pol.PolicyError as e:
        raise SpecMismatch(str(e)) from None
    if arch.obs_dim != obs_dim or arch.action != dist:
        raise SpecMismatch("the policy architecture does not fit the environment")
    layout = pol.param_layout(arch, spec.num_params)
    if pol.num_params(layout) != spec.num_params:
        raise SpecMismatch(
            f"the architecture has {pol.num_params(layout)} parameters here, the learner says "
            f"{spec.num_params} (is this Python actor older than the learner?)"
        )
    if opts.actor_id >= spec.num_actors:
        raise SpecMismatch(
            f"actor id {opts.actor_id} is out of range: the learner expects actors "
            f"0..{spec.num_actors} (start it with --actors {opts.actor_id + 1})"
        )
    return arch, layout


class Ports:
    """The ports an actor keeps across learners (closed before the node)."""

    def __init__(self, opts: ActorOptions) -> None:
        self.run = opts.run
        self.node = open_node(opts.run, f"actor-{opts.actor_id}")
        self.spec_sub = svc.RunSpecSubscriber(self.node, opts.run)
        self.control = svc.ControlSubscriber(self.node, opts.run)
        self.weights_ready = svc.Listener(svc.open_weights_ready_service(self.node, opts.run))
        self.weights_sub = svc.WeightsSubscriber(self.node, opts.run)
        #: Weights of a learner incarnation other than the followed one (a new learner's
        #: first weights can arrive before its spec is noticed): (stamp, version, weights).
        self.stash = None

    def wait_for_spec(self, opts: ActorOptions) -> Optional[RunSpec]:
        """Waits for a learner's spec (either start order works); None on a signal."""
        start = time.monotonic()
        told = False
        while True:
            if Shutdown.requested:
                return None
            s = self.spec_sub.latest()
            if s is not None:
                return s
            waited = time.monotonic() - start
            if not told and waited > 1.0:
                log(opts, f"waiting for the learner of run '{opts.run}'")
                told = True
            if waited > opts.learner_timeout_s:
                raise ActorError(
                    f"no learner appeared for run '{opts.run}' within {opts.learner_timeout_s:g} s"
                )
            self.weights_ready.wait(POLL_S)

    def close(self) -> None:
        for port in (self.weights_sub, self.weights_ready, self.control, self.spec_sub):
            try:
                port.close()
            except Exception:
                pass
        self.node = None
        gc.collect()


class Follower:
    """Following one learner: its spec, the network, the environments, the publisher, the
    weights version held."""

    def __init__(self, spec: RunSpec, opts: ActorOptions, ports: Ports) -> None:
        arch, layout = check_spec(spec, opts)
        self.spec = spec
        self.opts = opts
        seed = actor_seed(spec.seed, opts.actor_id)
        self.policy = pol.NumpyPolicy(arch, layout, seed=seed ^ 0xD0)
        self.weights = np.zeros(self.policy.num_params, dtype=np.float32)
        self.layout = spec.layout()
        self.collector = Collector(
            opts.env_override or spec.env_id,
            spec.num_envs,
            arch.action,
            seed,
            act_with_dropout=arch.dropout > 0.0,
            max_episode_steps=opts.max_episode_steps,
        )
        self.publisher = svc.RolloutPublisher(ports.node, opts.run, self.layout)
        self.version: Optional[int] = None
        self.published_with_version = 0
        self.seq = 0
        self.last_weights = time.monotonic()
        self.dropped = 0
        if ports.stash is not None and ports.stash[0] == spec.learner_start_unix_ms:
            _, v, w = ports.stash
            self._load(v, w)
        ports.stash = None

    def close(self) -> None:
        self.collector.close()
        self.publisher.close()

    def _load(self, version: int, weights: np.ndarray) -> None:
        self.policy.load_flat(weights)
        self.version = version
        self.published_with_version = 0
        self.last_weights = time.monotonic()

    def stop_requested(self, ports: Ports) -> bool:
        """A stop from this learner, or one sent by launch or a tool (stamp 0) that applies
        to every incarnation."""
        msg = ports.control.poll()
        return msg is not None and msg.learner_start_unix_ms in (0, self.spec.learner_start_unix_ms)

    def follow_refill(self, ports: Ports) -> None:
        """A refill request for the version held: the learner's batch is short (an actor or
        host gone, a rollout lost), so this actor publishes another share of it."""
        short_of = ports.control.take_refill(self.spec.learner_start_unix_ms)
        if short_of is not None and short_of == self.version:
            self.published_with_version = 0

    def learner_replaced(self, ports: Ports) -> bool:
        newer = ports.spec_sub.latest()
        return newer is not None and newer.learner_start_unix_ms != self.spec.learner_start_unix_ms

    def take_newest_weights(self, ports: Ports) -> None:
        v = ports.weights_sub.receive_newer(self.version, self.weights)
        if v is None:
            return
        stamp = ports.weights_sub.learner_start_unix_ms
        if stamp == self.spec.learner_start_unix_ms:
            self._load(v, self.weights)
        else:
            ports.stash = (stamp, v, self.weights.copy())

    def publish_one_rollout(self, version: int) -> None:
        loan = self.publisher.loan()
        try:
            self.collector.collect(
                self.policy, self.layout.num_steps, loan.sections, lambda: Shutdown.requested
            )
            loan.set_episodes(self.collector.episode_returns, self.collector.episode_lengths)
            h = loan.header
            h.actor_id = self.opts.actor_id
            h.seq = self.seq
            h.policy_version = version
            h.learner_start_unix_ms = self.spec.learner_start_unix_ms
        except BaseException:
            loan.discard()
            raise
        if loan.send() == 0:
            self.dropped += 1
        self.seq += 1
        self.published_with_version += 1
        st = self.opts.stats
        st["rollouts"] = st.get("rollouts", 0) + 1
        st["env_steps"] = st.get("env_steps", 0) + self.layout.steps_envs
        st["episodes"] = st.get("episodes", 0) + len(self.collector.episode_returns)
        st["dropped"] = self.dropped

    def collect_and_publish(self, ports: Ports) -> str:
        """The loop for one learner; returns STOPPED, INTERRUPTED or 'new_learner'."""
        opts = self.opts
        while True:
            if Shutdown.requested:
                return INTERRUPTED
            if self.stop_requested(ports):
                return STOPPED
            if self.learner_replaced(ports):
                return "new_learner"
            self.take_newest_weights(ports)
            self.follow_refill(ports)
            waiting_since = self.last_weights
            if self.version is None or self.published_with_version >= self.spec.segments_per_version:
                # No weights yet, or enough rollouts of this version: wait for newer ones.
                if time.monotonic() - waiting_since > opts.learner_timeout_s:
                    raise ActorError(
                        f"the learner of run '{opts.run}' sent no new weights for "
                        f"{opts.learner_timeout_s:g} s"
                    )
                ports.weights_ready.wait(POLL_S)
                continue
            try:
                self.publish_one_rollout(self.version)
            except Interrupted:
                return INTERRUPTED


def run_actor(opts: ActorOptions) -> str:
    """Runs one actor until the learner stops the run (STOPPED) or a signal arrives
    (INTERRUPTED). Raises SpecMismatch, EnvFailure or another exception on failure; the
    caller leaves the run (:func:`proxima_actor.run.leave_run`) afterwards."""
    ports = Ports(opts)
    try:
        while True:
            spec = ports.wait_for_spec(opts)
            if spec is None:
                return INTERRUPTED
            follower = Follower(spec, opts, ports)
            log(
                opts,
                f"following the learner of run '{opts.run}' ({spec.env_id}, {spec.num_envs} envs "
                f"x {spec.rollout_steps} steps, Python/Gymnasium)",
            )
            try:
                ended = follower.collect_and_publish(ports)
            finally:
                follower.close()
            if ended != "new_learner":
                return ended
            log(opts, f"a new learner took over run '{opts.run}'; following it")
    finally:
        ports.close()
