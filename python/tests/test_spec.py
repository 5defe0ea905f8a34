"""The run-spec codec and the rollout layout on their own (no Rust side needed)."""

import numpy as np
import pytest

from proxima_actor import spec as specmod
from proxima_actor import wire
from proxima_actor.actor import actor_seed


def _spec(**kw):
    base = dict(
        protocol_version=wire.PROTOCOL_VERSION, run_name="r", env_id="CartPole-v1", obs_dim=4,
        action=specmod.ActionShape("discrete", 2), policy_json="{}", num_params=10,
        num_actors=1, num_envs=8, rollout_steps=64, synchronous=False,
        segments_per_version=2, seed=7, learner_pid=1, learner_start_unix_ms=2**41 + 5,
    )
    base.update(kw)
    return specmod.RunSpec(**base)


def test_round_trip_and_varints():
    for v in [0, 250, 251, 2**16 - 1, 2**16, 2**32 - 1, 2**32, 2**64 - 1]:
        s = _spec(seed=v)
        assert specmod.decode(specmod.encode(s)) == s
    # bincode's varint: 250 is one byte, 251 announces a u16.
    assert specmod._varint(250) == b"\xfa" and specmod._varint(251) == b"\xfb\xfb\x00"


def test_version_mismatch_is_reported_first():
    data = bytearray(specmod.encode(_spec()))
    data[0] = wire.PROTOCOL_VERSION + 1
    with pytest.raises(specmod.VersionMismatch):
        specmod.decode(bytes(data) + b"junk")


def test_bad_fields_are_refused():
    for bad in [dict(num_actors=0), dict(num_actors=65), dict(segments_per_version=0),
                dict(run_name="a b"), dict(action=specmod.ActionShape("discrete", 1)),
                dict(num_params=0), dict(obs_dim=0)]:
        with pytest.raises(specmod.SpecError):
            specmod.encode(_spec(**bad))


def test_layout_split_is_row_major_views():
    l = wire.RolloutLayout(3, 2, 4, 1)
    p = np.zeros(l.payload_len(), np.float32)
    s = l.split(p)
    s["rewards"][1, 0] = 5.0
    assert p[l.ranges()["rewards"][0] + 2] == 5.0
    l.sentinel_fill(p)
    assert np.isnan(p[: l.ranges()["final_observations"][0]]).all()
    assert (p[l.ranges()["final_observations"][0]:] == 0).all()


def test_actor_seed_is_the_rust_splitmix():
    # proxima_rollout::actor_seed(1, 0), (42, 3) and (u64::MAX, 63), as the Rust function
    # computes them.
    assert actor_seed(1, 0) == 16490336266968443936
    assert actor_seed(42, 3) == 6349198060258255764
    assert actor_seed(2**64 - 1, 63) == 11416007733821832204
