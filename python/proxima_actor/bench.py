"""``python -m proxima_actor.bench``: env steps/s of one Python actor and where its time goes.

Each case collects rollouts of T steps x E environments of ``--env`` (CartPole-v1) exactly as
the actor process does: the numpy forward pass of the fast preset's network (4-64-64,
tanh, separate actor and critic), sampling, Gymnasium's ``SyncVectorEnv`` in SAME_STEP
autoreset mode, every section written in place into a loaned iceoryx2 sample, sent and
announced on rollout_ready, with a subscriber in the same run that drains what arrives
(as the learner would). Rows:

- ``gymnasium alone``: the same vector environment stepped with random actions: the floor
  that Gymnasium itself sets;
- ``actor``: the whole actor loop; its time split into Gymnasium (``envs.step``), the
  forward pass, sampling, and the rest (protocol: loan, sentinel fill, header, send,
  notify, episode bookkeeping, Python overhead), each as a share of the total.

Every figure is the median over ``--repeats`` repeats of ``--seconds`` each. ``--json FILE``
writes them all.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

from . import policy as pol
from . import services as svc
from .collect import Collector
from .run import leave_run, open_node
from .wire import RolloutLayout


def fast_preset_policy(obs_dim: int, dist: pol.Distribution, seed: int = 0) -> pol.NumpyPolicy:
    key = "num_actions" if dist.is_discrete else "action_dim"
    arch = pol.PolicyArch.from_json(
        json.dumps(
            {"obs_dim": obs_dim, "action": {"kind": dist.kind, key: dist.size}, "hidden": 64,
             "activation": "tanh", "dropout": 0.0, "shared_backbone": False,
             "init": "orthogonal", "log_std_init": 0.0}
        )
    )
    p = pol.NumpyPolicy(arch, pol.param_layout(arch))
    rng = np.random.default_rng(seed)
    p.load_flat((rng.standard_normal(p.num_params) * 0.1).astype(np.float32))
    return p


class Timed:
    """Wraps a callable and adds its time to ``seconds``."""

    def __init__(self, fn):
        self.fn = fn
        self.seconds = 0.0

    def __call__(self, *a, **kw):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **kw)
        finally:
            self.seconds += time.perf_counter() - t0


def gymnasium_alone(env_id: str, num_envs: int, seconds: float) -> float:
    from .envs import make_vec_env

    envs = make_vec_env(env_id, num_envs)
    envs.reset(seed=0)
    space = envs.single_action_space
    rng = np.random.default_rng(0)
    n = 0
    # Actions drawn before the clock: only Gymnasium's stepping is timed.
    if hasattr(space, "n"):
        pool = rng.integers(0, space.n, size=(1024, num_envs))
    else:
        pool = rng.uniform(space.low, space.high, size=(1024,) + (num_envs,) + space.shape).astype(
            space.dtype
        )
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(64):
            envs.step(pool[(n // num_envs + k) % 1024])
        n += 64 * num_envs
    rate = n / (time.perf_counter() - t0)
    envs.close()
    return rate


def actor_loop(env_id: str, num_envs: int, num_steps: int, seconds: float, run: str) -> dict:
    node = open_node(run, "bench")
    probe = Collector(env_id, 1, _dist_of(env_id), 0)
    obs_dim, dist = probe.obs_dim, probe.dist
    probe.close()
    layout = RolloutLayout(num_steps, num_envs, obs_dim, dist.action_dim)
    publisher = svc.RolloutPublisher(node, run, layout)
    service = svc.open_rollouts_service(node, run)
    subscriber = service.subscriber_builder().buffer_size(svc.Settings.ROLLOUT_BUFFER).create()
    collector = Collector(env_id, num_envs, dist, 1)
    policy = fast_preset_policy(obs_dim, dist)
    forward = Timed(policy.forward)
    policy.forward = forward
    sample = Timed(pol.sample)
    import proxima_actor.collect as collect_mod

    collect_mod.pol.sample, original = sample, pol.sample
    try:
        steps, rollouts, sent = 0, 0, 0
        collector.env_seconds = 0.0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            loan = publisher.loan()
            collector.collect(policy, num_steps, loan.sections)
            loan.set_episodes(collector.episode_returns, collector.episode_lengths)
            h = loan.header
            h.actor_id, h.seq, h.policy_version = 0, rollouts, 0
            sent += loan.send()
            while True:  # the learner's side: take what arrived and let it go
                s = subscriber.receive()
                if s is None:
                    break
                s.delete()
            rollouts += 1
            steps += layout.steps_envs
        total = time.perf_counter() - t0
    finally:
        collect_mod.pol.sample = original
    env_s, fwd_s, smp_s = collector.env_seconds, forward.seconds, sample.seconds
    out = {
        "steps_per_s": steps / total,
        "share_gymnasium": env_s / total,
        "share_forward": fwd_s / total,
        "share_sampling": smp_s / total,
        "share_rest": max(0.0, 1.0 - (env_s + fwd_s + smp_s) / total),
        "delivered": sent / max(1, rollouts),
    }
    collector.close()
    subscriber.delete()
    publisher.close()
    del service, node
    return out


def _dist_of(env_id: str) -> pol.Distribution:
    from .envs import distribution_for, make_vec_env

    envs = make_vec_env(env_id, 1)
    d = distribution_for(envs.single_action_space)
    envs.close()
    return d


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m proxima_actor.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--num-envs", default="1,8,32,128", help="comma-separated E values")
    p.add_argument("--rollout-steps", type=int, default=64)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    run = f"pybench-{os.getpid()}"[:24]
    rows = []
    print(f"{a.env}, T = {a.rollout_steps}, one process, median of {a.repeats} x {a.seconds:g} s")
    print(f"{'case':<22} {'env steps/s':>12} {'gymnasium':>10} {'forward':>8} {'sampling':>9} {'rest':>6}  outside gymnasium")
    try:
        for e in [int(x) for x in a.num_envs.split(",")]:
            alone = [gymnasium_alone(a.env, e, a.seconds) for _ in range(a.repeats)]
            runs = [actor_loop(a.env, e, a.rollout_steps, a.seconds, run) for _ in range(a.repeats)]
            med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
            row = {"num_envs": e, "gymnasium_alone_steps_per_s": statistics.median(alone),
                   "actor": med, "actor_runs": runs, "gymnasium_alone_runs": alone}
            rows.append(row)
            print(f"{'E = %d gymnasium alone' % e:<22} {row['gymnasium_alone_steps_per_s']:>12,.0f}")
            print(
                f"{'E = %d actor' % e:<22} {med['steps_per_s']:>12,.0f} {med['share_gymnasium']:>9.0%} "
                f"{med['share_forward']:>8.0%} {med['share_sampling']:>9.0%} {med['share_rest']:>6.0%}  "
                f"{1 - med['share_gymnasium']:.0%}"
            )
            sys.stdout.flush()
    finally:
        leave_run(run)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"env": a.env, "rollout_steps": a.rollout_steps, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
