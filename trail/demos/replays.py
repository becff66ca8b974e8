"""Demonstrations replayed in another env: the same reset seed and actions, so the same physics, other looks.

Replayed in the agent's env, whose body has another colour, a demonstration's frames show the expert's
behaviour in the agent's body: a discriminator that rewards the task scores them as it scores the recorded
ones; one that learned the colour scores them as agent frames (the reliance probe of the diagnostic).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from trail.demos.episodes import Episode


def replay_observations(env: gym.Env, episode: Episode) -> dict[str, np.ndarray]:
    """The T + 1 observations `env` gives for `episode`'s reset seed and actions (key -> (T + 1, ...))."""
    observation, _ = env.reset(seed=episode.seed)
    frames = [observation]
    for action in episode.actions:
        observation, *_ = env.step(action)
        frames.append(observation)
    return {key: np.stack([frame[key] for frame in frames]) for key in frames[0]}


@dataclasses.dataclass(frozen=True)
class LateFrames:
    """Frames of each episode (by default its second half) as recorded and as replayed in another env,
    concatenated: frame i of `replayed` is frame i of `recorded` in the other env's looks."""

    recorded: dict[str, np.ndarray]
    replayed: dict[str, np.ndarray]
    episodes: int


def paired_frames(env: gym.Env, episodes: Sequence[Episode], start: int | None = None,
                  stop: int | None = None) -> LateFrames:  # fmt: skip
    """`episodes`' frames [start:stop] (None: half their length, the end) as recorded and as `env` shows them."""
    recorded: list[dict[str, np.ndarray]] = []
    replayed: list[dict[str, np.ndarray]] = []
    for episode in episodes:
        frames = replay_observations(env, episode)
        first = (len(episode.actions) + 1) // 2 if start is None else start  # of the T + 1 frames
        recorded.append({key: value[first:stop] for key, value in episode.observations.items()})
        replayed.append({key: value[first:stop] for key, value in frames.items()})

    def join(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]} if parts else {}

    return LateFrames(join(recorded), join(replayed), len(episodes))


def late_frames(env: gym.Env, episodes: Sequence[Episode]) -> LateFrames:
    """`episodes`' late frames (from half their length on) as recorded and as `env` shows them."""
    return paired_frames(env, episodes)
