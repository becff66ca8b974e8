"""What a tracker is sent of a metrics.jsonl row: its series, the series' own step, and its scalars.

A series is one writer's stream of rows: the learner, the evaluator, or one actor (``actor-<id>``). Each has its
own x-axis: the learner step for the learner and the evaluator, that actor's environment steps for an actor.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

STEP_KEYS = {"learner": "learner_step", "evaluator": "learner_step", "actor": "actor_steps"}
_NOT_SCALARS = {"time", "actor_id"}  # when a row was written and which actor wrote it: labels, not metrics


@dataclasses.dataclass(frozen=True)
class Point:
    """One row as a tracker takes it: `values` under their metrics.jsonl names, at `step` of `series`."""

    series: str  # learner, evaluator, actor-<id>, or another role's name
    role: str
    step_key: str
    step: int
    time: float  # the row's time.time()
    values: dict[str, float]
    media: str | None = None  # the media file the row names (relative to the run dir), if any


def series_of(row: dict[str, Any]) -> str | None:
    """The series a row belongs to (None: a row without a role)."""
    role = row.get("role")
    if not isinstance(role, str):
        return None
    return f"actor-{int(row['actor_id'])}" if role == "actor" and _number(row.get("actor_id")) else role


def point_of(row: dict[str, Any]) -> Point | None:
    """The point of a metrics.jsonl row, or None for a row with no role, time or step to put it at."""
    series, role = series_of(row), row.get("role")
    if series is None or not isinstance(role, str) or not _number(row.get("time")):
        return None
    step_key = STEP_KEYS.get(role) or next((k for k in ("learner_step", "actor_steps") if _number(row.get(k))), None)
    if step_key is None or not _number(row.get(step_key)):
        return None
    labels = _NOT_SCALARS | {step_key}
    values = {key: float(value) for key, value in row.items() if isinstance(value, int | float) and key not in labels}
    media = row.get("media") if isinstance(row.get("media"), str) else None
    return Point(series, role, step_key, int(row[step_key]), float(row["time"]), values, media)


def flat_config(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as dotted keys (``learner.batch_size``) to scalar values; lists and empty dicts as text,
    for trackers whose hyperparameters are flat."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flat_config(value, f"{name}."))
        elif value is None or isinstance(value, bool | int | float | str):
            out[name] = value
        else:
            out[name] = str(value)
    return out


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def run_name(run_dir: str | Path) -> str:
    """A tracker run's name: the run directory relative to the working directory when it is under it
    (``runs/diagnostic/jaco/reach/gail/seed0``), else its absolute path, so the cells of a matrix differ."""
    path = Path(run_dir).absolute()
    relative = os.path.relpath(path)
    return path.as_posix() if relative.startswith("..") else Path(relative).as_posix()
