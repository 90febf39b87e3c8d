"""Your own environment: a gymnasium grid, a compression, and the recipe's trainer.

    PYTHONPATH=examples .venv/bin/python recipes/train.py env=gym \
        env.id=two_rooms:TwoRooms-v0 env.compression=two_rooms:compression episodes=200
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from torchrl_hrl.compression import RegionCompression

WIDTH, HEIGHT, WALL_X, GAP_Y = 9, 5, 4, 2
MOVES = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]])  # north, east, south, west


class TwoRooms(gym.Env):
    """Two rooms joined by a gap in the wall at x = 4; reward 1 at the far corner."""

    observation_space = spaces.Dict(
        position=spaces.Box(0, np.array([WIDTH - 1, HEIGHT - 1]), dtype=np.int64),
        stage=spaces.Discrete(1),
    )
    action_space = spaces.Discrete(len(MOVES))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = np.array([0, self.np_random.integers(HEIGHT)])
        return self._observation(), {}

    def step(self, action):
        x, y = np.clip(self.position + MOVES[action], 0, [WIDTH - 1, HEIGHT - 1])
        if x != WALL_X or y == GAP_Y:
            self.position = np.array([x, y])
        goal = bool((self.position == [WIDTH - 1, HEIGHT - 1]).all())
        return self._observation(), float(goal), goal, False, {}

    def _observation(self):
        return {"position": self.position.copy(), "stage": 0}


gym.register("TwoRooms-v0", entry_point=TwoRooms)


def compression() -> RegionCompression:
    """3 x 3 blocks (the last row of blocks 2 high): 6 regions."""
    return RegionCompression(size=(WIDTH, HEIGHT), region_size=3)
