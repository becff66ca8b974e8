"""metrics.jsonl: one flat JSON object per line, appended by every process of a run.

Each row is one ``write`` of one line to a file opened with O_APPEND, so rows from concurrent processes
never interleave; a reader skips a torn last line (a process killed mid-write).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):  # numpy / torch scalars
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN / inf
    return value


class MetricsWriter:
    """Appends rows to a metrics.jsonl; safe to use from many processes at once."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def write(self, row: dict[str, Any]) -> None:
        line = json.dumps({key: _plain(value) for key, value in row.items()}, separators=(",", ":")) + "\n"
        os.write(self._fd, line.encode())

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> MetricsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _rows(lines: Iterator[bytes]) -> Iterator[dict[str, Any]]:
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            yield row


def read_metrics(path: str | Path, role: str | None = None) -> list[dict[str, Any]]:
    """Every whole row of a metrics.jsonl (of one `role` if given), in file order."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, "rb") as file:
        return [row for row in _rows(iter(file)) if role is None or row.get("role") == role]


class MetricsFollower:
    """Reads the rows appended to a metrics.jsonl since the last call (for live status)."""

    def __init__(self, path: str | Path):
        self.path, self._offset, self._partial = Path(path), 0, b""

    def new_rows(self) -> list[dict[str, Any]]:
        try:
            with open(self.path, "rb") as file:
                file.seek(self._offset)
                data = file.read()
        except FileNotFoundError:
            return []
        self._offset += len(data)
        data, self._partial = self._partial + data, b""
        lines = data.split(b"\n")
        self._partial = lines.pop()  # an incomplete last line waits for its end
        return list(_rows(iter(lines)))
