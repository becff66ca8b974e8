"""Faults of a real configs/ci.yaml run (slow): a killed learner, kills during checkpoint writes, a stopped
actor, a full disk. Each ends in one line, keeps the newest good checkpoint, and counts no step twice."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.launch.runs import CI, ROOT, launch, left_in_shm, shm_entries, wait_for
from trail.learner.checkpoint import (
    checkpoint_step,
    latest_checkpoint,
    list_checkpoints,
    newest_good_checkpoint,
    verify_checkpoint,
)
from trail.telemetry.metrics import read_metrics, superseded_file

pytestmark = pytest.mark.slow


def _pids(run: Path) -> dict[str, int]:
    try:
        return json.loads((run / "processes.json").read_text())
    except (OSError, ValueError):
        return {}


def _learner_steps(run: Path) -> list[int]:
    return [row["learner_step"] for row in read_metrics(run / "metrics.jsonl", "learner")]


def _finish(*args: str, timeout: float = 400) -> subprocess.CompletedProcess:
    """`trail-launch ARGS` run to its end, stdout and stderr apart."""
    command = [sys.executable, "-m", "trail.cli.launch", *args]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _staging(run: Path) -> list[Path]:
    """A checkpoint writer's staging directories and those it was retiring (a checkpoint pruned or replaced)."""
    folder = run / "checkpoints"
    return sorted([*folder.glob(".step-*.tmp-*"), *folder.glob(".step-*.old-*")]) if folder.is_dir() else []


def test_a_sigkilled_learner_resumes_and_no_step_is_counted_twice(tmp_path):
    run, before = tmp_path / "run", shm_entries()
    process = launch("--config", CI, "--run-dir", str(run), "--set", "launch.max_learner_steps=100000")
    try:
        wait_for(lambda: max(_learner_steps(run), default=0) >= 50, process, "learner step 50")  # past step 40
        os.kill(_pids(run)["learner"], signal.SIGKILL)
        output, _ = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 1 and "trail-launch: error: the learner was killed by SIGKILL" in output
    killed_at = max(_learner_steps(run))
    with open(run / "metrics.jsonl", "a") as file:
        file.write('{"time": 1, "role": "lear')  # what a writer killed mid-row leaves
    newest = latest_checkpoint(run / "checkpoints")
    (newest / "learner.pt").write_bytes((newest / "learner.pt").read_bytes()[:1000])  # a damaged newest checkpoint
    restored = int(list_checkpoints(run / "checkpoints")[-2].name.removeprefix("step-"))
    assert restored >= 20 and restored + 20 <= killed_at

    resumed = _finish("--resume", str(run), "--set", f"launch.max_learner_steps={killed_at + 20}")
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert f"checkpoint {newest.name} is damaged" in resumed.stdout and f"step-{restored:09d}" in resumed.stdout
    steps = _learner_steps(run)
    assert steps == sorted(set(steps)) and steps[-1] == killed_at + 20  # each step once, in order
    assert restored + 5 in steps  # the first row written after the resume survived the torn line
    redone = [row["learner_step"] for row in read_metrics(superseded_file(run / "metrics.jsonl"), "learner")]
    assert redone and min(redone) > restored and max(redone) == killed_at
    assert json.loads((run / "run.json").read_text())["resumes"] == 1
    assert left_in_shm(before) == set()


def test_a_role_that_fails_reaches_the_launcher_s_stderr_as_one_line(tmp_path):
    run = tmp_path / "run"
    first = _finish("--config", CI, "--run-dir", str(run), "--set", "launch.max_learner_steps=20")
    assert first.returncode == 0, first.stdout + first.stderr
    dataset = next((run / "demos").glob("*/*/expert-v0/data/*.hdf5"))
    dataset.write_bytes(dataset.read_bytes()[:5000])  # a truncated demonstrations file
    resumed = _finish("--resume", str(run), "--set", "launch.max_learner_steps=40")
    assert resumed.returncode == 1
    lines = resumed.stderr.strip().splitlines()
    assert len(lines) == 1, resumed.stderr
    assert lines[0].startswith("trail-launch: error: the learner exited with code 1: DemoError: "), lines[0]
    assert "cannot be read: OSError: " in lines[0] and "truncated" in lines[0]  # the dataset, and h5py's cause
    assert lines[0].endswith(f"(see {run / 'logs' / 'learner.log'})")


