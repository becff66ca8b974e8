"""Any Minari dataset as the demonstrations of the task it was recorded in.

A dataset TRAIL wrote is already in TRAIL's form. Any other (Minari's DataCollector, a conversion) has its
observations put through the same `ObservationMap` as the user's env, built from the dataset's own observation
space and the config, so demonstrations and the actors' frames share keys, shapes and dtypes. `check_dataset`
refuses, in one line, a dataset whose env is another or whose observation keys or shapes differ from the env's.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

from trail.demos.episodes import DemoError, Episode
from trail.demos.loading import load_episodes
from trail.demos.store import read_storage
from trail.envs import env_from_config
from trail.sections import EnvConfig
from trail.tasks.gym_env import GYM, UserTaskError, checker_warnings, is_user_task
from trail.tasks.observation_map import ObservationError, ObservationMap


def _metadata(dataset: str | Path) -> dict[str, Any]:
    return dict(read_storage(dataset).metadata)


def written_by_trail(dataset: str | Path) -> bool:
    """Whether TRAIL recorded the dataset (trail-demos, trail-teleop, a merge): its observations are TRAIL's."""
    return isinstance(_metadata(dataset).get("trail_task"), str)


def dataset_map(dataset: str | Path, env: EnvConfig) -> ObservationMap:
    """The map of a dataset's observation space under `env`'s camera keys and image size."""
    space = read_storage(dataset).observation_space
    try:
        return ObservationMap.build(space, env.camera_keys, env.image_size)
    except ObservationError as error:
        raise DemoError(f"demonstration dataset {str(dataset)!r}: {error}") from None


def load_demos(dataset: str | Path, env: EnvConfig) -> list[Episode]:
    """Every episode of `dataset` with its observations in the form the actors of `env` see."""
    if not is_user_task(env.task) or written_by_trail(dataset):
        return load_episodes(dataset)
    return load_episodes(dataset, observations=dataset_map(dataset, env).stacked)


def _spec_name(spec: Any) -> str | None:
    """The env a Minari dataset says it was recorded in: its id, else its entry point."""
    if spec is None:
        return None
    if isinstance(spec, str):
        try:
            spec = gym.envs.registration.EnvSpec.from_json(spec)
        except (ValueError, TypeError, gym.error.Error):
            return None
    return getattr(spec, "id", None) or getattr(spec, "entry_point", None)


def check_dataset(dataset: str | Path, env: EnvConfig, space: gym.spaces.Dict) -> None:
    """Refuse, in one line, a dataset recorded in another env than `env.task` or whose observations, mapped,
    differ in keys or shapes from `space` (the env's, mapped)."""
    if not is_user_task(env.task):
        return
    ours_written = written_by_trail(dataset)
    recorded = None if ours_written else _spec_name(_metadata(dataset).get("env_spec"))
    wanted = env.task.removeprefix(GYM)
    if env.task.startswith(GYM) and recorded is not None and recorded != wanted:  # an entry point has no id to match
        raise DemoError(f"demonstration dataset {str(dataset)!r} was recorded in {recorded!r}: expected {wanted!r},"
                        " the env of env.task")  # fmt: skip
    mapped = read_storage(dataset).observation_space if ours_written else dataset_map(dataset, env).space
    theirs = {key: tuple(s.shape) for key, s in mapped.spaces.items()}
    ours = {key: tuple(s.shape) for key, s in space.spaces.items()}
    if theirs != ours:
        differ = sorted(k for k in theirs.keys() | ours.keys() if theirs.get(k) != ours.get(k))
        shown = ", ".join(f"{k}: dataset {theirs.get(k, 'missing')}, env {ours.get(k, 'missing')}" for k in differ)
        raise DemoError(f"demonstration dataset {str(dataset)!r} does not match the env's observations ({shown})")


def check_user_task(env: EnvConfig, datasets: Sequence[str]) -> list[str]:
    """At start-up, once: make the user's env (and env.expert's), run gymnasium's env checker on it, and check
    each of `datasets` against it. Returns the checker's warnings, each once; UserTaskError or DemoError (one line)
    for what TRAIL cannot use."""
    made = env_from_config(env)
    try:
        found = checker_warnings(made.env)
        for dataset in datasets:
            check_dataset(dataset, env, made.observation_space)
    finally:
        made.close()
    if env.expert is not None:
        expert = env_from_config(env, task=env.expert)
        theirs = {k: s.shape for k, s in expert.observation_space.spaces.items()}
        expert.close()
        if theirs != {k: s.shape for k, s in made.observation_space.spaces.items()}:
            raise UserTaskError(f"env.expert {env.expert!r} observes {theirs}: expected the observations of env.task")
    return found
