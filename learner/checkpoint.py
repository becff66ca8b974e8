"""Run checkpoints: the learner's state (torch, loadable with ``weights_only=True``) and the replay.

Each checkpoint is a directory ``checkpoints/step-<learner step>/`` holding ``learner.pt``, when the replay
is saved with it ``replay.npz``, and ``manifest.json`` (written last: each file's size and SHA-256, and when
the save began). It is written under a temporary name, fsynced and renamed, so a crash mid-save leaves the
previous checkpoints and a ``.step-*.tmp-<pid>`` that `sweep_stale` removes; only the newest ``keep`` are kept, and
one pruned is first renamed ``.step-*.old-<pid>``, so a crash mid-prune never leaves a half-deleted ``step-<n>``.
A resume takes `newest_good_checkpoint`: the newest whose files still match their manifest.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import pickle
import re
import shutil
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from trail.errors import first_line

FORMAT = 1
LEARNER_FILE, REPLAY_FILE, MANIFEST_FILE = "learner.pt", "replay.npz", "manifest.json"
_PREFIX = "step-"
_STALE = re.compile(r"\.step-\d+\.(?:tmp|old)-(\d+)")  # a writer's staging or retired directory, by its pid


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


def checkpoint_time(path: str | Path) -> float:
    """When the save of a checkpoint began (its manifest's ``time``; a checkpoint without one: its file's mtime)."""
    path = Path(path)
    try:
        return float(_read_manifest(path)["time"])
    except (CheckpointError, OSError, ValueError, KeyError, TypeError):
        return (path / LEARNER_FILE).stat().st_mtime


def _digest(path: Path) -> str:
    with open(path, "rb") as file:
        return hashlib.file_digest(file, "sha256").hexdigest()


def _read_manifest(path: Path) -> dict[str, Any]:
    """A checkpoint directory's manifest.json, checked to have the shape `_write_manifest` gives it."""
    file = path / MANIFEST_FILE
    expected = 'expected {"files": {NAME: {"bytes": N, "sha256": HEX}}, "time": T}'
    try:
        manifest = json.loads(file.read_bytes())
    except (OSError, ValueError, RecursionError) as error:
        raise CheckpointError(f"{file} is unreadable ({first_line(error)}): {expected}") from None
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict) or not all(
        isinstance(name, str) and "/" not in name and name not in ("", ".", "..")
        and isinstance(entry, dict) and type(entry.get("bytes")) is int and isinstance(entry.get("sha256"), str)
        for name, entry in files.items()
    ):  # fmt: skip
        raise CheckpointError(f"{file} is not a checkpoint manifest: {expected}")
    return manifest


def verify_checkpoint(path: str | Path) -> str | None:
    """Why the checkpoint directory `path` cannot be resumed from (one line), or None when every file matches
    its manifest. One without a manifest (written before there were any) must at least load."""
    path = Path(path)
    if not (path / MANIFEST_FILE).exists():
        try:
            load_checkpoint(path)
        except CheckpointError as error:
            return str(error)
        return None
    try:
        files = _read_manifest(path)["files"]
    except CheckpointError as error:
        return str(error)
    for name, expected in files.items():
        file = path / name
        if not file.is_file():
            return f"{file} is missing"
        if file.stat().st_size != expected["bytes"]:
            return f"{file} has {file.stat().st_size} bytes, its manifest says {expected['bytes']}"
        if _digest(file) != expected["sha256"]:
            return f"{file} does not match its manifest's SHA-256"
    return None


def newest_good_checkpoint(directory: str | Path, say: Callable[[str], None] | None = None) -> Path | None:
    """The newest checkpoint that verifies (None: none does); each newer one passed over is reported to `say`."""
    for path in reversed(list_checkpoints(directory)):
        problem = verify_checkpoint(path)
        if problem is None:
            return path
        if say is not None:
            say(f"checkpoint {path.name} is damaged ({problem}); trying the one before it")
    return None


