"""Small environments for the tests: not registered anywhere (used through their entry
point ``toy_envs:Corridor``)."""

import gymnasium as gym
import numpy as np


class Corridor(gym.Env):
    """Walk right along a corridor of 6 cells: action 1 moves right, 0 left; reaching the
    end terminates (reward 1), every other step costs -0.01. Observation: (position / 5,
    1.0) as float64, so the actor has to cast it."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float64)
        self.action_space = gym.spaces.Discrete(2)
        self.pos = 0

    def _obs(self):
        return np.array([self.pos / 5.0, 1.0])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = int(self.np_random.integers(0, 3))
        return self._obs(), {}

    def step(self, action):
        self.pos = max(0, self.pos + (1 if int(action) == 1 else -1))
        done = self.pos >= 5
        return self._obs(), (1.0 if done else -0.01), done, False, {}


class Exploding(Corridor):
    """Raises on its 5th step."""

    def step(self, action):
        self.n = getattr(self, "n", 0) + 1
        if self.n >= 5:
            raise RuntimeError("the simulator exploded")
        return super().step(action)


class Escaping(Corridor):
    """Declares observations in [0, 1] and sends 2.0 in their first component: every
    rollout breaks the bounds the learner validates against."""

    def _obs(self):
        return np.array([2.0, 1.0])
