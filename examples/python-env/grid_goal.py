"""A gymnasium.Env of your own, registered nowhere, that proxima trains by its entry point
``grid_goal:GridGoal`` (README: "Python environments").

A walker on a 7 x 7 grid starts in a random cell and must reach the centre: actions 0-3 move
up, down, left, right (walls stop it), each step costs 0.01 and reaching the centre ends the
episode with reward 1. Observation: the walker's (x, y) and the offset to the centre, each
scaled into [-1, 1].
"""

import gymnasium as gym
import numpy as np

SIZE = 7
CENTRE = SIZE // 2
MOVES = [(0, -1), (0, 1), (-1, 0), (1, 0)]


class GridGoal(gym.Env):
    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(4)
        self.pos = np.zeros(2, dtype=np.int64)

    def _obs(self):
        scaled = (self.pos - CENTRE) / CENTRE
        return np.array([*scaled, *(-scaled)], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.integers(0, SIZE, size=2)
        if (self.pos == CENTRE).all():
            self.pos[0] = 0
        return self._obs(), {}

    def step(self, action):
        dx, dy = MOVES[int(action)]
        self.pos = np.clip(self.pos + (dx, dy), 0, SIZE - 1)
        reached = bool((self.pos == CENTRE).all())
        return self._obs(), (1.0 if reached else -0.01), reached, False, {}
