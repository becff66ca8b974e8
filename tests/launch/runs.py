"""Helpers of the end-to-end launcher tests: start a `trail-launch` run, wait on it, watch /dev/shm and sockets.

A module of its own, with no skip in it, so every backend's tests share it whatever extras are installed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil

from trail.telemetry.metrics import read_metrics

ROOT = Path(__file__).resolve().parents[2]
CI = str(ROOT / "configs" / "ci.yaml")


def launch(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "trail.cli.launch", *args],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def wait_for(condition, process: subprocess.Popen, what: str, timeout: float = 600.0) -> None:
    """Progress-bounded wait: fails if the run exits first, or after a generous `timeout`."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, f"the run exited (code {process.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout:.0f} s"
        time.sleep(0.2)


def check_replaced_actor(run: Path, killed: int) -> tuple[list[dict[str, Any]], ...]:
    """What every backend's replacement test checks once actor-0 (pid `killed`) was replaced: the four roles in
    processes.json with a new actor-0, env steps from both actors in metrics.jsonl. (rows, actor rows, learner rows)."""
    pids = json.loads((run / "processes.json").read_text())
    assert set(pids) == {"learner", "actor-0", "actor-1", "evaluator"} and pids["actor-0"] != killed
    rows = read_metrics(run / "metrics.jsonl")
    actors = [r for r in rows if r["role"] == "actor"]
    assert {r["actor_id"] for r in actors if r["actor_steps"] > 0} == {0, 1}
    return rows, actors, [r for r in rows if r["role"] == "learner"]


def shm_entries() -> set[str]:
    return set(os.listdir("/dev/shm"))


def left_in_shm(before: set[str], grace: float = 120.0) -> set[str]:
    """Entries the run added to /dev/shm; after a hard exit the resource tracker unlinks semaphores shortly."""
    deadline = time.monotonic() + grace
    while shm_entries() - before and time.monotonic() < deadline:
        time.sleep(0.2)
    return shm_entries() - before


LOOPBACK = {"127.0.0.1", "::1", "::ffff:127.0.0.1"}


def listening(root: int) -> set[tuple[str, int, str]]:
    """(address, port, process name) of every listening socket of `root` and its descendants."""
    try:
        tree = {root} | {p.pid for p in psutil.Process(root).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()
    found = set()
    for connection in psutil.net_connections(kind="inet"):
        if connection.status == psutil.CONN_LISTEN and connection.pid in tree:
            try:
                name = psutil.Process(connection.pid).name()
            except psutil.NoSuchProcess:
                continue
            found.add((connection.laddr.ip, connection.laddr.port, name))
    return found
