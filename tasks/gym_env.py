"""Any gymnasium env as a TRAIL task: `gym:<registered id>` or `entry:<module>:<callable>`, with `env.kwargs`.

`TrailEnv` puts the user's env in the form every actor, the evaluator and the replay expect: its observations
through an `ObservationMap` (config, not code, names the cameras), actions in [-1, 1] rescaled to the env's
bounds, `info["success"]` from the env's `success` or `is_success` (None where it gives neither), and at most
`env.episode_length` steps. `env.render_as_camera` adds `env.render()` as the camera `pixels_render`.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import AddRenderObservation

from trail.tasks.observation_map import ObservationError, ObservationMap

GYM, ENTRY = "gym:", "entry:"
RENDER_KEY = "render"


class UserTaskError(ValueError):
    """A user task spec, env or space TRAIL cannot use; the message is one line."""


def is_user_task(task: str) -> bool:
    """Whether `task` names a user's env (`gym:...`, `entry:...`) rather than one of TRAIL's tasks."""
    return task.startswith((GYM, ENTRY))


def _factory(task: str, key: str = "env.task") -> Callable[..., gym.Env]:
    """What builds the env `task` names; UserTaskError (naming the config `key`) for an unknown id or an entry
    point that does not import."""
    if task.startswith(GYM):
        name = task.removeprefix(GYM)
        try:
            gym.spec(name)
        except gym.error.Error:
            raise UserTaskError(f"{key} {task!r}: {name!r} is not a registered gymnasium id") from None
        return lambda **kwargs: gym.make(name, **kwargs)
    if task.startswith(ENTRY):
        module, sep, attribute = task.removeprefix(ENTRY).rpartition(":")
        if not sep or not module or not attribute:
            raise UserTaskError(f"{key} {task!r}: expected entry:<module>:<callable>")
        try:
            found = getattr(importlib.import_module(module), attribute)
        except ImportError as error:
            raise UserTaskError(f"{key} {task!r}: module {module!r} does not import ({error})") from None
        except AttributeError:
            raise UserTaskError(f"{key} {task!r}: module {module!r} has no {attribute!r}") from None
        if not callable(found):
            raise UserTaskError(f"{key} {task!r}: {module}.{attribute} is not callable")
        return found
    raise UserTaskError(f"{key} {task!r}: expected gym:<id> or entry:<module>:<callable>")


def check_task(task: str, key: str = "env.task") -> None:
    """Refuse, in one line naming `key`, a spec that cannot make an env (without making one)."""
    _factory(task, key)


def registered_length(task: str) -> int | None:
    """The episode length a `gym:` id is registered with (None for entry points or ids without one)."""
    if not task.startswith(GYM):
        return None
    try:
        return gym.spec(task.removeprefix(GYM)).max_episode_steps
    except gym.error.Error:
        return None


def make_raw(task: str, kwargs: dict[str, Any], render_as_camera: bool = False) -> gym.Env:
    """The user's env as its spec and kwargs make it, with its render as an observation key when asked."""
    kwargs = dict(kwargs)
    if render_as_camera:
        kwargs.setdefault("render_mode", "rgb_array")
    try:
        env = _factory(task)(**kwargs)
    except UserTaskError:
        raise
    except Exception as error:  # the user's code: whatever it raises is theirs, named in one line
        raise UserTaskError(f"env.task {task!r} with env.kwargs {kwargs}: {type(error).__name__}: {error}") from None
    if not isinstance(env, gym.Env):
        raise UserTaskError(f"env.task {task!r} returned {type(env).__name__}: expected a gymnasium.Env")
    if render_as_camera:
        if env.render_mode != "rgb_array":
            raise UserTaskError(f"env.render_as_camera needs render_mode 'rgb_array', the env has {env.render_mode!r}")
        env = AddRenderObservation(env, render_only=False, render_key=RENDER_KEY, obs_key="state")
    return env


class TrailEnv(gym.Wrapper):
    """The user's env as TRAIL's: mapped observations, actions in [-1, 1], info["success"], a step limit."""

    def __init__(self, env: gym.Env, observations: ObservationMap, episode_length: int):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise UserTaskError(f"action space {space}: expected a Box (TRAIL's policy is continuous)")
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise UserTaskError(f"action space {space}: expected finite bounds (actions are rescaled from [-1, 1])")
        self.map, self.episode_length, self.steps = observations, episode_length, 0
        self._low, self._high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.observation_space = observations.space
        self.action_space = gym.spaces.Box(-1.0, 1.0, space.shape, np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self.steps = 0
        return self.map(observation), _with_success(info)

    def step(self, action: np.ndarray):
        scaled = self._low + (np.clip(np.asarray(action, np.float64), -1.0, 1.0) + 1.0) * 0.5 * (self._high - self._low)
        observation, reward, terminated, truncated, info = self.env.step(scaled.astype(self.env.action_space.dtype))
        self.steps += 1
        truncated = bool(truncated) or self.steps >= self.episode_length
        return self.map(observation), float(reward), bool(terminated), truncated, _with_success(info)


def _with_success(info: dict[str, Any]) -> dict[str, Any]:
    value = info.get("success", info.get("is_success"))
    return {**info, "success": None if value is None else bool(value)}


def make_user_env(
    task: str,
    kwargs: dict[str, Any],
    *,
    camera_keys: tuple[str, ...] = (),
    image_size: int = 64,
    episode_length: int = 200,
    render_as_camera: bool = False,
    seed: int | None = None,
) -> TrailEnv:
    """The user's env in TRAIL's form; UserTaskError naming what TRAIL cannot use."""
    env = make_raw(task, kwargs, render_as_camera)
    try:
        observations = ObservationMap.build(env.observation_space, camera_keys, image_size)
        wrapped = TrailEnv(env, observations, episode_length)
    except (ObservationError, UserTaskError) as error:
        env.close()
        raise UserTaskError(f"env.task {task!r}: {error}") from None
    if seed is not None:
        wrapped.action_space.seed(seed)
    return wrapped


def checker_warnings(env: gym.Env) -> list[str]:
    """What gymnasium's env checker warns of on `env` (the user's, unwrapped), each once, in order."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            check_env(env, skip_render_check=True, skip_close_check=True)
        except (AssertionError, gym.error.Error) as error:  # a check that failed: reported, the run may still work
            return [*dict.fromkeys(str(w.message) for w in caught), f"{type(error).__name__}: {error}"]
    return list(dict.fromkeys(str(w.message) for w in caught))
