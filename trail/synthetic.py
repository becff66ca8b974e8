"""Synthetic learner batches with a known expert/agent difference, for smoke runs, tests and benchmarks;
and a synthetic run directory (metrics and media) for the recording and dashboard.

Two kinds: ``pixels`` frames where expert observations show a bright square (a task-relevant goal cue)
that agent frames lack, and ``features`` vectors where expert and agent differ in one spurious bit
(and, optionally, a goal feature that only late expert frames have).
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from trail.batch import Batch
from trail.observations import camera_keys

PROPRIO_DIM = 12
ACTION_DIM = 9
PATCH = 8  # side of the expert's goal square, pixels


def pixel_spaces(
    image_size: int = 64, cameras: tuple[str, ...] = ("pixels_front",), action_dim: int = ACTION_DIM
) -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """Observation space with uint8 cameras + float proprio, and a [-1, 1] action box."""
    spaces: dict[str, gym.Space] = {
        key: gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8) for key in cameras
    }
    spaces["joint_positions"] = gym.spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32)
    return gym.spaces.Dict(spaces), gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)


def features_spaces(dim: int = 8, action_dim: int = 2) -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """A camera-free observation space (the env factory's ``features`` mode)."""
    observation = gym.spaces.Dict({"features": gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)})
    return observation, gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)


