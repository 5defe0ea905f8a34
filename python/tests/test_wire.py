"""The Python wire definitions against what ``proxima-protocol`` says (PROXIMA_WIRE_JSON)."""

import ctypes

import pytest

from conftest import rust_fixture
from proxima_actor import run as runmod
from proxima_actor import spec as specmod
from proxima_actor import wire
from proxima_actor.services import Names, Settings


@pytest.fixture(scope="module")
def rust():
    return rust_fixture("PROXIMA_WIRE_JSON")


def test_constants(rust):
    assert wire.PROTOCOL_VERSION == rust["protocol_version"]
    assert wire.MAX_ACTORS == rust["max_actors"] == Settings.MAX_ACTORS
    assert wire.COMMAND_STOP == rust["command_stop"]
    assert wire.COMMAND_REFILL == rust["command_refill"]
    assert {str(k): v for k, v in wire.STOP_REASONS.items()} == rust["stop_reasons"]
    assert wire.MAX_ROLLOUT_FLOATS == rust["max_rollout_floats"]
    for name, value in rust["spec_limits"].items():
        assert getattr(specmod, name) == value, name


@pytest.mark.parametrize(
    "name", ["WeightsHeader", "RolloutHeader", "ControlMessage", "EvalRequest", "EvalResultHeader"]
)
def test_structs_have_the_rust_layout(rust, name):
    r = rust["structs"][name]
    py = wire.STRUCTS[name]
    assert ctypes.sizeof(py) == r["size"], name
    assert ctypes.alignment(py) == r["align"], name
    py_fields = [(f, getattr(py, f).offset, getattr(py, f).size) for f, _ in py._fields_]
    rust_fields = [(f["name"], f["offset"], f["size"]) for f in r["fields"]]
    assert py_fields == rust_fields, name
    assert py.type_name() == r["type_name"], name
    assert set(wire.STRUCTS) == set(rust["structs"]), "a wire struct is missing on one side"


def test_sections_and_ranges(rust):
    assert [list(s) for s in wire.SECTIONS] == rust["sections"]
    for l in rust["layouts"]:
        layout = wire.RolloutLayout(l["num_steps"], l["num_envs"], l["obs_dim"], l["action_dim"])
        assert layout.payload_len() == l["payload_len"]
        assert {k: list(v) for k, v in layout.ranges().items()} == l["ranges"]
        # The numpy views cover the same ranges.
        import numpy as np

        payload = np.arange(layout.payload_len(), dtype=np.float32)
        views = layout.split(payload)
        for name, (a, b) in l["ranges"].items():
            v = views[name].ravel()
            assert v.size == b - a and (v.size == 0 or (v[0] == a and v[-1] == b - 1)), name


def _spec_from_rust(fields):
    action = fields["action"]
    (kind, body), = action.items()
    shape = specmod.ActionShape(
        "discrete" if kind == "Discrete" else "continuous",
        body["num_actions"] if kind == "Discrete" else body["dim"],
    )
    return specmod.RunSpec(**{**fields, "action": shape})


def test_run_spec_decodes_and_encodes_as_rust(rust):
    assert len(rust["specs"]) >= 3
    rust_fields = set(rust["specs"][0]["fields"].keys())
    assert rust_fields == set(specmod.field_names()), "RunSpec's fields changed"
    for case in rust["specs"]:
        data = bytes.fromhex(case["hex"])
        decoded = specmod.decode(data)
        assert decoded == _spec_from_rust(case["fields"])
        assert specmod.encode(decoded) == data
        # Truncated or extended bytes are refused.
        with pytest.raises(specmod.SpecError):
            specmod.decode(data[:-1])
        with pytest.raises(specmod.SpecError):
            specmod.decode(data + b"\x00")


def test_run_isolation(rust):
    r = rust["run"]
    assert runmod.shm_prefix(r["name"]) == r["shm_prefix"]
    assert str(runmod.run_root(r["name"])) == r["run_root"]
    assert runmod.shm_prefix(r["name"], r["domain"]) == r["domain_shm_prefix"]
    assert str(runmod.run_root(r["name"], r["domain"])) == r["domain_run_root"]
    assert runmod.DOMAIN_ENV == r["domain_env"]
    assert runmod.MAX_RUN_NAME_LEN == r["max_run_name_len"] == specmod.MAX_RUN_NAME_LEN
    assert runmod.MAX_NODE_NAME_LEN == r["max_node_name_len"]


def test_service_names_and_settings(rust):
    for k, v in rust["names"].items():
        assert getattr(Names, k) == v, k
    for k, v in rust["settings"].items():
        assert getattr(Settings, k) == v, k
