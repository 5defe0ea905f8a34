"""The numpy policy against the Rust ``HostPolicy`` (PROXIMA_POLICY_JSON), and its
distributions on their own."""

import math

import numpy as np
import pytest

from conftest import rust_fixture
from proxima_actor import policy as pol


@pytest.fixture(scope="module")
def rust():
    return rust_fixture("PROXIMA_POLICY_JSON")


def _policy(case):
    arch = pol.PolicyArch.from_json(case["policy_json"])
    layout = pol.param_layout(arch, case["num_params"])
    p = pol.NumpyPolicy(arch, layout)
    p.load_flat(np.array(case["weights"], dtype=np.float32))
    return arch, layout, p


def test_there_are_cases(rust):
    kinds = {pol.PolicyArch.from_json(c["policy_json"]).action.kind for c in rust["cases"]}
    assert kinds == {"categorical", "diag_gaussian"}


def test_parameter_layout_is_the_rust_one(rust):
    for case in rust["cases"]:
        arch, layout, _ = _policy(case)
        mine = [
            {"name": p.name, "shape": list(p.shape), "offset": p.offset, "len": p.length}
            for p in layout
        ]
        assert mine == case["layout"], case["policy_json"]
        assert pol.num_params(layout) == case["num_params"]


def test_forward_pass_equals_host_policy(rust):
    for case in rust["cases"]:
        arch, _, p = _policy(case)
        n, d = case["n"], arch.obs_dim
        obs = np.array(case["obs"], dtype=np.float32).reshape(n, d)
        params, values = p.forward(obs)
        want_params = np.array(case["params"], dtype=np.float32).reshape(n, arch.action.param_dim)
        want_values = np.array(case["values"], dtype=np.float32)
        np.testing.assert_allclose(params, want_params, rtol=1e-5, atol=2e-5, err_msg=case["policy_json"])
        np.testing.assert_allclose(values, want_values, rtol=1e-5, atol=2e-5, err_msg=case["policy_json"])
        only, none = p.forward(obs, values=False)
        assert none is None
        np.testing.assert_array_equal(only, params)


def test_distributions_equal_rust(rust):
    for case in rust["cases"]:
        arch, _, p = _policy(case)
        n, dist = case["n"], arch.action
        params = np.array(case["params"], dtype=np.float32).reshape(n, dist.param_dim)
        actions = np.array(case["actions"], dtype=np.float32).reshape(n, dist.action_dim)
        np.testing.assert_allclose(
            pol.log_prob(dist, params, actions), case["log_probs"], rtol=1e-5, atol=1e-5
        )
        np.testing.assert_allclose(pol.entropy(dist, params), case["entropies"], rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(
            pol.greedy(dist, params), np.array(case["greedy"], dtype=np.float32).reshape(n, -1)
        )


# --- on their own ----------------------------------------------------------------------


def test_categorical_by_hand():
    d = pol.Distribution("categorical", 2)
    logits = np.array([[0.0, math.log(3.0)]], dtype=np.float32)  # p = [1/4, 3/4]
    assert abs(pol.log_prob(d, logits, np.array([[1.0]]))[0] - math.log(0.75)) < 1e-6
    assert abs(pol.entropy(d, logits)[0] - 0.5623351) < 1e-6
    assert pol.greedy(d, np.array([[0.5, 0.5]], dtype=np.float32))[0, 0] == 0.0
    rng = np.random.default_rng(1)
    many = np.repeat(logits, 8000, axis=0)
    a, lp = pol.sample(d, many, rng)
    np.testing.assert_allclose(lp, pol.log_prob(d, many, a), atol=1e-6)
    ones = (a[:, 0] == 1).sum()
    assert 5800 < ones < 6200  # 6000 expected, standard deviation 39


def test_gaussian_by_hand_and_moments():
    d = pol.Distribution("diag_gaussian", 2)
    params = np.array([[0.0, 1.0, 0.0, math.log(2.0)]], dtype=np.float32)
    want = -0.5 - math.log(2.0) - 2 * pol.HALF_LN_2PI
    assert abs(pol.log_prob(d, params, np.array([[1.0, 1.0]]))[0] - want) < 1e-6
    assert abs(pol.entropy(d, params)[0] - (1.0 + 2 * pol.HALF_LN_2PI + math.log(2.0))) < 1e-6
    np.testing.assert_array_equal(pol.greedy(d, params), [[0.0, 1.0]])
    one = pol.Distribution("diag_gaussian", 1)
    many = np.repeat(np.array([[2.0, math.log(0.5)]], dtype=np.float32), 100_000, axis=0)
    a, lp = pol.sample(one, many, np.random.default_rng(7))
    np.testing.assert_allclose(lp, pol.log_prob(one, many, a), atol=1e-5)
    assert abs(a.mean() - 2.0) < 0.01 and abs(a.std() - 0.5) < 0.01


def test_observation_normaliser_applies_when_the_layout_has_it():
    arch = pol.PolicyArch.from_json(
        '{"obs_dim": 3, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 8,'
        ' "activation": "tanh", "dropout": 0.0, "shared_backbone": false, "init": "orthogonal"}'
    )
    base = pol.param_layout(arch)
    assert not any(p.name.startswith("obs_rms.") for p in base)
    n_base = pol.num_params(base)
    layout = pol.param_layout(arch, n_base + 3 + 3 + 1)
    assert [p.name for p in layout[-3:]] == ["obs_rms.mean", "obs_rms.var", "obs_rms.count"]
    rng = np.random.default_rng(0)
    flat = rng.uniform(-0.5, 0.5, pol.num_params(layout)).astype(np.float32)
    mean, var = np.array([1.0, -2.0, 0.5], np.float32), np.array([4.0, 0.25, 1e-4], np.float32)
    flat[layout[-3].offset : layout[-3].offset + 3] = mean
    flat[layout[-2].offset : layout[-2].offset + 3] = var
    flat[layout[-1].offset] = 100.0
    with_norm = pol.NumpyPolicy(arch, layout)
    with_norm.load_flat(flat)
    plain = pol.NumpyPolicy(arch, base)
    plain.load_flat(flat[:n_base])
    obs = np.array([[3.0, -1.0, 0.6], [1.0, -2.0, 50.0]], dtype=np.float32)
    z = np.clip((obs - mean) / np.sqrt(var + 1e-8), -10, 10)
    np.testing.assert_allclose(with_norm.forward(obs)[0], plain.forward(z)[0], rtol=1e-6)
    assert z[1, 2] == 10.0  # clipped


def test_bad_weights_are_refused():
    arch = pol.PolicyArch.from_json(
        '{"obs_dim": 2, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 4,'
        ' "activation": "relu", "dropout": 0.0, "shared_backbone": true, "init": "orthogonal"}'
    )
    p = pol.NumpyPolicy(arch, pol.param_layout(arch))
    with pytest.raises(pol.PolicyError):
        p.load_flat(np.zeros(p.num_params + 1, np.float32))
    bad = np.zeros(p.num_params, np.float32)
    bad[3] = np.nan
    with pytest.raises(pol.PolicyError):
        p.load_flat(bad)
    with pytest.raises(pol.PolicyError):
        pol.PolicyArch.from_json('{"obs_dim": 2}')
