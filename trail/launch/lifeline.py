"""A role process ends with its launcher: no actor, learner or evaluator outlives a killed `trail-launch`;
and an actor shows its launcher it is alive (`Heartbeat`), so a stalled one is seen and restarted.

Under Linux the kernel sends SIGTERM when the parent dies (``PR_SET_PDEATHSIG``); everywhere, a daemon
thread also watches the parent pid, for platforms without it and for a parent that died before the call.
SIGTERM's default action ends a role at once; the launcher's own cleanup (and Python's resource tracker,
once the last role is gone) then removes the run's shared memory.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading
import time
from pathlib import Path

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
POLL_SECONDS = 0.5


def _set_parent_death_signal(signum: int) -> bool:
    """Ask the kernel to send `signum` to this process when its parent dies; False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, signum, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def follow_parent() -> None:
    """End this process with SIGTERM once its multiprocessing parent is gone (nothing to follow otherwise)."""
    parent = multiprocessing.parent_process()
    if parent is None or parent.pid is None:
        return
    parent_pid = parent.pid
    _set_parent_death_signal(signal.SIGTERM)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(POLL_SECONDS)
        os.kill(os.getpid(), signal.SIGTERM)

    if os.getppid() != parent_pid:  # died before the kernel was asked
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, name="trail-follow-parent", daemon=True).start()


def become_role() -> None:
    """Set up a process the launcher started: Ctrl-C is the launcher's (it sets `stop`), its death is ours."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    follow_parent()


class Heartbeat:
    """A role's sign of life: the mtime of a file it touches at most every `period` seconds, from every loop
    it turns (stepping, or waiting as the rate limiter tells it); a stopped or hung process stops touching it."""

    def __init__(self, path: str | Path, period: float = 1.0):
        self.path, self.period = Path(path), period
        self._last = -float("inf")
        self.beat()

    def beat(self) -> None:
        now = time.monotonic()
        if now - self._last >= self.period:
            self._last = now
            self.path.touch()


def alive_file(log_dir: str | Path, name: str) -> Path:
    """The file whose mtime is role `name`'s heartbeat (``logs/<name>.alive``: actor-3, evaluator)."""
    return Path(log_dir) / f"{name}.alive"


def silent_for(path: str | Path, started: float) -> float:
    """Seconds since the last beat of the heartbeat at `path`, or since `started` (a time.time() of the role's
    start) if it has not beaten since."""
    try:
        last = max(Path(path).stat().st_mtime, started)
    except FileNotFoundError:
        last = started
    return max(0.0, time.time() - last)


def beaten_since(path: str | Path, started: float) -> bool:
    """Whether the heartbeat at `path` has beaten since `started` (a time.time()): the role is past its start."""
    try:
        return Path(path).stat().st_mtime >= started
    except FileNotFoundError:
        return False
