"""Random-policy episodes for TRAIL-Random's constraining sets (paper section 4 and Figure 8).

A uniformly random policy is run "in both expert and agent settings": the expert setting is the env the
demonstrations were recorded in (their variant, reset to their initial states; for a user's env, `env.expert`),
the agent setting is the actors' env. The frames show purposeless behaviour that differs only in
task-irrelevant features.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from trail.config import Config
from trail.replay.client import episode_chunks
from trail.tasks.factory import env_from_config

RANDOM_EPISODE_BASE = -(1 << 40)  # random-policy episode ids: negative, apart from demos (-1, -2, ...)


def random_episode(env: gym.Env, seed: int, rng: np.random.Generator) -> dict[str, Any]:
    """One episode of uniform random actions in [-1, 1] until the env ends it."""
    observation, _ = env.reset(seed=seed)
    frames, actions, rewards = [observation], [], []
    done = terminated = False
    while not done:
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        observation, reward, terminated, truncated, _ = env.step(action)
        frames.append(observation)
        actions.append(action)
        rewards.append(reward)
        done = terminated or truncated
    return {
        "observations": {key: np.stack([frame[key] for frame in frames]) for key in frames[0]},
        "actions": np.stack(actions),
        "rewards": np.asarray(rewards, np.float32),
        "terminated": bool(terminated),
    }


def recorded_variant(dataset: str | Path) -> dict[str, Any] | None:
    """The env variant a trail-demos dataset was recorded with (None when it does not say)."""
    metadata = Path(dataset) / "data" / "metadata.json"
    if not metadata.is_file():
        return None
    variant = json.loads(metadata.read_text()).get("trail_variant")
    return dict(variant) if isinstance(variant, dict) else None


def fill_random_tables(config: Config, replay: Any, demos: str, seed: int = 0) -> int:
    """Write `replay.random_episodes` random-policy episodes into each of the random tables; returns frames."""
    rng = np.random.default_rng(seed)
    if config.env.expert is not None:  # a user's env: the demonstrator's setting is a task spec of its own
        expert = env_from_config(config.env, seed=seed, task=config.env.expert)
    else:
        expert = env_from_config(config.env, seed=seed, **(recorded_variant(demos) or {}), seeded_from=demos)
    settings = {"random_expert": expert, "random_agent": env_from_config(config.env, seed=seed)}
    frames = 0
    try:
        for table, env in settings.items():
            for i in range(config.replay.random_episodes):
                episode = random_episode(env, int(rng.integers(2**31)), rng)
                chunks = episode_chunks(
                    episode["observations"], episode["actions"], episode["rewards"],
                    episode=RANDOM_EPISODE_BASE - i, terminated=episode["terminated"],
                )  # fmt: skip
                for chunk in chunks:
                    replay.insert(chunk, table=table)
                    frames += chunk.frames
    finally:
        for env in settings.values():
            env.close()
    return frames
