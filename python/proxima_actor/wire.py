"""The fixed-layout types that travel in shared memory, and the rollout payload layout.

Mirrors ``protocol/src/wire.rs`` (``#[repr(C)]`` headers with pinned iceoryx2 type names)
and ``protocol/src/layout.rs`` (the sections of one rollout payload, in payload order).
The Rust crate is the one definition: ``tests/tests/python_actor.rs`` writes what it says
(sizes, offsets, type names, sections, ranges) to JSON and ``python/tests/test_wire.py``
checks every value here against it.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

#: ``proxima_protocol::PROTOCOL_VERSION``.
PROTOCOL_VERSION = 4

#: ``proxima_protocol::MAX_ACTORS``.
MAX_ACTORS = 64

#: ``ControlMessage.command``: stop the run.
COMMAND_STOP = 1
#: ``ControlMessage.command``: the learner's batch is short of rollouts of the weights
#: version in ``reason``; an actor holding it that published its share may publish another.
COMMAND_REFILL = 2

#: ``proxima_protocol::stop_reason``.
STOP_REASONS = {
    0: "unspecified",
    1: "solved",
    2: "budget_spent",
    3: "interrupted",
    4: "fatal_error",
}

#: ``layout::MAX_ROLLOUT_FLOATS``.
MAX_ROLLOUT_FLOATS = 1 << 28


class WeightsHeader(ctypes.Structure):
    """User header of one weights sample; payload ``[f32; num_params]``."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("version", ctypes.c_uint64),
        ("num_params", ctypes.c_uint64),
        ("learner_start_unix_ms", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "proxima::WeightsHeader/v1"


class RolloutHeader(ctypes.Structure):
    """User header of one rollout sample; payload laid out as :class:`RolloutLayout`."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("actor_id", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("policy_version", ctypes.c_uint64),
        ("num_steps", ctypes.c_uint32),
        ("num_envs", ctypes.c_uint32),
        ("obs_dim", ctypes.c_uint32),
        ("num_episodes", ctypes.c_uint32),
        ("learner_start_unix_ms", ctypes.c_uint64),
        ("action_dim", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "proxima::RolloutHeader/v2"


class ControlMessage(ctypes.Structure):
    """A control message (24 bytes): a stop request with a reason."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("command", ctypes.c_uint32),
        ("learner_start_unix_ms", ctypes.c_uint64),
        ("reason", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "proxima::ControlMessage/v1"


class EvalRequest(ctypes.Structure):
    """User header of ``proxima/eval_requests`` (48 bytes): play ``num_episodes`` greedy
    episodes of the weights in the payload (``[f32; num_params]``), episode ``k`` seeded
    ``first_seed + k``; ``num_episodes = 0`` cancels."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("num_episodes", ctypes.c_uint32),
        ("learner_start_unix_ms", ctypes.c_uint64),
        ("request_id", ctypes.c_uint64),
        ("policy_version", ctypes.c_uint64),
        ("first_seed", ctypes.c_uint64),
        ("num_params", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "proxima::EvalRequest/v1"


class EvalResultHeader(ctypes.Structure):
    """User header of ``proxima/eval_results`` (48 bytes); payload ``num_results`` f32
    triples ``(k, return, length)``, ``done = 1`` on a request's last."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("evaluator_id", ctypes.c_uint32),
        ("learner_start_unix_ms", ctypes.c_uint64),
        ("request_id", ctypes.c_uint64),
        ("policy_version", ctypes.c_uint64),
        ("num_results", ctypes.c_uint32),
        ("done", ctypes.c_uint32),
        ("episodes_played", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "proxima::EvalResultHeader/v1"


#: Every wire struct, by its Rust name (for the layout test).
STRUCTS = {
    "WeightsHeader": WeightsHeader,
    "RolloutHeader": RolloutHeader,
    "ControlMessage": ControlMessage,
    "EvalRequest": EvalRequest,
    "EvalResultHeader": EvalResultHeader,
}

# Section sizes, as ``layout::SectionSize``.
OBSERVATIONS = "Observations"  # (T + 1) * E * obs_dim
ACTIONS = "Actions"  # T * E * action_dim
STEPS = "Steps"  # T * E
STEP_OBSERVATIONS = "StepObservations"  # T * E * obs_dim
EPISODES = "Episodes"  # T * E capacity, the first num_episodes used

#: The sections of one rollout payload, in payload order (``layout::SECTIONS``).
SECTIONS: List[Tuple[str, str]] = [
    ("observations", OBSERVATIONS),
    ("actions", ACTIONS),
    ("behavior_log_probs", STEPS),
    ("behavior_values", STEPS),
    ("rewards", STEPS),
    ("terminated", STEPS),
    ("truncated", STEPS),
    ("final_observations", STEP_OBSERVATIONS),
    ("episode_returns", EPISODES),
    ("episode_lengths", EPISODES),
]


@dataclass(frozen=True)
class RolloutLayout:
    """T steps x E environments, obs_dim values per observation, action_dim per action."""

    num_steps: int
    num_envs: int
    obs_dim: int
    action_dim: int

    def __post_init__(self) -> None:
        if min(self.num_steps, self.num_envs, self.obs_dim, self.action_dim) < 1:
            raise ValueError(f"every dimension of a rollout must be at least 1: {self}")
        if self.num_steps * self.num_envs >= 1 << 32:
            raise ValueError(f"T * E does not fit u32: {self}")
        if self.payload_len() > MAX_ROLLOUT_FLOATS:
            raise ValueError(f"a rollout of {self} exceeds {MAX_ROLLOUT_FLOATS} f32")

    @property
    def steps_envs(self) -> int:
        """T * E: transitions per rollout, also the most episodes one can finish."""
        return self.num_steps * self.num_envs

    def section_len(self, size: str) -> int:
        te, d = self.steps_envs, self.obs_dim
        return {
            OBSERVATIONS: te * d + self.num_envs * d,
            ACTIONS: te * self.action_dim,
            STEPS: te,
            STEP_OBSERVATIONS: te * d,
            EPISODES: te,
        }[size]

    def ranges(self) -> Dict[str, Tuple[int, int]]:
        """``{section: (start, end)}`` in f32 elements, the episode sections at capacity."""
        out, start = {}, 0
        for name, size in SECTIONS:
            n = self.section_len(size)
            out[name] = (start, start + n)
            start += n
        return out

    def payload_len(self) -> int:
        return sum(self.section_len(size) for _, size in SECTIONS)

    def shapes(self) -> Dict[str, Tuple[int, ...]]:
        """The numpy shape each section is viewed with by :meth:`split`."""
        t, e, d, a = self.num_steps, self.num_envs, self.obs_dim, self.action_dim
        return {
            "observations": (t + 1, e, d),
            "actions": (t, e, a),
            "behavior_log_probs": (t, e),
            "behavior_values": (t, e),
            "rewards": (t, e),
            "terminated": (t, e),
            "truncated": (t, e),
            "final_observations": (t, e, d),
            "episode_returns": (t * e,),
            "episode_lengths": (t * e,),
        }

    def split(self, payload: np.ndarray) -> Dict[str, np.ndarray]:
        """Views (no copies) of every section of a flat f32 ``payload``, shaped as
        :meth:`shapes` (``[t][env]`` row-major, as the Rust side writes them)."""
        if payload.shape != (self.payload_len(),) or payload.dtype != np.float32:
            raise ValueError(
                f"payload is {payload.dtype}{list(payload.shape)}, the layout needs "
                f"float32[{self.payload_len()}]"
            )
        shapes = self.shapes()
        return {
            name: payload[a:b].reshape(shapes[name]) for name, (a, b) in self.ranges().items()
        }

    def sentinel_fill(self, payload: np.ndarray) -> None:
        """What the Rust ``RolloutPublisher::loan`` writes into a fresh loan: NaN up to the
        final observations, 0.0 from there on, so a forgotten section fails validation."""
        zero_from = self.ranges()["final_observations"][0]
        payload[:zero_from] = np.nan
        payload[zero_from:] = 0.0