def sweep_stale(directory: str | Path) -> list[Path]:
    """Remove the staging and retired directories that killed writers left (their pid gone); returns them."""
    directory = Path(directory)
    swept = []
    for entry in directory.iterdir() if directory.is_dir() else ():
        match = _STALE.fullmatch(entry.name)
        if match is None or (int(match.group(1)) != os.getpid() and _alive(int(match.group(1)))):
            continue
        shutil.rmtree(entry, ignore_errors=True)
        swept.append(entry)
    return swept


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _fsync_dir(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def checkpoint_path(directory: str | Path, step: int) -> Path:
    """Where the checkpoint of learner step `step` lives under a run's ``checkpoints/``."""
    return Path(directory) / f"{_PREFIX}{int(step):09d}"


def _write_manifest(staging: Path, started: float) -> None:
    files = {p.name: {"bytes": p.stat().st_size, "sha256": _digest(p)} for p in sorted(staging.iterdir())}
    with open(staging / MANIFEST_FILE, "w") as file:
        json.dump({"format": FORMAT, "time": started, "files": files}, file, indent=1)
        file.flush()
        os.fsync(file.fileno())


def save_checkpoint(directory: str | Path, state: dict[str, Any], replay: Any = None, keep: int = 3) -> Path:
    """Write `state` (with ``state["learner"]["steps"]``) and optionally the replay; prune to the last `keep`.

    A failed write (a full disk) leaves no partial directory and raises `CheckpointError` in one line."""
    directory = Path(directory)
    final = checkpoint_path(directory, state["learner"]["steps"])
    try:
        return _save(directory, final, state, replay, keep)
    except (OSError, RuntimeError) as error:  # torch's zip writer reports a full disk as a RuntimeError
        newest = latest_checkpoint(directory)
        full = (isinstance(error, OSError) and error.errno == errno.ENOSPC) or _no_room(directory, newest)
        if not full and not isinstance(error, OSError):
            raise
        cause = "no space left on the device" if full else (error.strerror or str(error))
        kept = f"the newest kept is {newest.name}" if newest else "no checkpoint is kept"
        raise CheckpointError(f"cannot write checkpoint {final}: {cause}; {kept}") from None


def _no_room(directory: Path, newest: Path | None) -> bool:
    """Whether the disk under `directory` lacks the room for another checkpoint the size of `newest` (64 MiB
    at least)."""
    size = sum(p.stat().st_size for p in newest.iterdir()) if newest is not None else 0
    existing = next(p for p in (directory, *directory.parents) if p.exists())
    return shutil.disk_usage(existing).free < max(size, 64 << 20)


def _save(directory: Path, final: Path, state: dict[str, Any], replay: Any, keep: int) -> Path:
    from trail.replay.checkpoint import save_replay

    started = time.time()
    directory.mkdir(parents=True, exist_ok=True)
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
        _write_manifest(staging, started)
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
        _remove(old)
    return final


def _remove(checkpoint: Path) -> None:
    """Delete a checkpoint directory so that a kill at any point leaves it whole or out of the listing: rmtree
    deletes file by file, and a kill midway would leave a ``step-<n>`` holding learner.pt but not its replay."""
    retired = checkpoint.with_name(f".{checkpoint.name}.old-{os.getpid()}")
    shutil.rmtree(retired, ignore_errors=True)  # rename cannot replace a directory that is not empty
    checkpoint.rename(retired)  # atomic; `sweep_stale` finishes the removal if this process dies before rmtree does
    shutil.rmtree(retired, ignore_errors=True)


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


def choose_checkpoint(checkpoints: str | Path, given: str | None) -> Path:
    """The ``learner.pt`` a command's ``--checkpoint`` names: the learner step of a checkpoint kept under
    `checkpoints` (a run's checkpoints/), a checkpoint given as for `resolve_checkpoint`, or (None) the newest."""
    if given is None or not given.isdigit():
        return resolve_checkpoint(given if given is not None else checkpoints)
    kept = {checkpoint_step(path): path for path in list_checkpoints(checkpoints)}
    if int(given) not in kept:
        steps = ", ".join(map(str, sorted(kept))) or "none"
        raise CheckpointError(f"--checkpoint {given}: no checkpoint at that learner step (kept: {steps})")
    return kept[int(given)] / LEARNER_FILE


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """The state saved by `save_checkpoint`, on the CPU, loaded with ``weights_only=True``."""
    file = resolve_checkpoint(path)
    try:
        if not zipfile.is_zipfile(file):  # torch.save writes zip; the legacy pickle format is never ours
            raise CheckpointError(
                f"checkpoint {file} cannot be loaded: it is not a torch zip file (what torch.save writes)"
            )
        state = torch.load(file, map_location="cpu", weights_only=True)
    except CheckpointError:
        raise
    except pickle.UnpicklingError:  # torch's text advises weights_only=False: never take it
        reason = "it holds something other than tensors and plain data"
        raise CheckpointError(f"checkpoint {file} cannot be loaded: {reason}") from None
    except Exception as error:  # a damaged zip or pickle fails in open-ended ways (IndexError, struct.error, ...)
        raise CheckpointError(f"checkpoint {file} cannot be loaded: {first_line(error)}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT or not isinstance(state.get("learner"), dict):
        raise CheckpointError(f"checkpoint {file} is not a trail checkpoint of format {FORMAT}")
    return state


def load_learner_state(path: str | Path) -> dict[str, Any]:
    """The learner's state in a checkpoint (`load_checkpoint`), checked to have the shape `Learner.state_dict`
    gives it, so what reads it meets only tensors and numbers where it expects them."""
    learner = load_checkpoint(path)["learner"]
    problem = _learner_problem(learner)
    if problem is not None:
        raise CheckpointError(f"checkpoint {resolve_checkpoint(path)} is not a trail learner's: {problem}")
    return learner


def _tensors(value: Any) -> bool:
    return isinstance(value, dict) and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in value.items())


def _learner_problem(learner: dict[str, Any]) -> str | None:
    """What in a checkpoint's learner state does not have the shape `Learner.state_dict` gives it, if anything."""
    for key in ("steps", "param_version"):
        value = learner.get(key)
        if type(value) is not int or value < 0:
            shown = value if type(value) is int else f"a {type(value).__name__}"
            return f"its learner {key} is {shown}, expected an integer >= 0"
    if not isinstance(learner.get("method"), str | None):
        return f"its learner method is a {type(learner['method']).__name__}, expected a name"
    for key in ("networks", "target"):
        if not _tensors(learner.get(key)):
            return f"its learner {key} is not a dict of named tensors"
    if learner.get("discriminator") is not None and not _tensors(learner["discriminator"]):
        return "its discriminator is not a dict of named tensors"
    if not isinstance(learner.get("optimizers", {}), dict):
        return "its optimizer states are not a dict"
    return None


def load_into(module: torch.nn.Module, state: dict[str, torch.Tensor], file: str | Path) -> None:
    """`module.load_state_dict(state)`, or a CheckpointError naming the first tensor that does not fit the module
    (missing, unexpected, or of another shape): torch's own first line names only the module."""
    try:
        module.load_state_dict(state)
    except RuntimeError as error:
        details = [line.strip() for line in str(error).splitlines()[1:] if line.strip()]
        reason = details[0][:200] if details else first_line(error)
        raise CheckpointError(f"checkpoint {file} does not fit the run's config: {reason}") from None
