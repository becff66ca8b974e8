"""Helpers of the replay tests: a small observation space, coded episodes and a replay filled with them.

A module of its own (no test in it, no skip), so the replay and backend tests share it.
"""

from __future__ import annotations

import types

import gymnasium as gym
import numpy as np

from trail.replay import LocalReplay, episode_chunks
from trail.sections import ReplayConfig

SPACE = gym.spaces.Dict(
    {
        "pixels_front": gym.spaces.Box(0, 255, (4, 4, 3), np.uint8),
        "proprio": gym.spaces.Box(-9e9, 9e9, (2,), np.float32),
    }
)
ACTIONS = gym.spaces.Box(-1, 1, (3,), np.float32)


def episode(steps: int, tag: int):
    """Frames whose proprio[0] is tag * 1000 + step, so every gathered frame names its episode and step."""
    codes = tag * 1000 + np.arange(steps + 1)
    observations = {
        "pixels_front": np.broadcast_to((codes % 251).astype(np.uint8)[:, None, None, None], (steps + 1, 4, 4, 3)),
        "proprio": np.stack([codes, -codes], 1).astype(np.float32),
    }
    actions = np.repeat(codes[:-1, None], 3, 1).astype(np.float32)
    rewards = (np.arange(steps) % 3 == 0).astype(np.float32)
    return observations, actions, rewards


def make_replay(
    chunk_size: int | None = 4,
    episodes=((10, 1), (7, 2), (12, 3)),
    demos=(),
    terminated=(),
    random_capacity=0,
    **config,
):
    settings = {"capacity": 200, "n_step": 1, "demo_fraction": 0.0, "constraint_batch_size": 0, **config}
    replay = LocalReplay.create(
        ReplayConfig(**settings), SPACE, ACTIONS, discount=0.9, seed=0, random_capacity=random_capacity
    )
    for steps, tag in episodes:
        obs, act, rew = episode(steps, tag)
        for chunk in episode_chunks(obs, act, rew, episode=tag, chunk_size=chunk_size, terminated=tag in terminated):
            replay.insert(chunk)
    if demos:
        replay.add_demonstrations(
            types.SimpleNamespace(observations=o, actions=a, rewards=r) for o, a, r in (episode(s, t) for s, t in demos)
        )
    return replay
