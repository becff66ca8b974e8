"""Media of a run (episode frames with D(s), constraining-set strips): arrays saved under DIR/media/.

A role saves the arrays with `save_media` and writes a metrics row naming the file (key `media`); the run
recorder (trail.telemetry.recording) loads it from there. Files are written atomically, so a reader never sees half.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

MEDIA_DIR = "media"
# frames [K, H, W, 3] at frame_index [K] of the episode, scores [T+1], rewards [T], optionally saliency [K, S, S],
# and, while a tracker is chosen (tracking.videos), video [T+1, H, W, 3] at fps []
EVAL_EPISODE = "eval_episode"
CONSTRAINT_SETS = "constraint_sets"  # expert_frames / agent_frames [n, H, W, 3], expert_scores / agent_scores [n]
KINDS = (EVAL_EPISODE, CONSTRAINT_SETS)


def spaced_indices(count: int, limit: int) -> np.ndarray:
    """Indices of at most `limit` of `count` items, evenly spaced and including both ends."""
    if count <= limit:
        return np.arange(count)
    return np.linspace(0, count - 1, num=limit).round().astype(np.int64)


def save_media(run_dir: str | Path, name: str, arrays: dict[str, np.ndarray]) -> str:
    """Save `arrays` as DIR/media/<name>.npz (temp + fsync + rename); returns the path relative to DIR."""
    directory = Path(run_dir) / MEDIA_DIR
    directory.mkdir(exist_ok=True)
    relative = f"{MEDIA_DIR}/{name}.npz"
    descriptor, temp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=".tmp")
    try:
        os.fchmod(descriptor, 0o644)  # mkstemp makes it private; the run's other files are world-readable
        with os.fdopen(descriptor, "wb") as file:
            np.savez_compressed(file, **arrays)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temp, Path(run_dir) / relative)
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise
    return relative


def load_media(run_dir: str | Path, relative: str) -> dict[str, np.ndarray]:
    """The arrays of a media file named by a metrics row; OSError / ValueError for a missing or corrupt one."""
    with np.load(Path(run_dir) / relative, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}
