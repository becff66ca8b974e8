"""Task names, variant options and the gymnasium registration: the public way to get an env."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from trail.tasks.definitions import TASKS
from trail.tasks.env import APPEARANCES, MAX_DISTRACTORS, OBSERVATIONS, ManipulationEnv
from trail.tasks.jaco import JacoWorkspace
from trail.tasks.sawyer import SawyerWorkspace
from trail.tasks.workspace import Workspace

WORKSPACES: dict[str, Workspace] = {"jaco": JacoWorkspace(), "sawyer": SawyerWorkspace()}
_TASKS_BY_WORKSPACE = {
    "jaco": ("lift", "box", "stack", "stack_banana", "insertion", "reach"),
    "sawyer": ("lift", "stack", "box"),
}
# Named variants: a base task plus default options (explicit options still override them).
ALIASES: dict[str, tuple[str, dict[str, Any]]] = {
    "jaco/lift_distracted": ("jaco/lift", {"distractors": 2}),
    "jaco/lift_hardest": ("jaco/lift", {"distractors": 2, "appearance": "agent"}),
    "sawyer/lift_distracted": ("sawyer/lift", {"distractors": 2}),
    "sawyer/lift_hardest": ("sawyer/lift", {"distractors": 2, "appearance": "agent"}),
}
VARIANT_OPTIONS = (
    "distractors",
    "appearance",
    "seeded_from",
    "episode_length",
    "image_size",
    "observation",
    "render_mode",
    "render_size",
)


class TaskError(ValueError):
    """A task name or variant option that does not exist; the message is one line."""


def names() -> list[str]:
    """Every task name `make` accepts, base tasks first."""
    base = [f"{ws}/{task}" for ws, tasks in _TASKS_BY_WORKSPACE.items() for task in tasks]
    return base + sorted(ALIASES)


def gym_id(name: str) -> str:
    """`jaco/stack_banana` -> `trail/JacoStackBanana-v0`."""
    camel = "".join(part.capitalize() for part in name.replace("/", "_").split("_"))
    return f"trail/{camel}-v0"


def resolve(name: str, variant: dict[str, Any]) -> tuple[str, str, dict[str, Any]]:
    """(workspace, task, options) of a name with its alias defaults merged under `variant`."""
    if name in ALIASES:
        base, defaults = ALIASES[name]
        name, variant = base, {**defaults, **variant}
    workspace, _, task = name.partition("/")
    if task not in _TASKS_BY_WORKSPACE.get(workspace, ()):
        raise TaskError(f"unknown task {name!r}; expected one of {', '.join(names())}")
    unknown = sorted(set(variant) - set(VARIANT_OPTIONS))
    if unknown:
        raise TaskError(f"unknown option {unknown[0]!r} for {name}; expected one of {', '.join(VARIANT_OPTIONS)}")
    _check_variant(variant)
    return workspace, task, variant


def _check_int(variant: dict[str, Any], key: str, low: int, high: int) -> None:
    if key in variant:
        value = variant[key]
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise TaskError(f"{key}={value!r}: expected an integer in [{low}, {high}]")


def _check_variant(variant: dict[str, Any]) -> None:
    _check_int(variant, "distractors", 0, MAX_DISTRACTORS)
    _check_int(variant, "episode_length", 1, 100_000)
    _check_int(variant, "image_size", 16, 512)
    _check_int(variant, "render_size", 16, 2048)
    if variant.get("appearance") not in APPEARANCES:
        raise TaskError(f"appearance={variant['appearance']!r}: expected 'expert', 'agent' or None")
    if variant.get("observation", "pixels") not in OBSERVATIONS:
        raise TaskError(f"observation={variant['observation']!r}: expected 'pixels' or 'features'")
    if variant.get("render_mode") not in (None, "rgb_array"):
        raise TaskError(f"render_mode={variant['render_mode']!r}: expected 'rgb_array' or None")
    seeded = variant.get("seeded_from")
    if seeded is not None and not isinstance(seeded, str):
        raise TaskError(f"seeded_from={seeded!r}: expected a Minari dataset id or directory")


def make(name: str, *, seed: int | None = None, initial_states: Sequence[dict[str, Sequence[float]]] | None = None,
         **variant: Any) -> gym.Env:  # fmt: skip
    """A task env: `name` from `names()`, `seed` for its first reset, options such as `distractors=2`;
    `initial_states` (prop -> pose) are what its resets cycle through instead of sampling props."""
    workspace, task, options = resolve(name, variant)
    if options.pop("seeded_from", None) is not None:
        raise TaskError(f"{name} with seeded_from: a dataset's initial states are read by trail.envs.make_task "
                        "(or gymnasium.make of the task's id), expected initial_states here")  # fmt: skip
    return ManipulationEnv(
        TASKS[task], WORKSPACES[workspace], name=name, seed=seed, initial_states=initial_states, **options
    )


def register() -> None:
    """Register every task as a gymnasium id (`trail/JacoLift-v0`, ...); safe to call twice. The entry point
    is the env factory's, which reads a `seeded_from` dataset (a name, so registering imports nothing)."""
    for name in names():
        if gym_id(name) not in gym.registry:
            gym.register(gym_id(name), entry_point="trail.envs:make_task", kwargs={"name": name})
