"""Scripted-expert demonstrations as Minari datasets: record them in worker processes, write them, load them back.

`trail-demos` keeps only successful episodes (`trail-teleop` keeps what its operator kept). Each is stored
losslessly (no JPEG) in Minari's HDF5 layout: observations (T+1 per key), actions, rewards, terminations,
truncations and `infos["success"]` (T+1, the reset's info first). Episode metadata holds the `seed` the env
was reset with and the props' `initial_poses`, written as flattened `initial_poses/<prop>` attributes that
Minari's `get_episode_metadata` reads back as a nested dict (a teleoperated episode adds its operator's
`teleop_commands/<axis>`); dataset metadata names the task and variant (`trail_task`, `trail_variant`).
`merge_datasets` joins datasets of one task and variant (scripted and teleoperated alike) into one.
"""

from __future__ import annotations

import concurrent.futures
import concurrent.futures.process
import contextlib
import dataclasses
import functools
import inspect
import json
import multiprocessing
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari import __version__ as minari_version
from minari.data_collector import EpisodeBuffer
from minari.dataset.minari_storage import MinariStorage

from trail.errors import first_line
from trail.tasks.env import ManipulationEnv
from trail.tasks.episode_checks import episode_problem, raw_problem
from trail.tasks.experts import scripted_expert
from trail.tasks.registry import gym_id, make, resolve

HOLDOUT_SEED_OFFSET = 1_000_000  # holdout episodes start at seed + this, so they never share a train seed
_POSES_KEY = "initial_poses"
_COMMANDS_KEY = "teleop_commands"
COMMAND_AXES = ("x", "y", "z", "yaw", "grip")  # a teleoperated episode's commands, stored one attribute each
_NOT_IN_ID = ("render_mode", "render_size")  # options that change nothing that is recorded
_ENV_DEFAULTS = {
    name: p.default
    for name, p in inspect.signature(ManipulationEnv.__init__).parameters.items()
    if p.default is not inspect.Parameter.empty
}

ProgressCallback = Callable[[int, int], None]  # (episodes attempted, successful episodes kept)


class DemoError(ValueError):
    """A dataset that is missing, already exists, or that the expert cannot fill; the message is one line."""


@dataclasses.dataclass
class Episode:
    """One demonstration as numpy arrays, ready for a replay buffer: T steps, T+1 observations."""

    observations: dict[str, np.ndarray]  # key -> (T+1, ...); pixels uint8 (T+1, H, W, 3)
    actions: np.ndarray  # (T, action_dim) float32
    rewards: np.ndarray  # (T,) float32
    terminations: np.ndarray  # (T,) bool
    truncations: np.ndarray  # (T,) bool
    successes: np.ndarray  # (T+1,) bool: info["success"] after the reset and after every step
    seed: int  # the env was reset with this seed (and the expert seeded with it)
    initial_poses: dict[str, list[float]]  # prop -> [x, y, z, qw, qx, qy, qz] right after the reset
    commands: np.ndarray | None = None  # teleoperated: the operator's (T, 5) x, y, z, yaw, grip behind each action

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def success(self) -> bool:
        """Solved at the last step and rewarded at least once."""
        return bool(self.successes[-1]) and float(self.rewards.sum()) > 0.0


class EpisodeSteps:
    """An episode's steps as they happen (the reset first), turned into an `Episode` at the end."""

    def __init__(self, observation: dict[str, np.ndarray], info: Mapping[str, Any]):
        self.frames, self.actions, self.rewards = [observation], [], []
        self.terminations: list[bool] = []
        self.truncations: list[bool] = []
        self.successes = [bool(info["success"])]

    def __len__(self) -> int:
        return len(self.actions)

    def add(self, action: np.ndarray, step: tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]) -> None:
        """One `env.step(action)` and what it returned."""
        observation, reward, terminated, truncated, info = step
        self.frames.append(observation)
        self.actions.append(action)
        self.rewards.append(reward)
        self.terminations.append(terminated)
        self.truncations.append(truncated)
        self.successes.append(bool(info["success"]))

    def episode(self, seed: int, initial_poses: dict[str, list[float]], commands: np.ndarray | None = None) -> Episode:
        return Episode(
            observations={key: np.stack([frame[key] for frame in self.frames]) for key in self.frames[0]},
            actions=np.asarray(self.actions, dtype=np.float32),
            rewards=np.asarray(self.rewards, dtype=np.float32),
            terminations=np.asarray(self.terminations, dtype=bool),
            truncations=np.asarray(self.truncations, dtype=bool),
            successes=np.asarray(self.successes, dtype=bool),
            seed=int(seed),
            initial_poses=initial_poses,
            commands=commands,
        )