def test_kills_during_checkpoint_writes_lose_only_the_checkpoint_being_written(tmp_path):
    run, before, chance = tmp_path / "run", shm_entries(), random.Random(21)
    common = ["--set", "launch.checkpoint_period=10", "--set", "launch.max_learner_steps=100000"]
    kills, killed = 0, set()
    for attempt in range(4):
        args = ["--config", CI, "--run-dir", str(run)] if attempt == 0 else ["--resume", str(run)]
        process = launch(*args, *common)

        def writing() -> bool:  # this start's learner has a staging directory (the last kill's may still be there)
            learner = _pids(run).get("learner")
            return learner not in killed and any(p.name.endswith(f".tmp-{learner}") for p in _staging(run))

        try:
            wait_for(writing, process, "a checkpoint being written", timeout=300)
            time.sleep(chance.uniform(0.0, 0.05))  # somewhere inside the save (its files, the renames, the pruning)
            learner = _pids(run)["learner"]
            os.kill(learner, signal.SIGKILL)
            killed.add(learner)
            kills += 1
            output, _ = process.communicate(timeout=120)
        finally:
            process.kill()
        assert process.returncode == 1, output
        for checkpoint in list_checkpoints(run / "checkpoints"):
            assert verify_checkpoint(checkpoint) is None  # a kill never leaves a half-written step-<n>
    stale = _staging(run)  # the last kill's staging or retired directory, unless the save had just finished
    assert kills == 4
    # The four kills land wherever the learner's speed puts them (past step 200 on a fast machine): finish at
    # least 50 steps past the newest checkpoint they left, not at a fixed step.
    newest = latest_checkpoint(run / "checkpoints")
    target = max(200, (checkpoint_step(newest) if newest is not None else 0) + 50)
    resumed = _finish("--resume", str(run), *common[:2], "--set", f"launch.max_learner_steps={target}")
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert ("left by a checkpoint writer that was killed" in resumed.stdout) == bool(stale) and _staging(run) == []
    assert newest_good_checkpoint(run / "checkpoints") == latest_checkpoint(run / "checkpoints")
    steps = _learner_steps(run)
    assert steps == sorted(set(steps)) and steps[-1] == target
    assert left_in_shm(before) == set()


def _evaluations(run: Path) -> int:
    return sum(row["role"] == "evaluator" for row in read_metrics(run / "metrics.jsonl"))


# What shows a role at work: the learner's steps (which need the actors' rows), or the evaluator's rows; and
# how much more of it shows the restarted role at work again.
_WORK = {"actor-0": (lambda run: max(_learner_steps(run), default=0), 10), "evaluator": (_evaluations, 1)}


@pytest.mark.parametrize("role", _WORK)
def test_a_stopped_role_is_reported_then_restarted_while_the_run_goes_on(tmp_path, role):
    run, before = tmp_path / "run", shm_entries()
    work, more = _WORK[role]
    # Above an actor's start on a loaded machine (its renderer and networks, a few seconds without a beat).
    stall = ["--set", "launch.stall_seconds=10", "--set", "launch.stall_restart_seconds=20"]
    process = launch("--config", CI, "--run-dir", str(run), "--set", "launch.max_learner_steps=100000", *stall)
    try:
        wait_for(lambda: work(run), process, f"{role} at work")
        stopped = _pids(run)[role]
        os.kill(stopped, signal.SIGSTOP)
        started = lambda: json.loads((run / "run.json").read_text())["starts"].get(role, 0)  # noqa: E731
        wait_for(lambda: started() == 2, process, f"{role} started again", timeout=120)
        then = work(run)
        wait_for(lambda: work(run) >= then + more, process, f"{role} at work after the restart", timeout=300)
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 0, output
    # Reported once silent past stall_seconds, before the restart at stall_restart_seconds (a loaded launcher
    # may notice a poll or two late).
    silent = re.findall(rf"{role} has shown no sign of life for (\d+) s \(launch.stall_seconds = 10", output)
    assert silent and 10 <= int(silent[0]) < 20, output
    assert f"{role} silent for" in output and "killing it to start it again" in output
    assert set(re.findall(r"(\S+) has shown no sign of life", output)) == {role}  # the others are left alone
    assert _pids(run)[role] != stopped
    assert left_in_shm(before) == set()


def test_a_full_disk_stops_the_run_in_one_line_and_keeps_the_newest_good_checkpoint(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    disk = tmp_path / "small"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=14m", "tmpfs", str(disk)], capture_output=True,
                             text=True)  # fmt: skip
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    run, before = disk / "run", shm_entries()
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "trail.cli.launch", "--config", CI, "--run-dir", str(run), "--set",
             "launch.checkpoint_period=10", "--set", "launch.max_learner_steps=100000", "--set",
             "launch.max_wall_seconds=3000"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            output, errors = process.communicate(timeout=3300)
        finally:
            process.kill()
        assert process.returncode == 1, output + errors
        lines = errors.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("trail-launch: error: "), errors
        assert "no space left" in lines[0].lower() or "is full" in lines[0], errors
        newest = latest_checkpoint(run / "checkpoints")
        assert newest is not None and newest_good_checkpoint(run / "checkpoints") == newest
        assert _staging(run) == []
        assert left_in_shm(before) == set()
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
