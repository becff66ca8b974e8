"""`trail-launch` as a newcomer runs it: from some working directory, with relative paths, and with no arguments."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from trail.demos.loading import load_episodes
from trail.demos.store import dataset_ids
from trail.learner.checkpoint import checkpoint_step, list_checkpoints
from trail.telemetry.metrics import read_metrics

ROOT = Path(__file__).resolve().parents[2]
CI = str(ROOT / "configs" / "ci.yaml")
DEMO_VARIANT = {"image_size": 32}  # configs/ci.yaml's observation: its demos must be recorded the same way


def _run(*command: str, cwd: Path, timeout: float, compile_: bool = False) -> subprocess.CompletedProcess:
    """`compile_`: let the run torch.compile its learner (tests/conftest.py turns it off for the suite)."""
    env = os.environ.copy()
    if compile_:
        env.pop("TORCH_COMPILE_DISABLE", None)
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def _learner_steps(run: Path) -> int:
    return max((row["learner_step"] for row in read_metrics(run / "metrics.jsonl") if row["role"] == "learner"),
               default=0)  # fmt: skip


@pytest.mark.slow  # in .ci/run's slow step: the fast suite stays under 10 min on 2 cores
def test_relative_out_run_dir_and_demos_work_from_any_working_directory(tmp_path: Path) -> None:
    cwd = tmp_path / "work"
    cwd.mkdir()
    recorded = _run(sys.executable, "-m", "trail.cli.demos", "--task", "jaco/lift", "--episodes", "3", "--holdout",
                    "2", "--set", "image_size=32", "--out", "demos", cwd=cwd, timeout=240)  # fmt: skip
    assert recorded.returncode == 0, recorded.stderr[-2000:]
    train_id, holdout_id = dataset_ids("jaco/lift", DEMO_VARIANT)
    assert len(load_episodes(cwd / "demos" / train_id)) == 3
    assert not list((cwd / "demos").rglob(".*.tmp-*"))  # staging renamed into place, nothing joined twice

    launched = _run(
        sys.executable, "-m", "trail.cli.launch", "--config", CI, "--run-dir", "runs/relative",
        "--set", f"replay.demos=demos/{train_id}", "--set", f"replay.holdout_demos=demos/{holdout_id}",
        "--set", "launch.max_learner_steps=10", "--set", "launch.checkpoint_period=10",
        cwd=cwd, timeout=300,
    )  # fmt: skip
    assert launched.returncode == 0, launched.stdout[-2000:] + launched.stderr[-2000:]
    run = cwd / "runs" / "relative"
    assert _learner_steps(run) == 10 and [checkpoint_step(p) for p in list_checkpoints(run / "checkpoints")] == [10]
    # What the run keeps names the datasets by absolute directory, so a resume from elsewhere finds them.
    state = json.loads((run / "run.json").read_text())
    assert state["demos"] == {"train": str(cwd / "demos" / train_id), "holdout": str(cwd / "demos" / holdout_id)}
    config = (run / "config.yaml").read_text()
    assert f"  demos: {cwd / 'demos' / train_id}\n" in config
    assert f"  holdout_demos: {cwd / 'demos' / holdout_id}\n" in config


@pytest.mark.slow
def test_plain_trail_launch_records_its_demos_and_trains(tmp_path: Path) -> None:
    """The README's main command exactly: the paper's TRAIL on jaco/lift from pixels, its learner compiled as by
    default; stopped by Ctrl-C once its learner has written a row (the 10-minute wall limit, on a slow machine,
    could end it first only after 10 minutes of training)."""
    env = {k: v for k, v in os.environ.items() if k != "TORCH_COMPILE_DISABLE"}
    process = subprocess.Popen([sys.executable, "-m", "trail.cli.launch"], cwd=tmp_path, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 3600  # a hang guard: the demos alone take minutes on 2 cores
        runs = tmp_path / "runs"
        while not (runs.is_dir() and any(_learner_steps(run) >= 1 for run in runs.iterdir())):
            assert process.poll() is None, process.communicate()[0][-2000:]
            assert time.monotonic() < deadline, "no learner row within an hour"
            time.sleep(1.0)
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=600)
    finally:
        process.kill()
    assert process.returncode == 0, output[-2000:]
    [run] = (tmp_path / "runs").iterdir()  # the default relative run directory, runs/<date>-<time>
    train_id, holdout_id = dataset_ids("jaco/lift", {"observation": "pixels", "image_size": 64,
                                                           "episode_length": 200})  # fmt: skip
    assert len(load_episodes(run / "demos" / train_id)) == 100
    assert len(load_episodes(run / "demos" / holdout_id)) == 25
    assert _learner_steps(run) >= 1  # trained: the paper's networks, batch 256
    assert "encoders compiled, precision torch.float32" in (run / "logs" / "learner.log").read_text()
    assert list_checkpoints(run / "checkpoints")  # and wrote its final checkpoint
    end = json.loads((run / "run.json").read_text())["end"]
    assert end["reason"] == "SIGINT received" and end["code"] == 0
    config = (run / "config.yaml").read_text()
    assert "  max_wall_seconds: 600.0\n" in config  # the default job's budget, as the README says
