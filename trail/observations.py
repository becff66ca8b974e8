"""Observation-dict conventions shared by envs, replay and networks (no torch, no MuJoCo).

Observations are flat dicts; camera keys start with `pixels_` so every camera is found by prefix.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

CAMERA_PREFIX = "pixels_"


def camera_keys(observation_space: gym.spaces.Dict) -> list[str]:
    """Camera keys of an observation space, sorted so feature order is stable."""
    return sorted(key for key in observation_space.spaces if key.startswith(CAMERA_PREFIX))


def proprio_keys(observation_space: gym.spaces.Dict) -> list[str]:
    """Non-camera (proprioceptive / task feature) keys, sorted."""
    return sorted(key for key in observation_space.spaces if not key.startswith(CAMERA_PREFIX))


def area_bins(length: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Area resizing of one axis from `length` to `size` (adaptive average pooling, F.interpolate's "area"): the
    [size, length] 0/1 matrix of which inputs each output averages, and each output's count of them.

    One definition for every resize: the networks' (a float averaging matrix), a user env's cameras and the
    exported policy's (integer sums first, so numpy and torch round them to the same uint8)."""
    members = np.zeros((size, length), np.float32)
    for i in range(size):
        start, end = (i * length) // size, -(-((i + 1) * length) // size)
        members[i, start:end] = 1.0
    return members, members.sum(1)
