"""The env factory: one of the three interfaces a backend provides (task name + config -> gymnasium env)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from trail.sections import EnvConfig
from trail.tasks.gym_env import is_user_task, make_user_env
from trail.tasks.registry import make


def env_from_config(
    config: EnvConfig, seed: int | None = None, *, task: str | None = None, **overrides: Any
) -> gym.Env:
    """The env `config` describes: one of TRAIL's tasks (variant, observation mode, image size, episode length;
    `overrides` are more of its options), or a user's gymnasium env in TRAIL's form. `task` makes another task
    spec of the same config (the demonstrator's setting, env.expert)."""
    name = task or config.task
    if is_user_task(name):
        return make_user_env(
            name, config.kwargs, camera_keys=config.camera_keys, image_size=config.image_size,
            episode_length=config.episode_length, render_as_camera=config.render_as_camera, seed=seed,
        )  # fmt: skip
    options = {
        "observation": config.observation,
        "image_size": config.image_size,
        "episode_length": config.episode_length,
        **config.variant,
        **overrides,
    }
    return make(name, seed=seed, **options)
