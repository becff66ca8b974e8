"""metrics.jsonl: one flat JSON object per line, appended by every process of a run.

A row's values are numbers, booleans and null (a NaN or infinity is written as null); text only under ``role``
(who wrote it) and ``media`` (the media file it names), a list of numbers only under ``stop_steps``. A reader
skips any other row.

Each row is one ``write`` of one line to a file opened with O_APPEND, under an flock, so rows from
concurrent processes never interleave; a reader skips a torn last line (a process killed mid-write), and
the next writer ends that line before its first row. A resume moves the rows of the work it redoes (written
after its checkpoint was saved) to ``metrics.superseded.jsonl`` (`rewind`), so no step is counted twice.
"""

from __future__ import annotations

import contextlib
import fcntl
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
        self._fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        with self._locked():
            size = os.fstat(self._fd).st_size
            if size and os.pread(self._fd, 1, size - 1) != b"\n":  # a torn last row: end it, or it takes ours
                os.write(self._fd, b"\n")

    def write(self, row: dict[str, Any]) -> None:
        line = json.dumps({key: _plain(value) for key, value in row.items()}, separators=(",", ":")) + "\n"
        with self._locked():
            os.write(self._fd, line.encode())

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> MetricsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_TEXT_KEYS = ("role", "media")  # the only text a row holds: who wrote it, and the media file it names
_LIST_KEYS = ("stop_steps",)  # the only list: the steps an actor's AES stopped episodes at since its last row


def _number(value: Any) -> bool:
    """What `_plain` can leave: a finite float or an int a float holds (JSON's integers have no bound)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return abs(value) < 2**63 if isinstance(value, int) else math.isfinite(value)


def _value_ok(key: str, value: Any) -> bool:
    if key in _LIST_KEYS:
        return value is None or (isinstance(value, list) and all(_number(v) for v in value))
    if isinstance(value, str):
        return key in _TEXT_KEYS
    return value is None or isinstance(value, bool) or _number(value)


def _rows(lines: Iterator[bytes]) -> Iterator[dict[str, Any]]:
    """The rows a writer of this module could have written: a torn line, or one of another shape, is skipped,
    so what reads the rows meets numbers where it expects numbers."""
    for line in lines:
        try:
            row = json.loads(line)
        except (ValueError, RecursionError):
            continue
        if isinstance(row, dict) and all(_value_ok(k, v) for k, v in row.items()):
            yield row


def read_metrics(path: str | Path, role: str | None = None) -> list[dict[str, Any]]:
    """Every whole row of a metrics.jsonl (of one `role` if given), in file order."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, "rb") as file:
        return [row for row in _rows(iter(file)) if role is None or row.get("role") == role]


def superseded_file(path: str | Path) -> Path:
    """Where `rewind` keeps the rows it takes out of `path`."""
    path = Path(path)
    return path.with_name(f"{path.stem}.superseded{path.suffix}")


def rewind(path: str | Path, since: float) -> int:
    """Move every row written after `since` (a time.time(); rows without one, and torn lines, go too) from
    `path` to `superseded_file(path)`; returns how many moved. Call only while no process writes `path`."""
    path = Path(path)
    if not path.is_file():
        return 0
    kept, moved = [], []
    with open(path, "rb") as file:
        for line in file:
            try:
                row = json.loads(line)
                keep = isinstance(row, dict) and isinstance(row.get("time"), int | float) and row["time"] <= since
            except ValueError:
                keep = False
            (kept if keep else moved).append(line if line.endswith(b"\n") else line + b"\n")
    if not moved:
        return 0
    with open(superseded_file(path), "ab") as file:
        file.writelines(moved)
        file.flush()
        os.fsync(file.fileno())
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(temporary, "wb") as file:
            file.writelines(kept)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return len(moved)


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