@dataclasses.dataclass
class Recording:
    """The successful episodes of a `record` call and how many seeds it took to get them."""

    episodes: list[Episode]
    attempts: int

    @property
    def discarded(self) -> int:
        return self.attempts - len(self.episodes)

    @property
    def success_rate(self) -> float:
        return len(self.episodes) / max(self.attempts, 1)


# ---- recording ------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _env(task: str, variant_json: str) -> ManipulationEnv:
    """One env per process and variant: episodes reset it with their seed, so reuse changes nothing."""
    return make(task, **json.loads(variant_json))


def record_episode(task: str, seed: int, variant: Mapping[str, Any] | None = None) -> Episode:
    """Reset `task` with `seed` and run its scripted expert (seeded with `seed` too) until the env truncates."""
    env = _env(task, json.dumps(dict(variant or {}), sort_keys=True))
    try:
        observation, info = env.reset(seed=seed)
        initial_poses = {name: list(pose) for name, pose in env.unwrapped.initial_poses.items()}
        expert = scripted_expert(env, seed=seed)
        steps = EpisodeSteps(observation, info)
        terminated = truncated = False
        while not (terminated or truncated):
            action = expert(observation)
            step = env.step(action)
            steps.add(action, step)
            observation, _, terminated, truncated, _ = step
    except Exception as error:
        raise DemoError(f"{task} episode with seed {seed}: {type(error).__name__}: {error}") from error
    return steps.episode(seed, initial_poses)


def _record_in_worker(job: tuple[str, int, dict[str, Any]]) -> Episode:
    return record_episode(*job)


@contextlib.contextmanager
def _episodes(task: str, seeds: range, variant: dict[str, Any], workers: int) -> Iterator[Iterator[Episode]]:
    """Episodes of `seeds` in seed order; with workers > 1 from a process pool, stopped when the caller is done."""
    if workers <= 1:
        yield (record_episode(task, seed, variant) for seed in seeds)
        return
    # spawn, not fork: MuJoCo's GL contexts must never be copied into a child. A worker that dies raises
    # BrokenProcessPool here instead of hanging; leaving early cancels the episodes not yet started.
    context = multiprocessing.get_context("spawn")
    pool = concurrent.futures.ProcessPoolExecutor(min(workers, len(seeds)), mp_context=context)
    try:
        yield pool.map(_record_in_worker, [(task, seed, variant) for seed in seeds])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def record(
    task: str,
    episodes: int,
    *,
    seed: int = 0,
    workers: int = 1,
    variant: Mapping[str, Any] | None = None,
    progress: ProgressCallback | None = None,
    max_attempts: int | None = None,
) -> Recording:
    """The first `episodes` successful expert episodes over seeds `seed, seed + 1, ...`, recorded by `workers`.

    Failed episodes are discarded; after `max_attempts` seeds (default 3 * episodes + 10) without enough
    successes it raises `DemoError`. The result depends on `seed` only, never on `workers`.
    """
    if episodes < 1:
        raise DemoError(f"episodes={episodes}: expected at least 1")
    variant = dict(variant or {})
    limit = max_attempts if max_attempts is not None else 3 * episodes + 10
    kept: list[Episode] = []
    attempts = 0
    try:
        with _episodes(task, range(seed, seed + limit), variant, workers) as results:
            for episode in results:
                attempts += 1
                if episode.success:
                    kept.append(episode)
                if progress is not None:
                    progress(attempts, len(kept))
                if len(kept) == episodes:
                    return Recording(kept, attempts)
    except concurrent.futures.process.BrokenProcessPool as error:
        raise DemoError(f"a process recording {task} died after {attempts} episodes (workers={workers})") from error
    raise DemoError(
        f"the scripted expert of {task} solved {len(kept)} of {attempts} episodes (seeds {seed}..{seed + limit - 1}); "
        f"{episodes} were asked for"
    )


