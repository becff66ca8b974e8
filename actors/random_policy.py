"""Random actions for TRAIL's constraining sets: random-policy episodes (TRAIL-Random, paper section 4 and
Figure 8) and random branches from demonstration states (issue 40's C2).

A uniformly random policy is run "in both expert and agent settings": the expert setting is the env the
demonstrations were recorded in (their variant; for a user's env, `env.expert`), the agent setting is the actors'
env. The two sets are paired: episode i of each resets from the same seed and takes the same random actions, so
every expert-setting frame has an agent-setting twin that differs only in the settings' task-irrelevant features
("can only be identified ... using spurious features", paper section 4), not in where the props are.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from trail.config import Config
from trail.demos.replays import LateFrames
from trail.envs import env_from_config
from trail.replay.client import episode_chunks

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


def expert_setting(config: Config, demos: str, seed: int = 0) -> gym.Env:
    """The env of the demonstrator's setting: for a user's env `env.expert`, else the actors' env with the
    variant the demonstrations were recorded in. Their appearance, not their initial states: those would set the
    random-policy sets apart by where the props are."""
    if config.env.expert is not None:  # a user's env: the demonstrator's setting is a task spec of its own
        return env_from_config(config.env, seed=seed, task=config.env.expert)
    variant = {k: v for k, v in (recorded_variant(demos) or {}).items() if k != "seeded_from"}
    return env_from_config(config.env, seed=seed, **variant)


def _settings(config: Config, demos: str, seed: int) -> tuple[gym.Env, gym.Env]:
    """The demonstrator's setting and the actors', the two every pair of constraining episodes runs in."""
    return expert_setting(config, demos, seed), env_from_config(config.env, seed=seed)


def _random_pairs(settings: tuple[gym.Env, gym.Env], count: int, rng: np.random.Generator) -> Iterator[list[dict]]:
    """`count` random-policy episodes in each setting, pair i from the same reset seed with the same actions."""
    for _ in range(count):
        reset_seed, action_seed = int(rng.integers(2**31)), int(rng.integers(2**63))
        yield [random_episode(env, reset_seed, np.random.default_rng(action_seed)) for env in settings]


def _common(pair: list[dict[str, np.ndarray]]) -> list[dict[str, np.ndarray]]:
    """A pair's frames cut to the shorter one (one setting's episode may end first)."""
    length = min(len(next(iter(frames.values()))) for frames in pair)
    return [{key: value[:length] for key, value in frames.items()} for frames in pair]


def random_twins(config: Config, demos: str, episodes: int, seed: int) -> LateFrames:
    """`episodes` random-policy episodes in the demonstrator's setting (`recorded`) and their twins in the
    actors' env (`replayed`: the same reset seed and actions, frame by frame): TRAIL-Random's kind of
    constraining frames, for the colour-effect probe."""
    settings = _settings(config, demos, seed)
    try:
        pairs = [_common([e["observations"] for e in pair]) for pair in
                 _random_pairs(settings, episodes, np.random.default_rng(seed))]  # fmt: skip
    finally:
        for env in settings:
            env.close()
    return LateFrames(_join([p[0] for p in pairs]), _join([p[1] for p in pairs]), episodes)


Branch = tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]  # expert frames, agent frames, actions


def demo_branches(config: Config, demos: str, count: int, seed: int) -> list[Branch]:
    """`count` random-action branches from demonstration states (issue 40's C2), each in the demonstrator's
    setting and the actors', frame for frame: pick a training demonstration and a time t uniformly, replay its
    actions from its reset seed up to t in each setting, then take `replay.branch_length` uniformly random
    actions, the same in both, keeping the frames from t on. The sets then hold states from the whole task
    region, where the agent's reward is decided, and differ only in looks."""
    from trail.demos.datasets import load_demos

    episodes = load_demos(demos, config.env)
    rng = np.random.default_rng(seed)
    settings = _settings(config, demos, seed)
    branches: list[Branch] = []
    try:
        for _ in range(count):
            episode = episodes[int(rng.integers(len(episodes)))]
            t = int(rng.integers(len(episode.actions)))  # any frame that has a step after it
            shape = (config.replay.branch_length, *settings[1].action_space.shape)
            actions = rng.uniform(-1.0, 1.0, shape).astype(np.float32)
            expert, agent = _common([_branch(env, episode.seed, episode.actions[:t], actions) for env in settings])
            branches.append((expert, agent, actions[: len(next(iter(expert.values()))) - 1]))
    finally:
        for env in settings:
            env.close()
    return branches


def branch_twins(config: Config, demos: str, count: int, seed: int) -> LateFrames:
    """`demo_branches` joined: the expert-setting frames (`recorded`) and their agent-setting twins."""
    branches = demo_branches(config, demos, count, seed)
    return LateFrames(_join([b[0] for b in branches]), _join([b[1] for b in branches]), count)


def _branch(env: gym.Env, seed: int, prefix: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Reset with `seed`, step `prefix` unrecorded, then record the frame reached and one per `actions` step."""
    observation, _ = env.reset(seed=seed)
    for action in prefix:
        observation, *_ = env.step(action)
    frames = [observation]
    for action in actions:
        observation, _, terminated, truncated, _ = env.step(action)
        frames.append(observation)
        if terminated or truncated:
            break
    return {key: np.stack([frame[key] for frame in frames]) for key in frames[0]}


def _join(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}


def fill_branch_tables(config: Config, replay: Any, demos: str, seed: int = 0) -> int:
    """Write `replay.branches` demonstration-state branches into the random tables (branch i of both the same
    state and actions in the two settings); returns frames."""
    frames = 0
    for i, (expert, agent, actions) in enumerate(demo_branches(config, demos, config.replay.branches, seed)):
        for table, observations in (("random_expert", expert), ("random_agent", agent)):
            rewards = np.zeros(len(actions), np.float32)
            for chunk in episode_chunks(observations, actions, rewards, episode=RANDOM_EPISODE_BASE - i):
                replay.insert(chunk, table=table)
                frames += chunk.frames
    return frames


def fill_random_tables(config: Config, replay: Any, demos: str, seed: int = 0) -> int:
    """Write `replay.random_episodes` paired random-policy episodes into each of the random tables (episode i of
    both from the same reset seed with the same actions); returns frames."""
    settings = _settings(config, demos, seed)
    frames = 0
    try:
        for i, pair in enumerate(_random_pairs(settings, config.replay.random_episodes, np.random.default_rng(seed))):
            for table, episode in zip(("random_expert", "random_agent"), pair, strict=True):
                chunks = episode_chunks(
                    episode["observations"], episode["actions"], episode["rewards"],
                    episode=RANDOM_EPISODE_BASE - i, terminated=episode["terminated"],
                )  # fmt: skip
                for chunk in chunks:
                    replay.insert(chunk, table=table)
                    frames += chunk.frames
    finally:
        for env in settings:
            env.close()
    return frames
