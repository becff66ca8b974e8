"""Observation-dict conventions shared by envs, replay and networks (no torch, no MuJoCo).

Observations are flat dicts; camera keys start with `pixels_` so every camera is found by prefix.
"""

from __future__ import annotations

import gymnasium as gym

CAMERA_PREFIX = "pixels_"


def camera_keys(observation_space: gym.spaces.Dict) -> list[str]:
    """Camera keys of an observation space, sorted so feature order is stable."""
    return sorted(key for key in observation_space.spaces if key.startswith(CAMERA_PREFIX))


def proprio_keys(observation_space: gym.spaces.Dict) -> list[str]:
    """Non-camera (proprioceptive / task feature) keys, sorted."""
    return sorted(key for key in observation_space.spaces if not key.startswith(CAMERA_PREFIX))
