"""Python ports against Rust ports on a live run (PROXIMA_LIVE_JSON): the Rust test created
every service through ``proxima-protocol`` and published a spec, weights and a stop; this
test opens the services with the Python settings, compares their static configuration,
receives the three messages and publishes rollouts, which the Rust side validates. It
keeps its publisher until the Rust side writes PROXIMA_LIVE_DONE."""

import os
import time

import numpy as np
import pytest

from conftest import rust_fixture
from proxima_actor import policy as pol
from proxima_actor import services as svc
from proxima_actor.collect import Collector
from proxima_actor.run import open_node
from proxima_actor.wire import PROTOCOL_VERSION


@pytest.fixture(scope="module")
def live():
    return rust_fixture("PROXIMA_LIVE_JSON")


def _wait_for(fn, what, timeout=20.0):
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        v = fn()
        if v is not None:
            return v
        time.sleep(0.01)
    pytest.fail(f"nothing received on {what} within {timeout} s")


def test_live_run(live):
    run = live["run"]
    node = open_node(run, "python-side")
    S = svc.Settings
    # (service, open function, max_publishers, max_subscribers, history, buffer, borrowed, overflow)
    pubsub = [
        (svc.open_run_spec_service, S.RUN_SPEC_MAX_PUBLISHERS, S.BROADCAST_MAX_SUBSCRIBERS, 1, 1, 1, True),
        (svc.open_weights_service, S.WEIGHTS_MAX_PUBLISHERS, S.BROADCAST_MAX_SUBSCRIBERS, 1, 1, S.WEIGHTS_MAX_BORROWED, True),
        (svc.open_rollouts_service, S.ROLLOUT_MAX_PUBLISHERS, S.ROLLOUT_MAX_SUBSCRIBERS, 0, S.ROLLOUT_BUFFER, S.ROLLOUT_MAX_BORROWED, False),
        (svc.open_control_service, S.CONTROL_MAX_PUBLISHERS, S.BROADCAST_MAX_SUBSCRIBERS, 1, 1, 1, True),
    ]
    for open_fn, pubs, subs, history, buffer, borrowed, overflow in pubsub:
        c = open_fn(node, run).static_config
        got = (c.max_publishers, c.max_subscribers, c.history_size, c.subscriber_max_buffer_size,
               c.subscriber_max_borrowed_samples, c.has_safe_overflow, c.max_nodes)
        assert got == (pubs, subs, history, buffer, borrowed, overflow, S.MAX_NODES), open_fn.__name__
    for open_fn, notifiers, listeners in [
        (svc.open_rollout_ready_service, S.ROLLOUT_READY_MAX_NOTIFIERS, S.ROLLOUT_READY_MAX_LISTENERS),
        (svc.open_weights_ready_service, S.WEIGHTS_READY_MAX_NOTIFIERS, S.WEIGHTS_READY_MAX_LISTENERS),
    ]:
        c = open_fn(node, run).static_config
        assert (c.max_notifiers, c.max_listeners, c.max_nodes) == (notifiers, listeners, S.MAX_NODES)

    spec_sub = svc.RunSpecSubscriber(node, run)
    control = svc.ControlSubscriber(node, run)
    weights_sub = svc.WeightsSubscriber(node, run)
    ready = svc.Listener(svc.open_weights_ready_service(node, run))

    spec = _wait_for(spec_sub.latest, "run_spec")
    want = live["spec"]
    for k, v in want.items():
        if k == "action":
            (kind, body), = v.items()
            assert (spec.action.kind, spec.action.size) == (
                kind.lower(),
                body.get("num_actions", body.get("dim")),
            )
        else:
            assert getattr(spec, k) == v, k

    arch = pol.PolicyArch.from_json(spec.policy_json)
    policy = pol.NumpyPolicy(arch, pol.param_layout(arch, spec.num_params))
    weights = np.zeros(spec.num_params, dtype=np.float32)
    version = _wait_for(lambda: weights_sub.receive_newer(None, weights), "weights")
    assert version == live["weights_version"]
    assert weights_sub.learner_start_unix_ms == spec.learner_start_unix_ms
    np.testing.assert_array_equal(weights, np.array(live["weights"], dtype=np.float32))
    assert weights_sub.receive_newer(version, weights) is None
    policy.load_flat(weights)

    stop = _wait_for(control.poll, "control")
    assert (stop.protocol_version, stop.command, stop.reason) == (PROTOCOL_VERSION, 1, 1)
    assert stop.learner_start_unix_ms == spec.learner_start_unix_ms
    ready.wait(0.01)

    layout = spec.layout()
    publisher = svc.RolloutPublisher(node, run, layout)
    collector = Collector(spec.env_id, spec.num_envs, arch.action, seed=spec.seed)
    for seq in range(live["num_rollouts"]):
        loan = publisher.loan()
        collector.collect(policy, layout.num_steps, loan.sections)
        loan.set_episodes(collector.episode_returns, collector.episode_lengths)
        h = loan.header
        h.actor_id, h.seq, h.policy_version = 0, seq, version
        h.learner_start_unix_ms = spec.learner_start_unix_ms
        assert loan.send() == 1, "the Rust subscriber did not get the rollout"
    done = os.environ["PROXIMA_LIVE_DONE"]
    start = time.monotonic()
    while not os.path.exists(done) and time.monotonic() - start < 60:
        time.sleep(0.01)
    assert open(done).read() == "ok", "the Rust side rejected a rollout"
    for port in (publisher, ready, weights_sub, control, spec_sub):
        port.close()
    collector.close()
