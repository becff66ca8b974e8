"""Atomic replay checkpoints: every table's frames and counters plus the sampler's priorities and RNG.

Written to a temporary sibling, fsynced and renamed, so a crash mid-save leaves the previous checkpoint;
a truncated or corrupt file is refused with a one-line error (zip CRCs are checked on load).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from trail.errors import first_line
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
    """Restore a checkpoint into a replay created with the same config and spaces (demos added first).

    Every array is checked against the replay's own (names, dtypes, shapes) before anything is changed, so a
    refused file leaves the replay as it was."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}  # reading every member checks its CRC
    except Exception as error:  # a damaged zip or .npy header fails in open-ended ways
        raise ReplayCheckpointError(f"replay checkpoint {path} is unreadable: {first_line(error)}") from None
    fmt = arrays.get("format")
    if fmt is None or fmt.shape != () or fmt.dtype.kind not in "iu" or int(fmt) != FORMAT:
        shown = "none" if fmt is None else int(fmt) if fmt.shape == () and fmt.dtype.kind in "iu" else fmt.dtype
        raise ReplayCheckpointError(f"replay checkpoint {path} has format {shown}, expected {FORMAT}")
    for name, storage in replay.tables.items():
        _check_table(path, name, storage, arrays)
    sampler_state = {k[len("sampler/") :]: v for k, v in arrays.items() if k.startswith("sampler/")}
    if sampler_state:
        before = replay.sampler.state()
        _check_sampler(path, before, sampler_state)
        try:  # the sampler first: its indices can still disagree with each other, and then it is put back
            replay.sampler.load_state(sampler_state)
        except (ValueError, IndexError, KeyError, TypeError, OverflowError) as error:
            replay.sampler.load_state(before)
            raise _refuse(path, f"its sampler state is inconsistent ({first_line(error)})") from None
    for name, storage in replay.tables.items():
        prefix = f"{name}/"
        for field, array in storage.arrays.items():
            saved = arrays[f"{prefix}data.{field}"]
            array[: len(saved)] = saved
        storage._commit_log[:] = arrays[f"{prefix}commit_log"]
        storage._control[:] = arrays[f"{prefix}control"]


def _refuse(path: Path, what: str) -> ReplayCheckpointError:
    return ReplayCheckpointError(f"replay checkpoint {path}: {what}")


def _check_table(path: Path, name: str, storage: EpisodeStorage, arrays: dict[str, np.ndarray]) -> None:
    """The saved table `name` has the storage's fields, dtypes and shapes, and counters that can be true."""
    prefix = f"{name}/"
    if f"{prefix}control" not in arrays:
        raise _refuse(path, f"it has no table {name!r}")
    control, commit_log = arrays[f"{prefix}control"], arrays.get(f"{prefix}commit_log")
    if commit_log is None or commit_log.ndim != 2 or commit_log.dtype != np.int64:
        raise _refuse(path, f"table {name!r} has no commit log of int64 (start, frames) pairs")
    if commit_log.shape != storage._commit_log.shape:
        raise _refuse(path, f"table {name!r} has capacity {len(commit_log)}, expected {storage.capacity}")
    if control.shape != storage._control.shape or control.dtype != np.int64 or (control < 0).any():
        raise _refuse(path, f"table {name!r} has counters of {control.dtype} {control.shape}: expected "
                            f"{len(storage._control)} non-negative int64")  # fmt: skip
    if (commit_log < 0).any() or (commit_log[:, 1] > storage.capacity).any():
        raise _refuse(path, f"table {name!r} has a commit log outside its capacity {storage.capacity}")
    rows = min(int(control[0]), storage.capacity)
    for field, array in storage.arrays.items():
        saved = arrays.get(f"{prefix}data.{field}")
        expected = (rows, *array.shape[1:])
        if saved is None or saved.dtype != array.dtype or saved.shape != expected:
            got = "missing" if saved is None else f"{saved.dtype} {saved.shape}"
            raise _refuse(path, f"table {name!r} field {field!r} is {got}, expected {array.dtype} {expected}")


_GROWING = (".open", ".pending_episodes", ".pending_slots", "generator")  # lengths that vary from save to save


def _check_sampler(path: Path, reference: dict[str, np.ndarray], saved: dict[str, np.ndarray]) -> None:
    """The saved sampler state has the live sampler's arrays (names, dtypes, shapes) and finite priorities."""
    if set(saved) != set(reference):
        difference = sorted(set(saved) ^ set(reference))[:3]
        raise _refuse(path, f"its sampler state does not match this replay's (differs in {difference})")
    for key, expected in reference.items():
        got = saved[key]
        same_shape = got.shape[1:] == expected.shape[1:] and (key.endswith(_GROWING) or got.shape == expected.shape)
        if got.dtype != expected.dtype or got.ndim != expected.ndim or not same_shape:
            raise _refuse(path, f"sampler {key} is {got.dtype} {got.shape}, expected {expected.dtype} {expected.shape}")
        if got.dtype.kind == "f" and not (np.isfinite(got).all() and (got >= 0).all()):
            raise _refuse(path, f"sampler {key} holds negative or non-finite priorities")
    try:
        np.random.default_rng().bit_generator.state = json.loads(bytes(saved["generator"]).decode())  # PCG64
    except (ValueError, TypeError, KeyError, RecursionError) as error:
        raise _refuse(path, f"its sampler's random generator state is unreadable ({type(error).__name__})") from None
