"""The spurious-feature check: does a discriminator configuration stay bounded and ignore a spurious bit?

Trains a Learner on :func:`trail.synthetic.spurious_feature_batch` data and probes D on frames that
separate the two explanations: an agent frame that reached the goal (task-relevant cue, no spurious bit)
and an expert frame without the goal (spurious bit only), plus a plain agent frame. A task-relevant D
scores the goal frame high and, above all, higher than the plain agent frame: that contrast is the
reward signal an agent (which never shows the bit) can climb.
"""

from __future__ import annotations

import torch

from trail.config import Config, demo_rows
from trail.learner.learner import Learner
from trail.synthetic import features_spaces, spurious_feature_batch

FEATURES = 8


def spurious_feature_run(config: Config, steps: int, goal_fraction: float = 0.0, seed: int = 0) -> dict[str, float]:
    """Train for ``steps`` and return the last metrics plus the worst |logit|, the share of steps the TRAIL
    constraint was active and the probe scores."""
    observation_space, action_space = features_spaces(FEATURES, action_dim=2)
    learner = Learner(config, observation_space, action_space)
    generator = torch.Generator().manual_seed(seed)
    batch_size, demos = config.learner.batch_size, demo_rows(config)
    constraint = config.replay.constraint_batch_size
    worst, violation, active, metrics = 0.0, 0.0, 0.0, {}
    for _ in range(steps):
        batch = spurious_feature_batch(batch_size, demos, constraint, generator, goal_fraction, FEATURES)
        metrics = learner.step(batch).metrics
        worst = max(worst, metrics.get("logit_abs_max", 0.0))
        violation += abs(metrics.get("constraint_accuracy", metrics.get("accuracy", 0.5)) - 0.5) / steps
        active += metrics.get("constraint_active", 0.0) / steps
    probes = {}
    if learner.discriminator is not None:
        probe = torch.randn(3, 256, FEATURES, generator=generator)
        probe[0, :, :3] = torch.tensor([0.0, 1.0, 0.0])  # agent frame that reached the goal
        probe[1, :, :3] = torch.tensor([1.0, 0.0, 0.0])  # expert frame, goal not (yet) reached
        probe[2, :, :3] = torch.tensor([0.0, 0.0, 0.0])  # agent frame, goal not reached
        with torch.no_grad():
            scores = torch.sigmoid(learner.discriminator({"features": probe.flatten(0, 1)})).view(3, -1).mean(1)
        probes = dict(zip(("probe_goal_score", "probe_bit_score", "probe_agent_score"), scores.tolist(), strict=True))
    return {**metrics, "logit_abs_max": worst, "mean_accuracy_gap": violation, "active_share": active, **probes}
