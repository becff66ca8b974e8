"""Per-process logs of a run: ``logs/<name>.log``, every line naming the process (``actor-1``, ``learner``)."""

from __future__ import annotations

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
