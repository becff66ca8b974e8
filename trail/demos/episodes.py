"""A demonstration episode as arrays (what recording writes and loading returns), and the one error type of
demonstration datasets."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np


class DemoError(ValueError):
    """A dataset that is missing, already exists, or that the expert cannot fill; the message is one line."""


@dataclasses.dataclass
class Episode:
    """One demonstration as numpy arrays, ready for a replay buffer: T steps, T+1 observations."""

    observations: dict[str, np.ndarray]  # key -> (T+1, ...); pixels uint8 (T+1, H, W, 3)
    actions: np.ndarray  # (T, action_dim) float32
    rewards: np.ndarray  # (T,) float32
    terminations: np.ndarray  # (T,) bool
    truncations: np.ndarray  # (T,) bool
    successes: np.ndarray  # (T+1,) bool: info["success"] after the reset and after every step
    seed: int  # the env was reset with this seed (and the expert seeded with it)
    initial_poses: dict[str, list[float]]  # prop -> [x, y, z, qw, qx, qy, qz] right after the reset
    commands: np.ndarray | None = None  # teleoperated: the operator's (T, 5) x, y, z, yaw, grip behind each action

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def success(self) -> bool:
        """Solved at the last step and rewarded at least once."""
        return bool(self.successes[-1]) and float(self.rewards.sum()) > 0.0


class EpisodeSteps:
    """An episode's steps as they happen (the reset first), turned into an `Episode` at the end."""

    def __init__(self, observation: dict[str, np.ndarray], info: Mapping[str, Any]):
        self.frames, self.actions, self.rewards = [observation], [], []
        self.terminations: list[bool] = []
        self.truncations: list[bool] = []
        self.successes = [bool(info["success"])]

    def __len__(self) -> int:
        return len(self.actions)

    def add(self, action: np.ndarray, step: tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]) -> None:
        """One `env.step(action)` and what it returned."""
        observation, reward, terminated, truncated, info = step
        self.frames.append(observation)
        self.actions.append(action)
        self.rewards.append(reward)
        self.terminations.append(terminated)
        self.truncations.append(truncated)
        self.successes.append(bool(info["success"]))

    def episode(self, seed: int, initial_poses: dict[str, list[float]], commands: np.ndarray | None = None) -> Episode:
        return Episode(
            observations={key: np.stack([frame[key] for frame in self.frames]) for key in self.frames[0]},
            actions=np.asarray(self.actions, dtype=np.float32),
            rewards=np.asarray(self.rewards, dtype=np.float32),
            terminations=np.asarray(self.terminations, dtype=bool),
            truncations=np.asarray(self.truncations, dtype=bool),
            successes=np.asarray(self.successes, dtype=bool),
            seed=int(seed),
            initial_poses=initial_poses,
            commands=commands,
        )
