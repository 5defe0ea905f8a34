"""The evaluator actor: greedy episodes of a given weights version, for environments that only
Python can step (the Rust learner cannot run a MuJoCo task's greedy evaluation itself).

Two ways in:

- ``python -m proxima_actor --run NAME --evaluator``: joins a run and serves the learner's
  evaluation requests (the proposed services below);
- ``python -m proxima_actor.evaluator --checkpoint DIR [--env ID] [--episodes N]``: plays a
  saved policy (``policy.json`` + ``policy.safetensors``) on Gymnasium's own environment,
  like the Rust ``evaluate``, and prints mean, standard deviation, min and max.

**Protocol** (``protocol/src/services/evaluation.rs`` defines it; the headers are
:class:`~proxima_actor.wire.EvalRequest` and :class:`~proxima_actor.wire.EvalResultHeader`,
checked against the Rust types by ``tests/tests/python_actor.rs``):

- ``proxima/eval_requests``: pub-sub, payload ``[f32]`` = the weights to judge, history 1
  (an evaluator that starts late, or again after a crash, gets the newest request), safe
  overflow on (a newer request replaces an older one). The learner notifies
  ``weights_ready`` after publishing one (evaluators wait on it).
- ``proxima/eval_results``: pub-sub, payload ``[f32]`` = ``num_results`` triples
  ``(episode index, return, length)``; no history, no overflow. The evaluator notifies
  ``rollout_ready`` after each send (the learner's main wait already wakes on it).
- Episode ``k`` (``0 <= k < num_episodes``) of a request is seeded ``first_seed + k``, so the
  learner chooses fresh seeds (a counter over the run, as for its own evaluations) and any
  evaluator plays the same episodes; results stream as episodes finish (every 50 ms at most
  or when all are done, ``done = 1`` on the last), so the learner can stop early when the
  threshold is out of reach, by publishing a newer request (or one with ``num_episodes = 0``:
  cancel), which the evaluator picks up between steps.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

import gymnasium as gym

from . import policy as pol
from . import services as svc
from .actor import INTERRUPTED, STOPPED, ActorOptions, Ports, Shutdown, SpecMismatch, check_spec, log
from .envs import ActionConverter, distribution_for, obs_dim_of
from .run import open_node
from .wire import PROTOCOL_VERSION, EvalRequest, EvalResultHeader


EVAL_REQUESTS = svc.Names.EVAL_REQUESTS
EVAL_RESULTS = svc.Names.EVAL_RESULTS
#: Results are sent at least this often while episodes finish.
RESULT_INTERVAL_S = 0.05


def open_eval_requests_service(node, run: str):
    S = svc.Settings
    return svc._open(
        run,
        EVAL_REQUESTS,
        lambda: node.service_builder(svc._name(EVAL_REQUESTS))
        .publish_subscribe(svc.iox.Slice[ctypes.c_float])
        .user_header(EvalRequest)
        .max_publishers(S.EVAL_REQUESTS_MAX_PUBLISHERS)
        .max_subscribers(S.EVAL_REQUESTS_MAX_SUBSCRIBERS)
        .max_nodes(S.MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(True),
    )


def open_eval_results_service(node, run: str):
    S = svc.Settings
    return svc._open(
        run,
        EVAL_RESULTS,
        lambda: node.service_builder(svc._name(EVAL_RESULTS))
        .publish_subscribe(svc.iox.Slice[ctypes.c_float])
        .user_header(EvalResultHeader)
        .max_publishers(S.EVAL_RESULTS_MAX_PUBLISHERS)
        .max_subscribers(S.EVAL_RESULTS_MAX_SUBSCRIBERS)
        .max_nodes(S.MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(S.EVAL_RESULTS_BUFFER)
        .subscriber_max_borrowed_samples(S.EVAL_RESULTS_MAX_BORROWED)
        .enable_safe_overflow(False),
    )


class GreedyPlayer:
    """Plays greedy episodes on ``num_envs`` single Gymnasium environments at once (one
    batched forward pass per step, no critic). Episode ``k`` is reset with seed
    ``first_seed + k``; each environment takes the next episode when its own ends, so the
    returns do not depend on ``num_envs``."""

    def __init__(self, env_id: str, num_envs: int, max_episode_steps: Optional[int] = None) -> None:
        from .envs import _single_env_factory

        factory = _single_env_factory(env_id, max_episode_steps)
        if factory is None:
            name = env_id.partition(":")[2] if ":" in env_id else env_id
            kw = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
            factory = lambda: gym.make(name, **kw)  # noqa: E731
        self.envs = [factory() for _ in range(num_envs)]
        self.obs_dim = obs_dim_of(self.envs[0].observation_space)
        self.dist = distribution_for(self.envs[0].action_space)
        self.convert = ActionConverter(self.dist, self.envs[0].action_space)

    def play(self, policy: pol.NumpyPolicy, first_seed: int, num_episodes: int, on_result=None, should_stop=None):
        """Returns ``{k: (return, length)}``. ``on_result(k, ret, length)`` is called as each
        episode ends; ``should_stop()`` is asked every step and ends the play early."""
        results: Dict[int, Tuple[float, int]] = {}
        n = len(self.envs)
        slot_episode = [-1] * n
        obs = np.zeros((n, self.obs_dim), dtype=np.float32)
        ret = np.zeros(n)
        length = np.zeros(n, dtype=np.int64)
        next_k = 0

        def start(i):
            nonlocal next_k
            if next_k >= num_episodes:
                slot_episode[i] = -1
                return
            k = next_k
            next_k += 1
            o, _ = self.envs[i].reset(seed=int(first_seed + k))
            obs[i] = np.asarray(o, dtype=np.float32).reshape(self.obs_dim)
            slot_episode[i] = k
            ret[i] = 0.0
            length[i] = 0

        for i in range(n):
            start(i)
        while any(k >= 0 for k in slot_episode):
            if should_stop is not None and should_stop():
                break
            live = [i for i in range(n) if slot_episode[i] >= 0]
            params, _ = policy.forward(obs[live], values=False)
            actions = self.convert(pol.greedy(self.dist, params))
            for j, i in enumerate(live):
                o, r, term, trunc, _ = self.envs[i].step(actions[j])
                ret[i] += float(r)
                length[i] += 1
                if term or trunc:
                    k = slot_episode[i]
                    results[k] = (float(ret[i]), int(length[i]))
                    if on_result is not None:
                        on_result(k, float(ret[i]), int(length[i]))
                    start(i)
                else:
                    obs[i] = np.asarray(o, dtype=np.float32).reshape(self.obs_dim)
        return results

    def close(self) -> None:
        for e in self.envs:
            e.close()


def run_evaluator(opts: ActorOptions, num_envs: int = 8) -> str:
    """Serves the learner's evaluation requests until the run stops (STOPPED / INTERRUPTED)."""
    ports = Ports.__new__(Ports)
    ports.run = opts.run
    ports.node = open_node(opts.run, f"evaluator-{opts.actor_id}")
    ports.spec_sub = svc.RunSpecSubscriber(ports.node, opts.run)
    ports.control = svc.ControlSubscriber(ports.node, opts.run)
    ports.weights_ready = svc.Listener(svc.open_weights_ready_service(ports.node, opts.run))
    ports.weights_sub = svc.WeightsSubscriber(ports.node, opts.run)
    ports.stash = None
    requests = open_eval_requests_service(ports.node, opts.run)
    req_sub = requests.subscriber_builder().buffer_size(1).create()
    results_service = open_eval_results_service(ports.node, opts.run)
    res_pub = (
        results_service.publisher_builder()
        .initial_max_slice_len(3 * 4096)
        .allocation_strategy(svc.iox.AllocationStrategy.PowerOfTwo)
        .max_loaned_samples(1)
        .backpressure_strategy(svc.iox.BackpressureStrategy.DiscardData)
        .create()
    )
    ready = svc.Notifier(svc.open_rollout_ready_service(ports.node, opts.run))
    try:
        spec = ports.wait_for_spec(opts)
        if spec is None:
            return INTERRUPTED
        # The evaluator's id is not an actor id: check the spec as actor 0 would.
        arch, layout = check_spec(spec, ActorOptions(**{**opts.__dict__, "actor_id": 0}))
        policy = pol.NumpyPolicy(arch, layout)
        player = GreedyPlayer(opts.env_override or spec.env_id, num_envs, opts.max_episode_steps)
        log(opts, f"evaluating for run '{opts.run}' ({spec.env_id}, {num_envs} envs)")
        served = None
        pending: List[Tuple[int, float, int]] = []

        def take_request():
            nonlocal spec
            newest = None
            while True:
                s = req_sub.receive()
                if s is None:
                    break
                try:
                    h = EvalRequest.from_buffer_copy(s.user_header().contents)
                    if h.protocol_version != PROTOCOL_VERSION or h.learner_start_unix_ms != spec.learner_start_unix_ms:
                        continue
                    n = s.payload().len() // 4
                    if h.num_params != policy.num_params or n != policy.num_params:
                        raise svc.ProtocolError(f"an evaluation request of {n} parameters, the policy has {policy.num_params}")
                    w = np.ctypeslib.as_array((ctypes.c_float * n).from_address(s.payload_ptr)).copy()
                    newest = (h, w)
                finally:
                    s.delete()
            return newest

        def send(h: EvalRequest, done: bool, played: int) -> None:
            n = len(pending)
            loan = res_pub.loan_slice_uninit(max(1, 3 * n))
            view = np.ctypeslib.as_array((ctypes.c_float * max(1, 3 * n)).from_address(loan.payload_ptr))
            view[:] = 0.0
            if n:
                view[: 3 * n] = np.asarray(pending, dtype=np.float32).ravel()
            r = loan.user_header().contents
            r.protocol_version, r.evaluator_id = PROTOCOL_VERSION, opts.actor_id
            r.learner_start_unix_ms, r.request_id, r.policy_version = (
                h.learner_start_unix_ms, h.request_id, h.policy_version)
            r.num_results, r.done, r.episodes_played, r._reserved = n, int(done), played, 0
            loan.assume_init().send()
            ready.notify()
            pending.clear()

        queued = None  # a request that superseded the one being played
        while True:
            if Shutdown.requested:
                return INTERRUPTED
            msg = ports.control.poll()
            if msg is not None and msg.learner_start_unix_ms in (0, spec.learner_start_unix_ms):
                return STOPPED
            newer = ports.spec_sub.latest()
            if newer is not None and newer.learner_start_unix_ms != spec.learner_start_unix_ms:
                spec = newer  # a restarted learner: serve it (same environment and network)
                check_spec(spec, ActorOptions(**{**opts.__dict__, "actor_id": 0}))
            got, queued = (queued or take_request()), None
            if got is None or got[0].request_id == served:
                ports.weights_ready.wait(0.02)
                continue
            h, w = got
            served = h.request_id
            if h.num_episodes == 0:
                continue  # a cancel
            policy.load_flat(w)
            last_send = [time.monotonic()]
            played = [0]
            superseded = [None]

            def on_result(k, r, n):
                pending.append((k, r, n))
                played[0] += 1
                if time.monotonic() - last_send[0] >= RESULT_INTERVAL_S:
                    send(h, False, played[0])
                    last_send[0] = time.monotonic()

            stopped = [False]

            def should_stop():
                if Shutdown.requested:
                    return True
                # The learner's stop ends a long evaluation at once (launch kills what
                # lingers 3 s after the learner).
                stop = ports.control.poll()
                if stop is not None and stop.learner_start_unix_ms in (0, spec.learner_start_unix_ms):
                    stopped[0] = True
                    return True
                newer_req = take_request()
                if newer_req is not None and newer_req[0].request_id != h.request_id:
                    superseded[0] = newer_req
                    return True
                return False

            player.play(policy, h.first_seed, h.num_episodes, on_result, should_stop)
            if stopped[0]:
                return STOPPED
            send(h, superseded[0] is None and not Shutdown.requested, played[0])
            queued = superseded[0]
    finally:
        req_sub.delete()
        res_pub.delete()
        ready.close()
        ports.close()



