"""Shared helpers of the Python actor's tests.

Tests that compare with the Rust side read a JSON file that ``tests/tests/python_actor.rs``
writes and names in an environment variable. Run alone (``scripts/python-actor-env -m
pytest python/tests``) they are skipped; run from the Rust test, which sets
``PROXIMA_REQUIRE_FIXTURES=1``, a missing file is a failure.
"""

import json
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def rust_fixture(var: str):
    path = os.environ.get(var)
    if not path:
        if os.environ.get("PROXIMA_REQUIRE_FIXTURES") == "1":
            pytest.fail(f"{var} is not set: the Rust side did not write its fixture")
        pytest.skip(f"{var} not set (written by cargo test -p proxima-tests --test python_actor)")
    with open(path) as f:
        return json.load(f)
