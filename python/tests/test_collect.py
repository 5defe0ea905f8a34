"""The collector on Gymnasium's environments: every section as the learner reads it."""

import numpy as np
import pytest

from proxima_actor import policy as pol
from proxima_actor.collect import Collector, EnvFailure
from proxima_actor.envs import EnvMismatch, make_vec_env
from proxima_actor.wire import RolloutLayout


def _policy(obs_dim, dist, seed=0):
    arch = pol.PolicyArch.from_json(
        '{"obs_dim": %d, "action": {"kind": "%s", "%s": %d}, "hidden": 16, "activation": "tanh",'
        ' "dropout": 0.0, "shared_backbone": false, "init": "orthogonal"}'
        % (obs_dim, dist.kind, "num_actions" if dist.is_discrete else "action_dim", dist.size)
    )
    p = pol.NumpyPolicy(arch, pol.param_layout(arch))
    p.load_flat(np.random.default_rng(seed).uniform(-0.3, 0.3, p.num_params).astype(np.float32))
    return p


def _collect(env_id, t, e, dist, obs_dim, seed=3, **kw):
    layout = RolloutLayout(t, e, obs_dim, dist.action_dim)
    payload = np.empty(layout.payload_len(), np.float32)
    layout.sentinel_fill(payload)
    s = layout.split(payload)
    c = Collector(env_id, e, dist, seed, **kw)
    c.collect(_policy(obs_dim, dist), t, s)
    return c, s, payload, layout


def _check_like_the_learner(s, c, layout, num_actions=None):
    """The checks of ``validate_rollout`` that a collector can get wrong."""
    fixed = layout.ranges()["episode_returns"][0]
    for name in ("observations", "actions", "behavior_log_probs", "behavior_values", "rewards",
                 "terminated", "truncated", "final_observations"):
        assert np.isfinite(s[name]).all(), name
    assert set(np.unique(s["terminated"])) <= {0.0, 1.0}
    assert set(np.unique(s["truncated"])) <= {0.0, 1.0}
    done = (s["terminated"] + s["truncated"]) > 0
    assert not (s["terminated"] * s["truncated"]).any(), "an ending is either kind, not both"
    assert (s["final_observations"][~done] == 0).all()
    assert done.sum() == len(c.episode_returns) == len(c.episode_lengths)
    if num_actions is not None:
        a = s["actions"]
        assert ((a == np.round(a)) & (a >= 0) & (a < num_actions)).all()
        assert (s["behavior_log_probs"] <= 1e-5).all()
    assert all(1 <= n for n in c.episode_lengths)


def test_cartpole_rollout_sections():
    dist = pol.Distribution("categorical", 2)
    c, s, payload, layout = _collect("CartPole-v1", 200, 4, dist, 4)
    _check_like_the_learner(s, c, layout, num_actions=2)
    done = (s["terminated"] + s["truncated"]) > 0
    assert done.sum() > 0, "a random policy ends CartPole episodes within 200 steps"
    # Where an episode ended, the next observation row is the reset one and the final
    # observation lies outside CartPole's termination bounds (|x| > 2.4 or |theta| > 0.2095).
    for t, i in zip(*np.nonzero(s["terminated"])):
        f = s["final_observations"][t, i]
        assert abs(f[0]) > 2.4 or abs(f[2]) > 0.2094
        assert (np.abs(s["observations"][t + 1, i]) <= 0.05).all(), "a reset observation"
    # Returns: CartPole gives 1 per step.
    np.testing.assert_array_equal(c.episode_returns, c.episode_lengths)
    assert s["rewards"].min() == 1.0


def test_bootstrap_row_and_continuity():
    dist = pol.Distribution("categorical", 2)
    c, s, _, _ = _collect("CartPole-v1", 10, 3, dist, 4)
    np.testing.assert_array_equal(s["observations"][10], c.obs)


def test_seeding_is_reproducible_and_per_env():
    dist = pol.Distribution("categorical", 2)
    _, a, _, _ = _collect("CartPole-v1", 20, 3, dist, 4, seed=11)
    _, b, _, _ = _collect("CartPole-v1", 20, 3, dist, 4, seed=11)
    np.testing.assert_array_equal(a["observations"], b["observations"])
    np.testing.assert_array_equal(a["actions"], b["actions"])
    # Env i is reset with seed + i: env 1 of seed 11 starts where env 0 of seed 12 does.
    _, c12, _, _ = _collect("CartPole-v1", 1, 1, dist, 4, seed=12)
    np.testing.assert_array_equal(a["observations"][0, 1], c12["observations"][0, 0])


def test_truncation_is_kept_apart_from_termination():
    dist = pol.Distribution("categorical", 2)
    # The unregistered corridor by entry point, with a time limit of 3 steps.
    c, s, _, layout = _collect("toy_envs:Corridor", 40, 4, dist, 2, max_episode_steps=3)
    _check_like_the_learner(s, c, layout, num_actions=2)
    assert s["truncated"].sum() > 0
    for t, i in zip(*np.nonzero(s["truncated"])):
        f = s["final_observations"][t, i]
        assert f[1] == 1.0  # a real observation of the corridor, not zeros
        assert f[0] < 1.0  # not at the end: truncated, not terminated
    assert s["observations"].dtype == np.float32
    assert max(c.episode_lengths) <= 3


def test_continuous_actions_are_clipped_for_stepping_only():
    dist = pol.Distribution("diag_gaussian", 1)
    layout = RolloutLayout(50, 2, 3, 1)
    payload = np.empty(layout.payload_len(), np.float32)
    layout.sentinel_fill(payload)
    s = layout.split(payload)
    c = Collector("Pendulum-v1", 2, dist, 0)
    p = _policy(3, dist)
    p.tensors["log_std"][:] = 1.5  # wide: many samples beyond Pendulum's torque bound of 2
    c.collect(p, 50, s)
    _check_like_the_learner(s, c, layout)
    assert np.abs(s["actions"]).max() > 2.0, "the sample is sent unclipped"
    params, _ = p.forward(s["observations"][:50].reshape(-1, 3))
    np.testing.assert_allclose(
        pol.log_prob(dist, params, s["actions"].reshape(-1, 1)),
        s["behavior_log_probs"].ravel(), atol=1e-5,
    )
    assert s["truncated"].sum() == 0 and s["terminated"].sum() == 0  # 200-step episodes
    # Pendulum's reward lies in [-16.27, 0].
    assert s["rewards"].max() <= 0.0 and s["rewards"].min() >= -16.3


def test_a_raising_environment_is_an_env_failure():
    dist = pol.Distribution("categorical", 2)
    with pytest.raises(EnvFailure, match="toy_envs:Exploding raised RuntimeError: the simulator exploded"):
        _collect("toy_envs:Exploding", 10, 1, dist, 2)


def test_spaces_that_do_not_fit():
    dist = pol.Distribution("categorical", 3)
    with pytest.raises(EnvMismatch):
        Collector("CartPole-v1", 1, dist, 0)
    envs = make_vec_env("CartPole-v1", 2)
    assert envs.metadata["autoreset_mode"].name == "SAME_STEP"
    envs.close()