# ---- dataset ids and paths ------------------------------------------------------------------------------------
def dataset_ids(task: str, variant: Mapping[str, Any] | None = None) -> tuple[str, str]:
    """(train id, holdout id): `trail/<workspace>-<task>[-<option>...]/expert-v0` and `.../holdout-v0`.

    Aliases resolve first and options equal to the env's defaults are left out, so equal envs share an id:
    `jaco/lift` -> `trail/jaco-lift/...`; `jaco/lift_distracted` and `jaco/lift` with `distractors=2` ->
    `trail/jaco-lift-distractors2/...`. Options follow in name order, integers appended to the name
    (`distractors2`), other values after an underscore (`appearance_expert`, `seeded_from_<id>`).
    """
    workspace, name, options = resolve(task, dict(variant or {}))
    parts = [f"{workspace}-{name}"]
    for key, value in sorted(options.items()):
        if key in _NOT_IN_ID or (key in _ENV_DEFAULTS and value == _ENV_DEFAULTS[key]) or value is None:
            continue
        text = re.sub(r"\W+", "_", str(value)).strip("_")
        is_int = isinstance(value, int) and not isinstance(value, bool)
        parts.append(f"{key}{text}" if is_int else f"{key}_{text}")
    base = "trail/" + "-".join(parts)
    return f"{base}/expert-v0", f"{base}/holdout-v0"


def datasets_root(root: Path | str | None = None) -> Path:
    """`root`, else $MINARI_DATASETS_PATH, else Minari's default `~/.minari/datasets`; always absolute (Minari's
    storage joins a relative data path onto the file names it lists, which already carry it)."""
    if root is None:
        root = os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets"
    return Path(root).expanduser().absolute()


def check_writable(dataset_id: str, root: Path | str | None = None, force: bool = False) -> Path:
    """The directory `dataset_id` will be written to; raises `DemoError` if it exists and `force` is off."""
    path = datasets_root(root) / dataset_id
    if path.exists() and not force:
        raise DemoError(f"dataset {path} already exists; pass --force to replace it")
    # Before any episode is recorded: the nearest existing folder must take a file (a probe, removed at once).
    existing = next(parent for parent in path.parents if parent.exists())
    if not existing.is_dir():
        raise DemoError(f"cannot write dataset {path}: {existing} is a file, expected a directory")
    try:
        descriptor, probe = tempfile.mkstemp(prefix=".trail-probe-", dir=existing)
    except OSError as error:
        raise DemoError(f"cannot write dataset {path}: {existing}: {error.strerror}") from None
    os.close(descriptor)
    os.unlink(probe)
    return path


def _data_path(dataset: str | Path, root: Path | str | None = None) -> Path:
    """The `data/` folder of a dataset given as a directory (or its `data/` folder) or as an id under the root."""
    path = Path(dataset).expanduser().absolute()
    by_id = datasets_root(root) / str(dataset) / "data"
    for candidate in (path / "data", path, by_id):
        if (candidate / "metadata.json").is_file():
            return candidate
    raise DemoError(f"demonstration dataset {str(dataset)!r} not found (no directory {path}, no {by_id})")


def dataset_dir(dataset: str | Path, root: Path | str | None = None) -> Path:
    """The directory of a dataset given as an id under `root` / $MINARI_DATASETS_PATH or as a directory."""
    return _data_path(dataset, root).parent


def read_storage(dataset: str | Path, root: Path | str | None = None) -> MinariStorage:
    """A dataset's Minari storage (metadata, spaces, episodes); DemoError naming one that cannot be read."""
    path = _data_path(dataset, root)
    try:
        return MinariStorage.read(path)
    except Exception as error:  # Minari's metadata and h5py's files fail in open-ended ways when damaged
        reason = first_line(error)
        raise DemoError(f"demonstration dataset {str(dataset)!r} at {path} cannot be read: {reason}") from None


