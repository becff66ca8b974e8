"""A run directory's layout and the files the launcher owns in it; demonstrations the run trains from.

``config.yaml`` (the resolved config), ``metrics.jsonl``, ``processes.json`` (name -> pid), ``run.json``
(the demo datasets, process start counts, wall seconds so far, how the run ended), ``checkpoints/``,
``logs/`` and, when the run records its own demonstrations, ``demos/`` (Minari datasets). ``.lock`` is
flocked by the live launcher and holds its pid.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from trail.config import Config, config_to_yaml, load_config
from trail.errors import first_line

LOCK_FILE = ".lock"
# What a run writes (the Rerun recording and its media included); --force removes these and nothing else.
_OWNED = ("config.yaml", "metrics.jsonl", "metrics.superseded.jsonl", "processes.json", "run.json", "checkpoints",
          "logs", "recording.rrd", "media", "tracking.json", "tensorboard", "mlflow", "wandb")  # fmt: skip


class RunDirError(ValueError):
    """A run directory that cannot be used as asked; the message is one line."""


@dataclasses.dataclass
class RunDirLock:
    """An exclusive flock on a run directory's ``.lock``, held while the launcher lives (the kernel drops it
    however the process ends, SIGKILL included)."""

    fd: int

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary and a rename: a reader never sees half of it."""
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        temporary.write_text(text)
        os.replace(temporary, path)
    finally:  # a full disk leaves the old file whole and no partial temporary beside it
        temporary.unlink(missing_ok=True)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value >= 0


def _state_problem(state: dict[str, Any]) -> str | None:
    """What in run.json does not have the type the launcher writes, if anything (keys it does not write pass)."""
    demos = state.get("demos")
    if demos is not None and not (
        isinstance(demos, dict) and isinstance(demos.get("train"), str) and isinstance(demos.get("holdout"), str | None)
    ):
        return "demos is not {train: DIR, holdout: DIR or null}"
    starts = state.get("starts", {})
    if not (isinstance(starts, dict) and all(type(v) is int and v >= 0 for v in starts.values())):
        return "starts is not {role: count}"
    for key in ("wall_seconds", "resumes"):
        if key in state and not _number(state[key]):
            return f"{key} is {str(state[key])[:40]!r}, expected a number >= 0"
    end = state.get("end")
    if end is not None and not (
        isinstance(end, dict) and isinstance(end.get("reason", ""), str)
        and type(end.get("learner_step", 0)) is int and isinstance(end.get("complete", False), bool)
    ):  # fmt: skip
        return "end is not {reason: TEXT, complete: BOOL, learner_step: N, ...}"
    return None


@dataclasses.dataclass(frozen=True)
class DemoPaths:
    """Dataset directories of the training demonstrations and (optionally) the held-out ones."""

    train: str
    holdout: str | None = None


