"""Demonstrations as Minari datasets: their ids and paths, and writing them.

Each episode is stored losslessly (no JPEG) in Minari's HDF5 layout: observations (T+1 per key), actions, rewards,
terminations, truncations and `infos["success"]` (T+1, the reset's info first). Episode metadata holds the `seed`
the env was reset with and the props' `initial_poses`, written as flattened `initial_poses/<prop>` attributes that
Minari's `get_episode_metadata` reads back as a nested dict (a teleoperated episode adds its operator's
`teleop_commands/<axis>`); dataset metadata names the task and variant (`trail_task`, `trail_variant`).
"""

from __future__ import annotations

import inspect
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari import __version__ as minari_version
from minari.data_collector import EpisodeBuffer
from minari.dataset.minari_storage import MinariStorage

from trail.demos.episodes import DemoError, Episode
from trail.envs import make_task
from trail.errors import first_line
from trail.tasks.env import ManipulationEnv
from trail.tasks.registry import gym_id, resolve

POSES_KEY = "initial_poses"
COMMANDS_KEY = "teleop_commands"
COMMAND_AXES = ("x", "y", "z", "yaw", "grip")  # a teleoperated episode's commands, stored one attribute each
_NOT_IN_ID = ("render_mode", "render_size")  # options that change nothing that is recorded
_ENV_DEFAULTS = {
    name: p.default
    for name, p in inspect.signature(ManipulationEnv.__init__).parameters.items()
    if p.default is not inspect.Parameter.empty
}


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


# ---- writing ------------------------------------------------------------------------------------------------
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
    env = make_task(task, **variant)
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
                entry_point="trail.envs:make_task",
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
            meta: dict[str, Any] = {f"{POSES_KEY}/{name}": pose for name, pose in episode.initial_poses.items()}
            if episode.commands is not None:  # one attribute per axis: HDF5 keeps attributes under 64 kB
                columns = np.asarray(episode.commands, np.float32).reshape(-1, len(COMMAND_AXES)).T
                meta.update(
                    {f"{COMMANDS_KEY}/{axis}": column for axis, column in zip(COMMAND_AXES, columns, strict=True)}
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
