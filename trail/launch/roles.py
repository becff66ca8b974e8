"""What each role starts with, built once for both backends: one typed spec per role, naming its entry point.

The local backend hands a spec to a spawned process and the Ray backend to a worker; either calls `run_role` on
it, which calls the role's entry point with the spec's fields by name. A new argument of a role is one field here.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, ClassVar

import numpy as np

from trail.config import Config


def process_seed(base: int, role: int, start: int) -> int:
    """An independent seed stream per (run seed, actor id, start count)."""
    return int(np.random.SeedSequence([base, role, start]).generate_state(1)[0])


@dataclasses.dataclass(frozen=True)
class ActorSpec:
    """Actor `actor_id`'s start: its seed stream and first episode id follow from how often it has started."""

    entry: ClassVar[str] = "trail.actors.actor:actor_process"
    config: Config
    actor_id: int
    replay_handle: Any
    params_handle: Any
    seed: int
    stop: Any
    run_dir: str
    episode_offset: int
    steps: int | None = None  # env steps to run; None: until `stop` (a launcher's actors)


@dataclasses.dataclass(frozen=True)
class EvaluatorSpec:
    entry: ClassVar[str] = "trail.actors.evaluator:evaluator_process"
    config: Config
    run_dir: str
    params_handle: Any
    stop: Any


@dataclasses.dataclass(frozen=True)
class LearnerSpec:
    entry: ClassVar[str] = "trail.learner.process:learner_process"
    config: Config
    run_dir: str
    spaces: tuple[Any, Any]
    replay_handle: Any
    params_handle: Any
    resume_from: str | None
    stop: Any
    done: Any
    actors_stopped: Any


RoleSpec = ActorSpec | EvaluatorSpec | LearnerSpec


def actor_spec(
    config: Config, actor_id: int, start: int, replay: Any, params: Any, stop: Any, run_dir: str
) -> ActorSpec:
    """The spec of actor `actor_id`'s start number `start` (0 for its first): start s uses the episode ids from
    s * EPISODES_PER_START, so a restarted actor never reuses one."""
    from trail.actors.actor import EPISODES_PER_START

    seed = process_seed(config.launch.seed, actor_id, start)
    return ActorSpec(config, actor_id, replay, params, seed, stop, run_dir, start * EPISODES_PER_START)


def run_role(spec: RoleSpec) -> None:
    """Run a role's entry point with its spec's fields (what a backend's process or worker calls)."""
    module, _, function = spec.entry.partition(":")
    fields = {field.name: getattr(spec, field.name) for field in dataclasses.fields(spec)}
    getattr(importlib.import_module(module), function)(**fields)
