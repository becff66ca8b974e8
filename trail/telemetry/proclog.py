"""Per-process logs of a run: ``logs/<name>.log``, every line naming the process (``actor-1``, ``learner``)."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from pathlib import Path


class _Prefixed(logging.Formatter):
    """Prefixes every line of a record, tracebacks included, so a grep for one process finds all of it."""

    def __init__(self, name: str):
        super().__init__("%(asctime)s %(levelname)s %(message)s")
        self.process_name = name

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return "\n".join(f"{self.process_name} {line}" for line in text.splitlines())


def setup_process_logging(log_dir: str | Path, name: str, *, capture_stderr: bool = True) -> logging.Logger:
    """Send this process's `trail` log records to ``log_dir/<name>.log``; with `capture_stderr`, raw
    stderr (C libraries, a crash's last words) goes to the same file."""
    path = Path(log_dir) / f"{name}.log"
    path.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(path)
    handler.setFormatter(_Prefixed(name))
    logger = logging.getLogger("trail")
    logger.handlers[:] = [handler]
    logger.setLevel(logging.INFO)
    logger.propagate = False
    if capture_stderr:
        sys.stderr.flush()
        descriptor = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.dup2(descriptor, 2)
        os.close(descriptor)
    return logger


def failure_file(log_dir: str | Path, name: str) -> Path:
    """Where role `name` leaves the one line on why it failed (``logs/<name>.failure``)."""
    return Path(log_dir) / f"{name}.failure"


def record_failure(log_dir: str | Path, name: str, error: BaseException) -> None:
    """Leave one line on `error` beside the role's log, for its launcher's stderr; never raises (a full disk
    may be why the role failed: the launcher then names the log alone)."""
    text = str(error).strip().splitlines()
    line = f"{type(error).__name__}: {text[0]}" if text else type(error).__name__
    with contextlib.suppress(OSError):
        failure_file(log_dir, name).write_text(line[:500] + "\n")


def last_failure(log_dir: str | Path, name: str) -> str | None:
    """The line `record_failure` left for role `name` (None if it left none)."""
    try:
        return failure_file(log_dir, name).read_text().strip() or None
    except OSError:
        return None


def clear_failure(log_dir: str | Path, name: str) -> None:
    """Forget a previous start's failure line, so a restarted role reports only its own."""
    failure_file(log_dir, name).unlink(missing_ok=True)