@dataclasses.dataclass(frozen=True)
class RunDir:
    path: Path

    def __post_init__(self) -> None:
        # Absolute from here on: Minari joins a relative data path twice, and roles may run in another cwd.
        object.__setattr__(self, "path", Path(self.path).expanduser().absolute())

    config_file = property(lambda self: self.path / "config.yaml")
    metrics_file = property(lambda self: self.path / "metrics.jsonl")
    processes_file = property(lambda self: self.path / "processes.json")
    state_file = property(lambda self: self.path / "run.json")
    checkpoints = property(lambda self: self.path / "checkpoints")
    logs = property(lambda self: self.path / "logs")
    demos = property(lambda self: self.path / "demos")

    def lock(self) -> RunDirLock:
        """Take the run's lock (the directory must exist); a live launcher holding it is named in the error."""
        try:
            fd = os.open(self.path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise RunDirError(f"cannot lock run directory {self.path}: {error.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(
                f"run directory {self.path} is in use by a live launcher (pid {holder}): expected that run to end "
                "first, or another --run-dir"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        return RunDirLock(fd)

    def holder(self) -> int | None:
        """The pid of the live launcher holding the run's lock, or None when no process holds it."""
        try:
            fd = os.open(self.path / LOCK_FILE, os.O_RDONLY)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # granted only while no launcher holds it exclusively
        except BlockingIOError:
            text = os.pread(fd, 32, 0).decode(errors="replace").strip()
            return int(text) if text.isdigit() else -1
        finally:
            os.close(fd)  # closing drops a lock this probe took
        return None

    def prepare(self, *, resume: bool = False, force: bool = False) -> None:
        """Check the directory fits a new run (empty, or `force`) or a resumed one; then create the layout."""
        if resume:
            if not self.config_file.is_file():
                raise RunDirError(f"cannot resume {self.path}: it holds no config.yaml of a run")
        elif self.path.exists() and any(entry.name != LOCK_FILE for entry in self.path.iterdir()):
            if not force:
                raise RunDirError(
                    f"run directory {self.path} is not empty: expected an empty or new directory "
                    "(--resume continues the run in it, --force starts over)"
                )
            for name in _OWNED:  # the previous run's files go; recorded demos (and anything else) stay
                target = self.path / name
                if target.is_dir():
                    shutil.rmtree(target)
                elif target.exists():
                    target.unlink()
        try:
            for directory in (self.path, self.checkpoints, self.logs):
                directory.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise RunDirError(f"cannot create run directory {self.path}: {error.strerror}") from None

    def write_config(self, config: Config) -> None:
        write_atomic(self.config_file, config_to_yaml(config))

    def read_config(self, overrides: list[str] | tuple[str, ...] = ()) -> Config:
        if not self.config_file.is_file():
            raise RunDirError(f"{self.path} is not a run directory: it has no config.yaml")
        return load_config(self.config_file, overrides)

    def write_processes(self, pids: dict[str, int]) -> None:
        write_atomic(self.processes_file, json.dumps(pids, indent=1) + "\n")

    def read_state(self) -> dict[str, Any]:
        """run.json ({} before the first launch); a torn or foreign one is a one-line `RunDirError`."""
        if not self.state_file.is_file():
            return {}
        expected = "expected the JSON object the launcher writes"
        try:
            state = json.loads(self.state_file.read_bytes())
        except (OSError, ValueError, RecursionError) as error:
            raise RunDirError(f"{self.state_file} is unreadable ({first_line(error)}): {expected}") from None
        if not isinstance(state, dict):
            raise RunDirError(f"{self.state_file} holds a JSON {type(state).__name__}: {expected}")
        problem = _state_problem(state)
        if problem is not None:
            raise RunDirError(f"{self.state_file}: {problem}: {expected}")
        return state

    def write_state(self, state: dict[str, Any]) -> None:
        write_atomic(self.state_file, json.dumps(state, indent=1) + "\n")

    def demo_paths(self) -> DemoPaths:
        demos = self.read_state().get("demos")
        if not demos:
            raise RunDirError(f"run directory {self.path} has no demonstrations recorded in run.json")
        return DemoPaths(demos["train"], demos.get("holdout"))


def with_demo_paths(config: Config, paths: DemoPaths) -> Config:
    """`config` naming its demo datasets by the directories `paths` found (absolute), not as the user wrote them."""
    replay = config.replay.model_copy(update={"demos": paths.train, "holdout_demos": paths.holdout})
    return config.model_copy(update={"replay": replay})


def demo_variant(config: Config) -> dict[str, Any]:
    """The env options demonstrations must be recorded with to match what the actors observe."""
    env = config.env
    return {
        "observation": env.observation,
        "image_size": env.image_size,
        "episode_length": env.episode_length,
        **env.variant,
        **config.replay.demo_variant,
    }


def ensure_demos(config: Config, run_dir: RunDir, *, workers: int = 1, say: Callable[[str], None] = print,
                 demos_dir: Path | None = None) -> DemoPaths:  # fmt: skip
    """The run's demo datasets: `replay.demos` if set, else recorded (once) into ``run_dir/demos``
    (or into `demos_dir`, where an experiment keeps the datasets its runs share)."""
    from trail.demos.record import HOLDOUT_SEED_OFFSET, record
    from trail.demos.store import dataset_dir, dataset_ids, write_dataset

    cfg = config.replay
    if cfg.demos is not None:
        train = str(dataset_dir(cfg.demos))  # raises DemoError naming a missing dataset
        holdout = str(dataset_dir(cfg.holdout_demos)) if cfg.holdout_demos else None
        return DemoPaths(train, holdout)
    variant = demo_variant(config)
    train_id, holdout_id = dataset_ids(config.env.task, variant)
    wanted = [(train_id, cfg.demo_episodes, 0)]
    if cfg.holdout_episodes:
        wanted.append((holdout_id, cfg.holdout_episodes, HOLDOUT_SEED_OFFSET))
    paths = []
    for dataset_id, count, seed in wanted:
        path = (demos_dir or run_dir.demos) / dataset_id
        if not (path / "data" / "metadata.json").is_file():
            say(f"recording {count} scripted-expert demonstrations of {config.env.task} into {path}")
            recording = record(config.env.task, count, seed=seed, workers=workers, variant=variant)
            write_dataset(
                dataset_id, recording.episodes, demos_dir or run_dir.demos, task=config.env.task, variant=variant,
                metadata={"trail_first_seed": seed, "trail_attempts": recording.attempts},
            )  # fmt: skip
        paths.append(str(path))
    return DemoPaths(paths[0], paths[1] if len(paths) > 1 else None)