# ---- writing --------------------------------------------------------------------------------------------------
def write_dataset(
    dataset_id: str,
    episodes: Iterable[Episode],
    root: Path | str | None = None,
    *,
    task: str,
    variant: Mapping[str, Any] | None = None,
    force: bool = False,
    metadata: Mapping[str, Any] | None = None,
    algorithm: str = "trail.tasks.scripted_expert",
    description: str | None = None,
) -> Path:
    """Write `episodes` as Minari dataset `dataset_id` under `root` (a MINARI_DATASETS_PATH); returns its path.

    The dataset is built in a hidden sibling `.<name>.tmp-<pid>` and renamed into place once complete, so an
    interrupted write leaves nothing under the final name; with `force` an old dataset is replaced only then.
    `metadata` adds dataset-level keys next to `trail_task` and `trail_variant`; `algorithm` is Minari's
    `algorithm_name` (who made the actions: the scripted expert, or `trail.teleop` for a human).
    """
    variant = dict(variant or {})
    final = check_writable(dataset_id, root, force)
    env = make(task, **variant)
    observation_space, action_space = env.observation_space, env.action_space
    env.close()
    staging = final.with_name(f".{final.name}.tmp-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        staging.mkdir(parents=True)
        storage = MinariStorage.new(
            staging / "data",
            observation_space=observation_space,
            action_space=action_space,
            env_spec=EnvSpec(
                gym_id(task),
                entry_point="trail.tasks.registry:make",
                kwargs={"name": task, **variant},
                disable_env_checker=True,
            ),
            jpeg_encoding=False,
        )
        storage.update_metadata(
            {
                "dataset_id": dataset_id,
                "minari_version": minari_version,
                "algorithm_name": algorithm,
                "description": description
                or f"Successful scripted-expert episodes of {task}, variant {variant}, pixels lossless.",
                "trail_task": task,
                "trail_variant": variant,
                **(metadata or {}),
            }
        )
        episode_metadata = []
        for episode in episodes:
            storage.update_episodes([_buffer(episode)])
            meta: dict[str, Any] = {f"{_POSES_KEY}/{name}": pose for name, pose in episode.initial_poses.items()}
            if episode.commands is not None:  # one attribute per axis: HDF5 keeps attributes under 64 kB
                columns = np.asarray(episode.commands, np.float32).reshape(-1, len(COMMAND_AXES)).T
                meta.update(
                    {f"{_COMMANDS_KEY}/{axis}": column for axis, column in zip(COMMAND_AXES, columns, strict=True)}
                )
            episode_metadata.append(meta)
        if not episode_metadata:
            raise DemoError(f"dataset {dataset_id}: no episodes to write")
        storage.update_episode_metadata(episode_metadata, range(len(episode_metadata)))
        _replace(staging, final)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    _mark_namespaces(datasets_root(root), dataset_id)
    return final


def _buffer(episode: Episode) -> EpisodeBuffer:
    """A Minari episode buffer built from arrays (`EpisodeBuffer.add_step_data` would import jax)."""
    return EpisodeBuffer(
        seed=episode.seed,
        observations=episode.observations,
        actions=episode.actions,
        rewards=episode.rewards,
        terminations=episode.terminations,
        truncations=episode.truncations,
        infos={"success": episode.successes},
    )


def _replace(staging: Path, final: Path) -> None:
    """Rename `staging` to `final`; an existing `final` moves aside first and is deleted only afterwards."""
    if not final.exists():
        staging.rename(final)
        return
    old = final.with_name(f".{final.name}.old-{os.getpid()}")
    shutil.rmtree(old, ignore_errors=True)
    final.rename(old)
    try:
        staging.rename(final)
    except BaseException:
        old.rename(final)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _mark_namespaces(root: Path, dataset_id: str) -> None:
    """Give every namespace above the dataset the metadata file `minari.list_local_namespaces` looks for."""
    parts = dataset_id.split("/")[:-1]
    for depth in range(1, len(parts) + 1):
        marker = root.joinpath(*parts[:depth], "namespace_metadata.json")
        if not marker.exists():
            marker.write_text("{}")


def count_episodes(dataset: str | Path, root: Path | str | None = None) -> int:
    """The number of episodes in a dataset, from its metadata only."""
    return int(read_storage(dataset, root).total_episodes)


# ---- loading --------------------------------------------------------------------------------------------------
def _poses(metadata: Mapping[str, Any], dataset: str | Path) -> dict[str, list[float]]:
    poses = metadata.get(_POSES_KEY)
    if not isinstance(poses, Mapping) or not poses:
        raise DemoError(f"demonstration dataset {str(dataset)!r} has episodes without {_POSES_KEY} metadata")
    return {name: [float(x) for x in np.asarray(pose).ravel()] for name, pose in poses.items()}


def _commands(metadata: Mapping[str, Any]) -> np.ndarray | None:
    columns = metadata.get(_COMMANDS_KEY)
    if not isinstance(columns, Mapping):
        return None
    return np.stack([np.asarray(columns[axis], np.float32) for axis in COMMAND_AXES], axis=1)


def load_episodes(
    dataset: str | Path, root: Path | str | None = None, observations: Callable[[Any], dict] | None = None
) -> list[Episode]:
    """Every episode of a dataset (an id under `root` / $MINARI_DATASETS_PATH, or a directory) as arrays; a
    dataset TRAIL did not write has its stacked observations put in TRAIL's form by `observations`
    (trail.tasks.datasets) and no initial poses. Each episode is checked against the spaces the dataset declares."""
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
