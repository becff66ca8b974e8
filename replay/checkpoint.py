"""Atomic replay checkpoints: every table's frames and counters plus the sampler's priorities and RNG.

Written to a temporary sibling, fsynced and renamed, so a crash mid-save leaves the previous checkpoint;
a truncated or corrupt file is refused with a one-line error (zip CRCs are checked on load).
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from trail.replay.client import LocalReplay
from trail.replay.storage import EpisodeStorage

FORMAT = 1


class ReplayCheckpointError(RuntimeError):
    """A replay checkpoint that cannot be read or does not match the replay; the message is one line."""


def _table_state(storage: EpisodeStorage) -> dict[str, np.ndarray]:
    # Counters and commit log first, together: the snapshot then names only chunks committed by now, whose
    # frames are complete while writers go on (until the ring wraps onto them).
    with storage._lock:
        control, commit_log = storage._control.copy(), storage._commit_log.copy()
    rows = min(int(control[0]), storage.capacity)
    state = {f"data.{name}": array[:rows] for name, array in storage.arrays.items()}
    state["control"], state["commit_log"] = control, commit_log
    return state


def save_replay(replay: LocalReplay, path: str | Path) -> Path:
    """Write the replay's contents and sampler state to `path` atomically; returns the path."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {"format": np.array(FORMAT)}
    for name, storage in replay.tables.items():
        arrays.update({f"{name}/{k}": v for k, v in _table_state(storage).items()})
    if replay._sampler is not None:
        arrays.update({f"sampler/{k}": v for k, v in replay._sampler.state().items()})
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(temporary, "wb") as file:
            np.savez(file, **arrays)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)
    return path


def load_replay(replay: LocalReplay, path: str | Path) -> None:
    """Restore a checkpoint into a replay created with the same config and spaces (demos added first)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}  # reading every member checks its CRC
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ReplayCheckpointError(f"replay checkpoint {path} is unreadable: {reason}") from error
    if int(arrays.get("format", -1)) != FORMAT:
        raise ReplayCheckpointError(f"replay checkpoint {path} has format {arrays.get('format')}, expected {FORMAT}")
    for name, storage in replay.tables.items():
        prefix = f"{name}/"
        if f"{prefix}control" not in arrays:
            raise ReplayCheckpointError(f"replay checkpoint {path} has no table {name!r}")
        if arrays[f"{prefix}commit_log"].shape != storage._commit_log.shape:
            raise ReplayCheckpointError(
                f"replay checkpoint {path}: table {name!r} has capacity {len(arrays[f'{prefix}commit_log'])}, "
                f"expected {storage.capacity}"
            )
        for field, array in storage.arrays.items():
            saved = arrays[f"{prefix}data.{field}"]
            array[: len(saved)] = saved
        storage._commit_log[:] = arrays[f"{prefix}commit_log"]
        storage._control[:] = arrays[f"{prefix}control"]
    sampler_state = {k[len("sampler/") :]: v for k, v in arrays.items() if k.startswith("sampler/")}
    if sampler_state:
        replay.sampler.load_state(sampler_state)