class SyntheticPixels:
    """Batches of pixel transitions: expert frames carry a goal square, agent and early frames do not.

    Demonstration actions are a fixed linear map of proprioception (so BC has something to learn),
    agent actions are uniform; the environment reward is 1 on expert frames.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        action_space: gym.spaces.Box,
        batch_size: int,
        demo_rows: int,
        constraint_size: int = 0,
        discount: float = 0.99,
        seed: int = 0,
    ) -> None:
        self.cameras = camera_keys(observation_space)
        self.size = observation_space[self.cameras[0]].shape[0]
        self.action_dim = int(np.prod(action_space.shape))
        self.batch_size, self.demo_rows, self.constraint_size = batch_size, demo_rows, constraint_size
        self.discount = discount
        self.generator = torch.Generator().manual_seed(seed)
        self.expert_map = torch.randn(PROPRIO_DIM, self.action_dim, generator=self.generator) / PROPRIO_DIM**0.5

    def observation(self, rows: int, expert_rows: int) -> dict[str, Tensor]:
        """``rows`` observations whose first ``expert_rows`` show the goal square."""
        observation: dict[str, Tensor] = {}
        for key in self.cameras:
            frames = torch.randint(0, 96, (rows, self.size, self.size, 3), generator=self.generator, dtype=torch.uint8)
            frames[:expert_rows, 2 : 2 + PATCH, 2 : 2 + PATCH] = 255
            observation[key] = frames
        observation["joint_positions"] = torch.randn(rows, PROPRIO_DIM, generator=self.generator)
        return observation

    def batch(self) -> Batch:
        """A fresh batch; demonstrations come first (rows ``[0, demo_rows)``)."""
        rows, demos = self.batch_size, self.demo_rows
        observation = self.observation(rows, demos)
        action = torch.rand(rows, self.action_dim, generator=self.generator) * 2 - 1
        action[:demos] = torch.tanh(observation["joint_positions"][:demos] @ self.expert_map)
        is_demo = torch.arange(rows) < demos
        constraint = {}
        if self.constraint_size:
            constraint = {
                "constraint_expert": self.observation(self.constraint_size, 0),
                "constraint_agent": self.observation(self.constraint_size, 0),
            }
        return Batch(
            observation=observation,
            action=action,
            next_observation=self.observation(rows, demos),
            discount=torch.full((rows,), self.discount),
            reward_discount=torch.ones(rows, 1),
            env_reward=is_demo.float()[:, None],
            is_demo=is_demo,
            weight=torch.ones(rows),
            **constraint,
        )


def spurious_feature_batch(
    batch_size: int,
    demo_rows: int,
    constraint_size: int,
    generator: torch.Generator,
    goal_fraction: float = 0.0,
    dim: int = 8,
    action_dim: int = 2,
) -> Batch:
    """Features where expert and agent differ in feature 0, a spurious bit (1 on expert frames, 0 on agent).

    Feature 1 is the task-relevant goal cue: 1 on a ``goal_fraction`` of expert frames (the late,
    solved part of a demonstration), never on agent frames or on the constraining sets. Feature 2 marks
    the constraining sets' early frames (the arm still at its home pose), so D can tell them from the
    rest. The other features are the same noise for both. With ``goal_fraction = 0`` only the bit
    separates expert from agent: the TRAIL constraint then stays violated, and the literal reversed loss,
    free to push early frames apart from the rest, is unbounded.
    """

    def frames(rows: int, expert_rows: int, goal_rows: int = 0, early: bool = False) -> dict[str, Tensor]:
        features = torch.randn(rows, dim, generator=generator)
        features[:, 0] = (torch.arange(rows) < expert_rows).float()
        features[:, 1] = (torch.arange(rows) < goal_rows).float()
        features[:, 2] = float(early)
        return {"features": features}

    rows, goals = batch_size, round(demo_rows * goal_fraction)
    is_demo = torch.arange(rows) < demo_rows
    return Batch(
        observation=frames(rows, demo_rows, goals),
        action=torch.rand(rows, action_dim, generator=generator) * 2 - 1,
        next_observation=frames(rows, demo_rows, goals),
        discount=torch.full((rows,), 0.99),
        reward_discount=torch.ones(rows, 1),
        env_reward=torch.zeros(rows, 1),
        is_demo=is_demo,
        weight=torch.ones(rows),
        constraint_expert=frames(constraint_size, constraint_size, early=True),
        constraint_agent=frames(constraint_size, 0, early=True),
    )


SYNTHETIC_FRAMES = np.random.default_rng(0).integers(0, 255, (11, 32, 32, 3), dtype=np.uint8)


def synthetic_run(run: Path, with_media: bool = True, start: float | None = None) -> None:
    """A small run's metrics.jsonl: learner, actor and evaluator rows with every recorded key, and (with
    `with_media`) an evaluation episode and TRAIL constraining sets under DIR/media."""
    from trail.telemetry import media
    from trail.telemetry.metrics import MetricsWriter
    from trail.telemetry.recording import EVALUATOR_SCALARS, LEARNER_SCALARS

    run.mkdir(parents=True, exist_ok=True)
    start = time.time() if start is None else start
    frames = SYNTHETIC_FRAMES
    with MetricsWriter(run / "metrics.jsonl") as writer:
        for i in range(4):
            scalars = {key: 0.1 * i for key in LEARNER_SCALARS}
            writer.write({"time": start + i, "role": "learner", "learner_step": 10 * (i + 1), "actor_steps": 100 * i,
                          **scalars})  # fmt: skip
            for actor_id in (0, 1):
                writer.write({"time": start + i, "role": "actor", "actor_id": actor_id, "actor_steps": 50 * i,
                              "episodes": i, "early_stops": 0, "version_lag": actor_id})  # fmt: skip
        row = {"time": start + 5, "role": "evaluator", "learner_step": 40, **{key: 0.5 for key in EVALUATOR_SCALARS}}
        if with_media:
            row["media"] = media.save_media(run, "evaluator-40", {
                "kind": np.asarray(media.EVAL_EPISODE), "frames": frames[[0, 3, 6, 10]],
                "frame_index": np.array([0, 3, 6, 10]), "rewards": np.zeros(10, np.float32),
                "scores": np.linspace(0, 1, 11, dtype=np.float32), "saliency": np.ones((4, 16, 16), np.float32),
                "video": frames, "fps": np.asarray(20.0),
            })  # fmt: skip
        writer.write(row)
        if with_media:
            sets = media.save_media(run, "learner-40", {
                "kind": np.asarray(media.CONSTRAINT_SETS), "expert_frames": frames[:3], "agent_frames": frames[3:6],
                "expert_scores": np.ones(3, np.float32), "agent_scores": np.zeros(3, np.float32),
            })  # fmt: skip
            writer.write({"time": start + 6, "role": "learner", "learner_step": 50, "actor_steps": 400, "media": sets})
