"""Whether a demonstration episode is whole and fits an env: the checks the dataset and staging readers make."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

if TYPE_CHECKING:
    from trail.demos.episodes import Episode


def raw_problem(value: Any, space: gym.Space, where: str) -> str | None:
    """Why a dataset's stored `value` (stacked over an episode's steps) is not of `space`, if it is not."""
    if isinstance(space, gym.spaces.Dict):
        if not isinstance(value, Mapping) or set(value) != set(space.spaces):
            got = sorted(value) if isinstance(value, Mapping) else type(value).__name__
            return f"{where} has keys {got}, its observation space {sorted(space.spaces)}"
        return next((p for k, s in space.spaces.items() if (p := raw_problem(value[k], s, f"{where}/{k}"))), None)
    if isinstance(space, gym.spaces.Box):
        array = np.asarray(value) if isinstance(value, np.ndarray | list) else None
        if array is None or array.ndim != len(space.shape) + 1 or array.shape[1:] != space.shape:
            shape = None if array is None else array.shape
            return f"{where} has shape {shape}, expected (steps, {', '.join(map(str, space.shape))})"
        if array.dtype.kind not in "biuf" or (np.issubdtype(space.dtype, np.integer) and array.dtype.kind == "f"):
            return f"{where} has dtype {array.dtype}, expected {space.dtype}"
        return None
    return f"{where} is of a {type(space).__name__} space, which TRAIL does not read"


def episode_problem(episode: Episode) -> str | None:
    """Why `episode` is not a whole one (T actions, rewards and flags, T + 1 observations and successes), if so."""
    if episode.actions.ndim != 2 or len(episode.actions) == 0:
        return f"its actions have shape {episode.actions.shape}, expected (steps, action dims) with steps >= 1"
    steps = len(episode.actions)
    for name in ("rewards", "terminations", "truncations"):
        if getattr(episode, name).shape != (steps,):
            return f"its {name} have shape {getattr(episode, name).shape}, expected ({steps},) for {steps} actions"
    if episode.successes.shape != (steps + 1,):
        return f"its successes have shape {episode.successes.shape}, expected ({steps + 1},)"
    if not np.isfinite(episode.actions).all() or not np.isfinite(episode.rewards).all():
        return "its actions or rewards are not all finite"
    for key, value in episode.observations.items():
        if value.ndim < 1 or len(value) != steps + 1:
            return f"its observation {key!r} has shape {value.shape}, expected ({steps + 1}, ...)"
    if episode.commands is not None and episode.commands.shape not in ((steps, 5), (0, 5)):
        return f"its commands have shape {episode.commands.shape}, expected ({steps}, 5)"
    return None


def space_problem(episode: Episode, observation_space: gym.spaces.Dict, action_space: gym.Space) -> str | None:
    """Why `episode` does not fit an env with these spaces (keys, shapes, dtypes), if it does not."""
    theirs, ours = set(episode.observations), set(observation_space.spaces)
    if theirs != ours:
        return f"its observations have keys {sorted(theirs)}, the env's {sorted(ours)}"
    for key, space in observation_space.spaces.items():
        value = episode.observations[key]
        if value.shape[1:] != space.shape or value.dtype.kind != np.dtype(space.dtype).kind:  # float32 or 64: alike
            return f"its observation {key!r} is {value.dtype} {value.shape[1:]}, the env's {space.dtype} {space.shape}"
    if episode.actions.shape[1:] != action_space.shape:
        return f"its actions have shape {episode.actions.shape[1:]}, the env's {action_space.shape}"
    return None
