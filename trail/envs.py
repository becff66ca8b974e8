"""The env factory: one of the three interfaces a backend provides (task name + config -> gymnasium env).

It sits above both `trail.tasks` (simulation) and `trail.demos` (datasets): a task variant `seeded_from` a
demonstration dataset resets to that dataset's initial states, which only the demonstrations package reads.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from trail.sections import EnvConfig
from trail.tasks.gym_env import is_user_task, make_user_env
from trail.tasks.registry import make, resolve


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
    return make_task(name, seed=seed, **options)


def make_task(name: str, *, seed: int | None = None, **variant: Any) -> gym.Env:
    """`trail.tasks.make`, with `seeded_from` (a dataset id or directory) read here into the initial states its
    resets cycle through; the entry point of every task's gymnasium id and of the envs datasets record."""
    resolve(name, variant)  # the name and every option (seeded_from's type too) checked before a dataset is read
    seeded_from = variant.pop("seeded_from", None)
    if seeded_from is None:
        return make(name, seed=seed, **variant)
    from trail.demos.loading import load_initial_states  # Minari is only imported when asked for

    return make(name, seed=seed, initial_states=load_initial_states(seeded_from), **variant)
