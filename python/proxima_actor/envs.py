"""Gymnasium environments for the actor: the vectorised environment, its spaces as the run
spec describes them, and actions converted for stepping.

**Autoreset.** Gymnasium 1.x vector environments reset a finished sub-environment by
themselves, in one of three modes. The default, ``NEXT_STEP``, returns the *final*
observation from the step that ended the episode and resets on the *next* ``step`` call,
which ignores that call's action and returns reward 0 and ``terminated = truncated =
False``: a transition that never happened, which a rollout would have to mask out.
``SAME_STEP`` resets inside the step that ended the episode: the step returns the reset
observation, and the final one comes in ``infos["final_obs"]`` (masked by
``infos["_final_obs"]``). That is exactly the wire format: ``observations[t + 1]`` is the
reset observation and ``final_observations[t]`` the final one, for bootstrapping a
truncated episode. So the actor asks for ``AutoresetMode.SAME_STEP`` and refuses an
environment that runs in another mode.
"""

from __future__ import annotations

import importlib
from typing import Optional, Tuple

import numpy as np

import gymnasium as gym
from gymnasium.vector import AutoresetMode

from .policy import Distribution


class EnvMismatch(ValueError):
    """The environment does not fit what the run spec says."""


def _import_entry_point(entry_point: str):
    module, _, attr = entry_point.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def _single_env_factory(env_id: str, max_episode_steps: Optional[int]):
    """How one sub-environment is made. ``env_id`` is a registered Gymnasium id (optionally
    ``module:Id`` to import the module that registers it, as ``gymnasium.make`` allows) or
    the entry point ``module:Class`` of an environment that is not registered anywhere."""
    if ":" in env_id:
        module, _, name = env_id.partition(":")
        importlib.import_module(module)
        if name in gym.registry:
            return None  # gymnasium.make_vec finds it
        target = _import_entry_point(env_id)
        if not callable(target):
            raise EnvMismatch(f"{env_id} is neither a registered id nor a callable entry point")

        def make_one():
            env = target()
            if max_episode_steps is not None:
                env = gym.wrappers.TimeLimit(env, max_episode_steps)
            return env

        return make_one
    return None


def make_vec_env(env_id: str, num_envs: int, max_episode_steps: Optional[int] = None):
    """``num_envs`` copies of ``env_id`` in a ``SyncVectorEnv`` (every step in this process:
    the actor is the unit of parallelism) with ``SAME_STEP`` autoreset."""
    factory = _single_env_factory(env_id, max_episode_steps)
    if factory is not None:
        envs = gym.vector.SyncVectorEnv(
            [factory for _ in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP
        )
    else:
        # "module:Id": the module was imported (it registers Id); make_vec takes the id.
        name = env_id.partition(":")[2] if ":" in env_id else env_id
        kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
        envs = gym.make_vec(
            name,
            num_envs=num_envs,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
            **kwargs,
        )
    mode = envs.metadata.get("autoreset_mode")
    if mode is not None and mode != AutoresetMode.SAME_STEP:
        envs.close()
        raise EnvMismatch(f"{env_id}: the vector environment autoresets in {mode}, not SAME_STEP")
    return envs


def obs_dim_of(space: gym.Space) -> int:
    """Values in one observation: the product of a Box's shape (flattened row-major)."""
    if not isinstance(space, gym.spaces.Box):
        raise EnvMismatch(f"observations must be a Box, this environment has {space}")
    return int(np.prod(space.shape))


def distribution_for(space: gym.Space) -> Distribution:
    """Categorical for ``Discrete`` (starting at 0), a diagonal Gaussian for a 1-D ``Box``."""
    if isinstance(space, gym.spaces.Discrete):
        if int(space.start) != 0:
            raise EnvMismatch(f"a Discrete action space must start at 0, this one is {space}")
        return Distribution("categorical", int(space.n))
    if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
        return Distribution("diag_gaussian", int(space.shape[0]))
    raise EnvMismatch(f"actions must be Discrete or a 1-D Box, this environment has {space}")


class ActionConverter:
    """Turns sampled actions ``[E, action_dim]`` (f32, as they travel) into what the vector
    environment's ``step`` takes: int64 indices, or each component clipped to the Box (the
    log-probability stays the unclipped sample's, as in ``rollout/src/actions.rs``)."""

    def __init__(self, dist: Distribution, space: gym.Space) -> None:
        self.dist = dist
        if dist.is_discrete:
            self.low = self.high = None
            self.dtype = np.int64
        else:
            self.low = np.asarray(space.low, dtype=np.float32)
            self.high = np.asarray(space.high, dtype=np.float32)
            self.dtype = space.dtype if space.dtype is not None else np.float32

    def __call__(self, actions: np.ndarray) -> np.ndarray:
        if self.dist.is_discrete:
            return actions[:, 0].astype(np.int64)
        return np.clip(actions, self.low, self.high).astype(self.dtype, copy=False)


def spaces_of(envs) -> Tuple[gym.Space, gym.Space]:
    """The single sub-environment's observation and action spaces."""
    return envs.single_observation_space, envs.single_action_space
