"""A small user env for the tests of TRAIL's gymnasium adapter (no test in this module, no skip).

`TOY` is its task spec: `entry:tests.tasks.toys:make_toy`, as a user would name their own factory.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np

TOY = "entry:tests.tasks.toys:make_toy"


class Toy(gym.Env):
    """A 2-D point to push to the origin; a float 8x6 RGB camera in [0, 1] and a nested-free Dict observation."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"]}

    def __init__(self, success_key: str | None = "is_success", render_mode: str | None = None, bound: float = 2.0):
        self.render_mode, self.success_key = render_mode, success_key
        self.observation_space = gym.spaces.Dict({
            "position": gym.spaces.Box(-10, 10, (2,), np.float64),
            "grid": gym.spaces.Box(0, 5, (2, 2), np.int64),
            "camera": gym.spaces.Box(0.0, 1.0, (8, 6, 3), np.float32),
        })  # fmt: skip
        self.action_space = gym.spaces.Box(-bound, bound, (2,), np.float32)
        self.position = np.zeros(2)
        self.actions: list[np.ndarray] = []

    def _observation(self) -> dict:
        camera = np.full((8, 6, 3), 0.5, np.float32)
        return {"position": self.position.copy(), "grid": np.ones((2, 2), np.int64), "camera": camera}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = self.np_random.uniform(-1, 1, 2)
        return self._observation(), {}

    def step(self, action):
        self.actions.append(np.asarray(action))
        self.position = self.position + 0.1 * np.asarray(action, np.float64)
        done = bool(np.linalg.norm(self.position) < 0.05)
        info = {self.success_key: done} if self.success_key else {}
        return self._observation(), -float(np.linalg.norm(self.position)), done, False, info

    def render(self):
        return np.zeros((12, 12, 3), np.uint8)


def make_toy(**kwargs) -> Toy:
    return Toy(**kwargs)
