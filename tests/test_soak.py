"""The soak's 5-minute version (slow): a default pixel jaco/lift run with 2 actors holds its private memory, fds,
threads and /dev/shm segments flat after a 2-minute warm-up, and leaves nothing in /dev/shm."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_five_minutes_of_the_default_job_hold_memory_fds_threads_and_segments_flat(tmp_path):
    figures = tmp_path / "soak.json"
    soak = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "soak.py"), "--minutes", "5", "--warmup", "2", "--interval", "15",
         "--json", str(figures), "--run-dir", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    summary = json.loads(figures.read_text())["summary"]
    assert summary["exit_code"] == 0 and summary["shm_left_after"] == [], soak.stdout + soak.stderr
    assert {"launcher", "learner", "actor-0", "actor-1", "evaluator"} <= set(summary["roles"])
    assert all(summary["goals"].values()), soak.stdout
    assert soak.returncode == 0, soak.stdout + soak.stderr
