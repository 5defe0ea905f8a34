"""The run spec (``protocol/src/spec.rs``): its fields and its bincode 2 encoding.

The learner encodes :class:`RunSpec` with bincode 2's ``standard()`` configuration through
serde: little-endian varint integers (a value below 251 is one byte; 251, 252, 253 and 254
announce a u16, u32, u64 or u128 that follows in little endian), ``bool`` as one byte 0 or
1, a ``String`` as its varint byte length then UTF-8, an enum as its varint variant index
then its fields, a struct as its fields in declaration order. This module decodes (and,
for tests and tools, encodes) exactly the fields of ``RunSpec`` in that order; the Rust
side's encoding of sample specs is compared with it in ``python/tests/test_wire.py``.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Tuple

from .wire import MAX_ACTORS, PROTOCOL_VERSION, RolloutLayout

#: ``spec::MAX_RUN_SPEC_BYTES``.
MAX_RUN_SPEC_BYTES = 16 * 1024
#: ``spec::MAX_PARAMS``.
MAX_PARAMS = 1 << 28
#: ``spec::MAX_ACTIONS``.
MAX_ACTIONS = 1 << 24
#: ``spec::MAX_ENV_ID_LEN``.
MAX_ENV_ID_LEN = 128
#: ``spec::MAX_ACTION_DIM``.
MAX_ACTION_DIM = 1 << 16
#: ``run::MAX_RUN_NAME_LEN``.
MAX_RUN_NAME_LEN = 24

_RUN_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


class SpecError(ValueError):
    """A run spec that cannot be decoded or that fails validation."""


class VersionMismatch(SpecError):
    """The spec was written by a learner of another protocol version."""

    def __init__(self, theirs: int) -> None:
        super().__init__(
            f"the learner speaks protocol version {theirs} and this actor {PROTOCOL_VERSION}; "
            "use a Python actor of the same checkout as the learner"
        )
        self.theirs = theirs


@dataclass(frozen=True)
class ActionShape:
    """``ActionShape``: ``Discrete { num_actions }`` (variant 0) or ``Continuous { dim }``
    (variant 1)."""

    kind: str  # "discrete" | "continuous"
    size: int  # num_actions, or dim

    @property
    def wire_dim(self) -> int:
        """Values per action in a rollout: 1, or ``dim``."""
        return 1 if self.kind == "discrete" else self.size

    def __str__(self) -> str:
        if self.kind == "discrete":
            return f"Discrete({self.size})"
        return f"Box(shape=({self.size},))"


@dataclass(frozen=True)
class RunSpec:
    """The learner's description of a run, field for field as ``proxima_protocol::RunSpec``."""

    protocol_version: int
    run_name: str
    env_id: str
    obs_dim: int
    action: ActionShape
    policy_json: str
    num_params: int
    num_actors: int
    num_envs: int
    rollout_steps: int
    synchronous: bool
    segments_per_version: int
    seed: int
    learner_pid: int
    learner_start_unix_ms: int

    def layout(self) -> RolloutLayout:
        return RolloutLayout(self.rollout_steps, self.num_envs, self.obs_dim, self.action.wire_dim)

    def validate(self) -> None:
        """The checks of ``RunSpec::validate``, with the same field names."""

        def bad(name: str, problem: str) -> SpecError:
            return SpecError(f"bad run spec field {name}: {problem}")

        if self.protocol_version != PROTOCOL_VERSION:
            raise VersionMismatch(self.protocol_version)
        if not (1 <= len(self.run_name) <= MAX_RUN_NAME_LEN and _RUN_NAME.match(self.run_name)):
            raise bad("run_name", f"{self.run_name!r} is not 1-24 of [A-Za-z0-9_-]")
        if not 1 <= len(self.env_id.encode()) <= MAX_ENV_ID_LEN:
            raise bad("env_id", f"must be 1 to {MAX_ENV_ID_LEN} bytes")
        if self.action.kind == "discrete" and not 2 <= self.action.size <= MAX_ACTIONS:
            raise bad("action", f"Discrete needs 2 to {MAX_ACTIONS} actions, has {self.action.size}")
        if self.action.kind == "continuous" and not 1 <= self.action.size <= MAX_ACTION_DIM:
            raise bad("action", f"a continuous action needs 1 to {MAX_ACTION_DIM} components")
        if not 1 <= self.num_params <= MAX_PARAMS:
            raise bad("num_params", f"must be 1 to {MAX_PARAMS}, is {self.num_params}")
        if not 1 <= self.num_actors <= MAX_ACTORS:
            raise bad("num_actors", f"must be 1 to {MAX_ACTORS}, is {self.num_actors}")
        if self.segments_per_version == 0:
            raise bad("segments_per_version", "must be at least 1")
        try:
            self.layout()
        except ValueError as e:
            raise bad("rollout_steps/num_envs/obs_dim", str(e)) from None


# --- bincode 2, standard config -------------------------------------------------------

