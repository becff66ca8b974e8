"""The env factory: one of the three interfaces a backend provides (task name + config -> gymnasium env)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from trail.config import EnvConfig
from trail.tasks.registry import make


def env_from_config(config: EnvConfig, seed: int | None = None, **overrides: Any) -> gym.Env:
    """The env `config` describes (task, variant, observation mode, image size, episode length)."""
    options = {
        "observation": config.observation,
        "image_size": config.image_size,
        "episode_length": config.episode_length,
        **config.variant,
        **overrides,
    }
    return make(config.task, seed=seed, **options)