def load_checkpoint(path: str):
    """``policy.json`` + ``policy.safetensors`` of a run directory or its ``checkpoint/``:
    (env_id, arch, layout, flat weights). safetensors is read directly: an 8-byte length,
    a JSON header of dtype/shape/data_offsets per tensor, then the raw little-endian data."""
    d = Path(path)
    if (d / "checkpoint" / "policy.json").exists():
        d = d / "checkpoint"
    meta = json.loads((d / "policy.json").read_text())
    arch = pol.PolicyArch.from_json(json.dumps(meta["arch"]))
    layout = [
        pol.ParamInfo(p["name"], tuple(p["shape"]), int(p["offset"]), int(p["len"]))
        for p in meta["parameters"]
    ]
    raw = (d / "policy.safetensors").read_bytes()
    (hlen,) = np.frombuffer(raw[:8], dtype="<u8")
    header = json.loads(raw[8 : 8 + int(hlen)])
    data = raw[8 + int(hlen) :]
    flat = np.zeros(pol.num_params(layout), dtype=np.float32)
    for p in layout:
        t = header[p.name]
        if t["dtype"] != "F32" or tuple(t["shape"]) != p.shape:
            raise pol.PolicyError(f"{p.name}: {t['dtype']}{t['shape']} in the file, F32{list(p.shape)} expected")
        a, b = t["data_offsets"]
        flat[p.offset : p.offset + p.length] = np.frombuffer(data[a:b], dtype="<f4")
    return meta["env_id"], arch, layout, flat


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m proxima_actor.evaluator",
        description="Play greedy episodes of a saved proxima policy on Gymnasium's own environment.",
    )
    p.add_argument("--checkpoint", required=True, help="a run directory or its checkpoint/")
    p.add_argument("--env", default=None, help="environment (default: the policy's env_id)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="episode i is seeded SEED + i")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--max-episode-steps", type=int, default=None)
    a = p.parse_args(argv)
    env_id, arch, layout, flat = load_checkpoint(a.checkpoint)
    policy = pol.NumpyPolicy(arch, layout)
    policy.load_flat(flat)
    player = GreedyPlayer(a.env or env_id, a.num_envs, a.max_episode_steps)
    res = player.play(policy, a.seed, a.episodes)
    player.close()
    rets = [res[k][0] for k in sorted(res)]
    sd = statistics.pstdev(rets) if len(rets) > 1 else 0.0
    print(f"episodes: {len(rets)} on gymnasium {a.env or env_id}")
    print(f"mean return: {statistics.mean(rets):.2f}")
    print(f"std: {sd:.2f}  min: {min(rets):.2f}  max: {max(rets):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
