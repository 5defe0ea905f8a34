"""The evaluator actor: greedy episodes by seed, a checkpoint read from disk, and the
evaluator process serving a request over the proposed services (this test plays the
learner's part in Python)."""

import ctypes
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from proxima_actor import policy as pol
from proxima_actor import services as svc
from proxima_actor import spec as specmod
from proxima_actor import evaluator as ev
from proxima_actor.run import leave_run, leftover_files, open_node
from proxima_actor.wire import COMMAND_STOP, PROTOCOL_VERSION, ControlMessage

ARCH = {"obs_dim": 4, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 16,
        "activation": "tanh", "dropout": 0.0, "shared_backbone": False, "init": "orthogonal",
        "log_std_init": 0.0}


def _policy(seed=1):
    arch = pol.PolicyArch.from_json(json.dumps(ARCH))
    p = pol.NumpyPolicy(arch, pol.param_layout(arch))
    flat = np.random.default_rng(seed).uniform(-0.5, 0.5, p.num_params).astype(np.float32)
    p.load_flat(flat)
    return p, flat


def test_greedy_episodes_follow_their_seeds_whatever_the_number_of_envs():
    p, _ = _policy()
    one = ev.GreedyPlayer("CartPole-v1", 1).play(p, 100, 6)
    four = ev.GreedyPlayer("CartPole-v1", 4).play(p, 100, 6)
    assert one == four and sorted(one) == list(range(6))
    # Episode k is Gymnasium's CartPole reset with seed 100 + k, played greedily.
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=103)
    total, n = 0.0, 0
    while True:
        params, _ = p.forward(np.asarray(obs, np.float32)[None], values=False)
        obs, r, term, trunc, _ = env.step(int(params[0].argmax()))
        total, n = total + r, n + 1
        if term or trunc:
            break
    assert one[3] == (total, n)


def test_checkpoint_files_are_read(tmp_path):
    p, flat = _policy(3)
    layout = p.layout
    header, blobs, off = {}, [], 0
    for q in layout:
        b = flat[q.offset : q.offset + q.length].astype("<f4").tobytes()
        header[q.name] = {"dtype": "F32", "shape": list(q.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    (tmp_path / "checkpoint").mkdir()
    (tmp_path / "checkpoint" / "policy.safetensors").write_bytes(
        len(h).to_bytes(8, "little") + h + b"".join(blobs))
    params = [{"name": q.name, "shape": list(q.shape), "offset": q.offset, "len": q.length} for q in layout]
    (tmp_path / "checkpoint" / "policy.json").write_text(json.dumps(
        {"format": "proxima-policy-v1", "env_id": "CartPole-v1", "arch": ARCH, "parameters": params}))
    env_id, arch, lay, got = ev.load_checkpoint(str(tmp_path))
    assert env_id == "CartPole-v1" and lay == layout
    np.testing.assert_array_equal(got, flat)
    out = subprocess.run([sys.executable, "-m", "proxima_actor.evaluator", "--checkpoint", str(tmp_path),
                          "--episodes", "5", "--seed", "100"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    want = np.mean([r for r, _ in ev.GreedyPlayer("CartPole-v1", 2).play(p, 100, 5).values()])
    assert f"mean return: {want:.2f}" in out.stdout




def test_evaluator_process_serves_a_request_and_stops():
    run = f"pyev{os.getpid()}"
    p, flat = _policy(5)
    node = open_node(run, "learner-stand-in")
    stamp = int(time.time() * 1000)
    spec = specmod.RunSpec(
        protocol_version=PROTOCOL_VERSION, run_name=run, env_id="CartPole-v1", obs_dim=4,
        action=specmod.ActionShape("discrete", 2), policy_json=json.dumps(ARCH),
        num_params=p.num_params, num_actors=1, num_envs=4, rollout_steps=8, synchronous=False,
        segments_per_version=1, seed=1, learner_pid=os.getpid(), learner_start_unix_ms=stamp)
    data = specmod.encode(spec)
    spec_pub = svc.open_run_spec_service(node, run).publisher_builder() \
        .initial_max_slice_len(svc.Settings.RUN_SPEC_MAX_BYTES).max_loaned_samples(1).create()
    s = spec_pub.loan_slice_uninit(len(data))
    ctypes.memmove(s.payload_ptr, data, len(data))
    s.assume_init().send()
    req_pub = ev.open_eval_requests_service(node, run).publisher_builder() \
        .initial_max_slice_len(p.num_params).max_loaned_samples(1).create()
    results = ev.open_eval_results_service(node, run).subscriber_builder().buffer_size(8).create()
    control_pub = svc.open_control_service(node, run).publisher_builder().max_loaned_samples(1).create()
    wake = svc.Notifier(svc.open_weights_ready_service(node, run))
    child = subprocess.Popen([sys.executable, "-m", "proxima_actor", "--run", run, "--evaluator",
                              "--learner-timeout", "30"], stderr=subprocess.PIPE, text=True)
    try:
        r = req_pub.loan_slice_uninit(p.num_params)
        np.ctypeslib.as_array((ctypes.c_float * p.num_params).from_address(r.payload_ptr))[:] = flat
        h = r.user_header().contents
        h.protocol_version, h.num_episodes, h.learner_start_unix_ms = PROTOCOL_VERSION, 10, stamp
        h.request_id, h.policy_version, h.first_seed, h.num_params = 1, 7, 500, p.num_params
        r.assume_init().send()
        got, done = {}, False
        start = time.monotonic()
        while not done and time.monotonic() - start < 60:
            spec_pub.update_connections()
            req_pub.update_connections()
            wake.notify()
            x = results.receive()
            if x is None:
                time.sleep(0.01)
                continue
            rh = ev.EvalResultHeader.from_buffer_copy(x.user_header().contents)
            vals = np.ctypeslib.as_array((ctypes.c_float * (3 * max(1, rh.num_results))).from_address(x.payload_ptr)).copy()
            x.delete()
            assert (rh.request_id, rh.policy_version, rh.learner_start_unix_ms) == (1, 7, stamp)
            for k, ret, n in vals[: 3 * rh.num_results].reshape(-1, 3):
                got[int(k)] = (float(ret), int(n))
            done = bool(rh.done)
        assert done, "no final result"
        want = ev.GreedyPlayer("CartPole-v1", 1).play(p, 500, 10)
        assert got == {k: (float(np.float32(r)), n) for k, (r, n) in want.items()}
        stop = ControlMessage(PROTOCOL_VERSION, COMMAND_STOP, stamp, 1, 0)
        control_pub.send_copy(stop)
        wake.notify()
        assert child.wait(timeout=30) == 0, child.stderr.read()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        for port in (results, req_pub, spec_pub, control_pub):
            port.delete()
        wake.close()
        del results, req_pub, spec_pub, control_pub, wake, node
        leave_run(run)
    assert leftover_files(run) == []