_U16, _U32, _U64 = (1 << 16) - 1, (1 << 32) - 1, (1 << 64) - 1


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = memoryview(data)
        self.pos = 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise SpecError(
                f"run spec truncated: needed {n} more bytes at offset {self.pos} of {len(self.data)}"
            )
        out = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        return out

    def varint(self, limit: int) -> int:
        b = self.take(1)[0]
        if b < 251:
            v = b
        elif b == 251:
            v = struct.unpack("<H", self.take(2))[0]
        elif b == 252:
            v = struct.unpack("<I", self.take(4))[0]
        elif b == 253:
            v = struct.unpack("<Q", self.take(8))[0]
        elif b == 254:
            lo, hi = struct.unpack("<QQ", self.take(16))
            v = lo | (hi << 64)
        else:
            raise SpecError(f"invalid varint tag 255 at offset {self.pos - 1}")
        if v > limit:
            raise SpecError(f"integer {v} at offset {self.pos} does not fit its field")
        return v

    def u32(self) -> int:
        return self.varint(_U32)

    def u64(self) -> int:
        return self.varint(_U64)

    def boolean(self) -> bool:
        b = self.take(1)[0]
        if b > 1:
            raise SpecError(f"invalid bool byte {b} at offset {self.pos - 1}")
        return b == 1

    def string(self) -> str:
        n = self.u64()
        try:
            return self.take(n).decode("utf-8")
        except UnicodeDecodeError as e:
            raise SpecError(f"a string of the run spec is not UTF-8: {e}") from None


def _varint(v: int) -> bytes:
    if v < 251:
        return bytes([v])
    if v <= _U16:
        return b"\xfb" + struct.pack("<H", v)
    if v <= _U32:
        return b"\xfc" + struct.pack("<I", v)
    if v <= _U64:
        return b"\xfd" + struct.pack("<Q", v)
    return b"\xfe" + struct.pack("<QQ", v & _U64, v >> 64)


def _string(s: str) -> bytes:
    b = s.encode("utf-8")
    return _varint(len(b)) + b


def decode(data: bytes) -> RunSpec:
    """Decodes and validates one encoded spec, as ``RunSpec::decode``: the protocol version
    is read first (so a spec of another version gives :class:`VersionMismatch` whatever its
    layout), trailing bytes are an error."""
    data = bytes(data)
    if len(data) > MAX_RUN_SPEC_BYTES:
        raise SpecError(f"run spec of {len(data)} bytes exceeds {MAX_RUN_SPEC_BYTES}")
    r = _Reader(data)
    try:
        version = r.u32()
    except SpecError as e:
        raise SpecError(f"no protocol version: {e}") from None
    if version != PROTOCOL_VERSION:
        raise VersionMismatch(version)
    run_name = r.string()
    env_id = r.string()
    obs_dim = r.u32()
    variant = r.u32()
    if variant == 0:
        action = ActionShape("discrete", r.u32())
    elif variant == 1:
        action = ActionShape("continuous", r.u32())
    else:
        raise SpecError(f"unknown ActionShape variant {variant}")
    spec = RunSpec(
        protocol_version=version,
        run_name=run_name,
        env_id=env_id,
        obs_dim=obs_dim,
        action=action,
        policy_json=r.string(),
        num_params=r.u64(),
        num_actors=r.u32(),
        num_envs=r.u32(),
        rollout_steps=r.u32(),
        synchronous=r.boolean(),
        segments_per_version=r.u32(),
        seed=r.u64(),
        learner_pid=r.u32(),
        learner_start_unix_ms=r.u64(),
    )
    if r.pos != len(data):
        raise SpecError(f"{len(data) - r.pos} trailing bytes after the run spec")
    spec.validate()
    return spec


def encode(spec: RunSpec) -> bytes:
    """Validates and encodes ``spec`` as the Rust learner does (for tests and tools)."""
    spec.validate()
    variant = 0 if spec.action.kind == "discrete" else 1
    out = b"".join(
        [
            _varint(spec.protocol_version),
            _string(spec.run_name),
            _string(spec.env_id),
            _varint(spec.obs_dim),
            _varint(variant),
            _varint(spec.action.size),
            _string(spec.policy_json),
            _varint(spec.num_params),
            _varint(spec.num_actors),
            _varint(spec.num_envs),
            _varint(spec.rollout_steps),
            bytes([1 if spec.synchronous else 0]),
            _varint(spec.segments_per_version),
            _varint(spec.seed),
            _varint(spec.learner_pid),
            _varint(spec.learner_start_unix_ms),
        ]
    )
    if len(out) > MAX_RUN_SPEC_BYTES:
        raise SpecError(f"{len(out)} bytes encoded, at most {MAX_RUN_SPEC_BYTES} fit")
    return out


def field_names() -> Tuple[str, ...]:
    """The fields of :class:`RunSpec` in wire order."""
    return tuple(f.name for f in RunSpec.__dataclass_fields__.values())  # type: ignore[attr-defined]
