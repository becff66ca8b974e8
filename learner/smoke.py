"""A single-process learner run on synthetic batches: the default job until actors and replay land."""

from __future__ import annotations

import time
from collections.abc import Callable

from trail.config import Config, constraint_set_size, demo_rows
from trail.learner.learner import Learner
from trail.synthetic import SyntheticPixels, pixel_spaces


def run_smoke(config: Config, report: Callable[[dict[str, float]], None]) -> dict[str, float]:
    """Train a Learner on synthetic expert/agent pixel batches until the launch step or time budget.

    Calls ``report`` with each step's metrics and returns the last step's.
    """
    observation_space, action_space = pixel_spaces(config.env.image_size)
    learner = Learner(config, observation_space, action_space)
    data = SyntheticPixels(
        observation_space,
        action_space,
        config.learner.batch_size,
        demo_rows(config),
        constraint_set_size(config),
        config.learner.discount,
        config.launch.seed,
    )
    deadline = time.monotonic() + config.launch.max_wall_seconds
    metrics: dict[str, float] = {}
    start = time.monotonic()
    while learner.steps < config.launch.max_learner_steps and time.monotonic() < deadline:
        metrics = learner.step(data.batch()).metrics
        metrics["updates_per_second"] = learner.steps / (time.monotonic() - start)
        report(metrics)
    return metrics
