"""Run checkpoints: the learner's state (torch, loadable with ``weights_only=True``) and the replay.

Each checkpoint is a directory ``checkpoints/step-<learner step>/`` holding ``learner.pt`` and, when the
replay is saved with it, ``replay.npz``. It is written under a temporary name, fsynced and renamed, so a
crash mid-save leaves the previous checkpoints; only the newest ``keep`` are kept.
"""

from __future__ import annotations

import os
import pickle
import shutil
import zipfile
from pathlib import Path
from typing import Any

import torch

FORMAT = 1
LEARNER_FILE, REPLAY_FILE = "learner.pt", "replay.npz"
_PREFIX = "step-"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, truncated or not plain tensors and data; the message is one line."""


def checkpoint_step(path: str | Path) -> int:
    """The learner step a checkpoint directory (``step-<n>``) was written at."""
    return int(Path(path).name[len(_PREFIX) :])


def list_checkpoints(directory: str | Path) -> list[Path]:
    """Complete checkpoints under `directory` (a run's ``checkpoints/``), oldest first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    # A `step-abc/` is not one of ours: only `step-<digits>` names count.
    ours = (p for p in directory.iterdir() if p.name.startswith(_PREFIX) and p.name[len(_PREFIX) :].isdigit())
    found = [p for p in ours if (p / LEARNER_FILE).is_file()]
    return sorted(found, key=checkpoint_step)


def latest_checkpoint(directory: str | Path) -> Path | None:
    found = list_checkpoints(directory)
    return found[-1] if found else None


def _fsync_dir(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def save_checkpoint(directory: str | Path, state: dict[str, Any], replay: Any = None, keep: int = 3) -> Path:
    """Write `state` (with ``state["learner"]["steps"]``) and optionally the replay; prune to the last `keep`."""
    from trail.replay.checkpoint import save_replay

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    final = directory / f"{_PREFIX}{int(state['learner']['steps']):09d}"
    staging = directory / f".{final.name}.tmp-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        with open(staging / LEARNER_FILE, "wb") as file:
            torch.save({"format": FORMAT, **state}, file)
            file.flush()
            os.fsync(file.fileno())
        if replay is not None:
            save_replay(replay, staging / REPLAY_FILE)
        _fsync_dir(staging)
        if final.exists():  # a final checkpoint at the step of a periodic one replaces it
            retired = directory / f".{final.name}.old-{os.getpid()}"
            final.rename(retired)
            staging.rename(final)
            shutil.rmtree(retired, ignore_errors=True)
        else:
            staging.rename(final)
        _fsync_dir(directory)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    for old in list_checkpoints(directory)[:-keep] if keep > 0 else []:
        shutil.rmtree(old, ignore_errors=True)
    return final


def resolve_checkpoint(path: str | Path) -> Path:
    """The ``learner.pt`` of a checkpoint given as that file, its directory, or a run's checkpoints/ or run dir."""
    path = Path(path)
    if path.is_file():
        return path
    if (path / LEARNER_FILE).is_file():
        return path / LEARNER_FILE
    for candidate in (path, path / "checkpoints"):
        latest = latest_checkpoint(candidate)
        if latest is not None:
            return latest / LEARNER_FILE
    raise CheckpointError(f"no checkpoint at {path}: expected a checkpoint directory holding {LEARNER_FILE}")


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """The state saved by `save_checkpoint`, on the CPU, loaded with ``weights_only=True``."""
    file = resolve_checkpoint(path)
    try:
        state = torch.load(file, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as error:
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
        if isinstance(error, pickle.UnpicklingError):  # torch's text advises weights_only=False: never take it
            reason = "it holds something other than tensors and plain data (or is not a torch file at all)"
        raise CheckpointError(f"checkpoint {file} cannot be loaded: {reason}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT or "learner" not in state:
        raise CheckpointError(f"checkpoint {file} is not a trail checkpoint of format {FORMAT}")
    return state
