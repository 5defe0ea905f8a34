"""Stepping E Gymnasium environments with the policy, straight into a rollout's sections
(``rollout/src/collect.rs``): one batched forward pass per step, sampling in numpy, every
section written in place in shared memory."""

from __future__ import annotations

import time
from typing import List, Optional

import numpy as np

from . import policy as pol
from .envs import ActionConverter, EnvMismatch, distribution_for, make_vec_env, obs_dim_of


class EnvFailure(RuntimeError):
    """The environment raised an exception (the message is the traceback's last line)."""


class Interrupted(Exception):
    """``collect``'s ``should_stop`` said stop: the rollout is abandoned."""


class Collector:
    """The environments of one actor, its sampling generator, episode bookkeeping and the
    time spent inside Gymnasium (``env_seconds``, for the benchmark)."""

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        dist: pol.Distribution,
        seed: int,
        act_with_dropout: bool = False,
        max_episode_steps: Optional[int] = None,
    ) -> None:
        self.env_id = env_id
        #: Seconds spent inside Gymnasium's step() since construction.
        self.env_seconds = 0.0
        self.envs = make_vec_env(env_id, num_envs, max_episode_steps)
        self.num_envs = num_envs
        obs_space, act_space = self.envs.single_observation_space, self.envs.single_action_space
        self.obs_dim = obs_dim_of(obs_space)
        if distribution_for(act_space) != dist:
            self.envs.close()
            raise EnvMismatch(f"a {dist} policy cannot act in {env_id}'s action space {act_space}")
        self.dist = dist
        self.convert = ActionConverter(dist, act_space)
        # Sub-environment i is reset with seed + i, as the Rust VecEnv does.
        obs, _ = self._env_call(lambda: self.envs.reset(seed=int(seed)))
        self.obs = self._flat(obs)
        self.rng = np.random.default_rng([int(seed) & (2**64 - 1), 0xAC70])
        self.act_with_dropout = act_with_dropout
        self.ep_return = np.zeros(num_envs, dtype=np.float64)
        self.ep_length = np.zeros(num_envs, dtype=np.int64)
        #: Returns and lengths of the episodes that finished in the last collect().
        self.episode_returns: List[float] = []
        self.episode_lengths: List[int] = []

    def _flat(self, obs) -> np.ndarray:
        return np.asarray(obs, dtype=np.float32).reshape(self.num_envs, self.obs_dim)

    def _env_call(self, fn):
        try:
            return fn()
        except Exception as e:  # a Python environment's own exception
            raise EnvFailure(f"environment {self.env_id} raised {type(e).__name__}: {e}") from e

    def step(self, actions: np.ndarray):
        """Steps every environment with ``actions`` ``[E, action_dim]`` (as sampled);
        returns (next observations ``[E, D]`` float32, rewards, terminated, truncated,
        final observations ``[E, D]`` (zeros where no episode ended))."""
        env_actions = self.convert(actions)
        t0 = time.perf_counter()
        obs, rew, term, trunc, infos = self._env_call(lambda: self.envs.step(env_actions))
        self.env_seconds += time.perf_counter() - t0
        term = np.asarray(term, dtype=bool)
        trunc = np.asarray(trunc, dtype=bool)
        final = np.zeros((self.num_envs, self.obs_dim), dtype=np.float32)
        done = term | trunc
        if done.any():
            mask = infos.get("_final_obs")
            finals = infos.get("final_obs")
            for i in np.flatnonzero(done):
                if finals is None or mask is None or not mask[i]:
                    raise EnvMismatch(
                        f"{self.env_id}: an episode ended without infos['final_obs'] "
                        "(is the vector environment in SAME_STEP autoreset mode?)"
                    )
                final[i] = np.asarray(finals[i], dtype=np.float32).reshape(self.obs_dim)
        return self._flat(obs), np.asarray(rew, dtype=np.float64), term, trunc, final

    def collect(self, policy: pol.NumpyPolicy, num_steps: int, s, should_stop=None) -> None:
        """Steps every environment ``num_steps`` times and writes every section of ``s``
        (numpy views from :meth:`RolloutLayout.split`) except the episode sections; the
        finished episodes land in ``episode_returns`` / ``episode_lengths``. ``should_stop()``
        is asked every step (a signal during a slow environment's rollout) and raises
        :class:`Interrupted` when it says yes."""
        self.episode_returns = []
        self.episode_lengths = []
        for t in range(num_steps):
            if should_stop is not None and should_stop():
                raise Interrupted()
            s["observations"][t] = self.obs
            params, values = policy.forward(self.obs, train=self.act_with_dropout)
            actions, log_probs = pol.sample(self.dist, params, self.rng)
            s["actions"][t] = actions
            s["behavior_log_probs"][t] = log_probs
            s["behavior_values"][t] = values
            obs, rew, term, trunc, final = self.step(actions)
            s["rewards"][t] = rew
            s["terminated"][t] = term
            s["truncated"][t] = trunc
            s["final_observations"][t] = final
            self.ep_return += rew
            self.ep_length += 1
            done = term | trunc
            if done.any():
                for i in np.flatnonzero(done):
                    self.episode_returns.append(float(self.ep_return[i]))
                    self.episode_lengths.append(int(self.ep_length[i]))
                self.ep_return[done] = 0.0
                self.ep_length[done] = 0
            self.obs = obs
        s["observations"][num_steps] = self.obs

    def close(self) -> None:
        try:
            self.envs.close()
        except Exception:
            pass
