"""Demonstration datasets loaded back: every episode as arrays, checked against the spaces the dataset declares,
or only the props' initial poses (what `seeded_from` resets to)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from trail.demos.checks import episode_problem, raw_problem
from trail.demos.episodes import DemoError, Episode
from trail.demos.store import COMMAND_AXES, COMMANDS_KEY, POSES_KEY, read_storage
from trail.errors import first_line


def count_episodes(dataset: str | Path, root: Path | str | None = None) -> int:
    """The number of episodes in a dataset, from its metadata only."""
    return int(read_storage(dataset, root).total_episodes)


def _poses(metadata: Mapping[str, Any], dataset: str | Path) -> dict[str, list[float]]:
    poses = metadata.get(POSES_KEY)
    if not isinstance(poses, Mapping) or not poses:
        raise DemoError(f"demonstration dataset {str(dataset)!r} has episodes without {POSES_KEY} metadata")
    return {name: [float(x) for x in np.asarray(pose).ravel()] for name, pose in poses.items()}


def _commands(metadata: Mapping[str, Any]) -> np.ndarray | None:
    columns = metadata.get(COMMANDS_KEY)
    if not isinstance(columns, Mapping):
        return None
    return np.stack([np.asarray(columns[axis], np.float32) for axis in COMMAND_AXES], axis=1)


def load_episodes(
    dataset: str | Path, root: Path | str | None = None, observations: Callable[[Any], dict] | None = None
) -> list[Episode]:
    """Every episode of a dataset (an id under `root` / $MINARI_DATASETS_PATH, or a directory) as arrays; a
    dataset TRAIL did not write has its stacked observations put in TRAIL's form by `observations`
    (trail.demos.datasets) and no initial poses. Each episode is checked against the spaces the dataset declares."""
    storage = read_storage(dataset, root)
    name = str(dataset)
    try:
        indices = range(storage.total_episodes)
        metadata = list(storage.get_episode_metadata(indices))
        ours = isinstance(storage.metadata.get("trail_task"), str)
        episodes = []
        for data, meta in zip(storage.get_episodes(indices), metadata, strict=True):
            problem = raw_problem(data["observations"], storage.observation_space, "observations") or raw_problem(
                data["actions"], storage.action_space, "actions"
            )
            if problem is not None:
                raise DemoError(f"demonstration dataset {name!r}, episode {data.get('id')}: {problem}")
            episodes.append(_episode(data, meta, observations, _poses(meta, dataset) if ours else {}))
    except DemoError:
        raise
    except Exception as error:  # h5py and Minari fail in open-ended ways on a damaged file
        raise DemoError(f"demonstration dataset {name!r} at {storage.data_path} cannot be read: "
                        f"{first_line(error)}") from None  # fmt: skip
    for index, episode in enumerate(episodes):
        problem = episode_problem(episode)
        if problem is not None:
            raise DemoError(f"demonstration dataset {name!r}, episode {index}: {problem}")
    return episodes


def _episode(data: Mapping[str, Any], meta: Mapping[str, Any], observations: Callable[[Any], dict] | None,
             poses: dict[str, list[float]]) -> Episode:  # fmt: skip
    rewards = np.asarray(data["rewards"], dtype=np.float32)
    successes = (data.get("infos") or {}).get("success")
    if successes is None:  # not written by trail: success is the reward, unknown at the reset
        successes = np.concatenate([[False], rewards > 0])
    raw = data["observations"]
    seed = meta.get("seed")
    return Episode(
        observations=observations(raw) if observations is not None else {k: np.asarray(v) for k, v in raw.items()},
        actions=np.asarray(data["actions"], dtype=np.float32),
        rewards=rewards,
        terminations=np.asarray(data["terminations"], dtype=bool),
        truncations=np.asarray(data["truncations"], dtype=bool),
        successes=np.asarray(successes, dtype=bool),
        seed=int(seed) if seed is not None else -1,
        initial_poses=poses,
        commands=_commands(meta),
    )


def load_initial_states(dataset: str | Path) -> list[dict[str, list[float]]]:
    """The initial prop poses of every episode, from episode metadata only (no observations are read)."""
    storage = read_storage(dataset)
    return [_poses(meta, dataset) for meta in storage.get_episode_metadata(range(storage.total_episodes))]
