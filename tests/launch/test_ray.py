"""`trail-launch --backend ray` on a private local Ray: the CI run end to end, a killed worker replaced, resume,
loopback-only sockets, and nothing left behind."""

from __future__ import annotations

import json
import os
import signal
import time

import psutil
import pytest

from tests.extras import reason
from tests.launch.runs import CI, LOOPBACK, check_replaced_actor, launch, left_in_shm, listening, shm_entries, wait_for
from trail.learner.checkpoint import list_checkpoints, load_checkpoint
from trail.telemetry.metrics import read_metrics

pytest.importorskip("ray", reason=reason("ray"))


@pytest.mark.slow  # about 80 s: .ci/run runs it after the fast suite
def test_ray_run_replaces_a_killed_worker_binds_loopback_checkpoints_and_resumes(tmp_path):
    run, before = tmp_path / "run", shm_entries()
    metrics = run / "metrics.jsonl"
    # No step budget can end the run first: it runs until the replacement worker has stepped, then Ctrl-C.
    process = launch("--backend", "ray", "--config", CI, "--actors", "2", "--run-dir", str(run),
                     "--set", "launch.max_learner_steps=1000000")  # fmt: skip
    try:
        wait_for(lambda: any(r["actor_id"] == 0 for r in read_metrics(metrics, "actor")), process, "actor-0 rows")
        sockets = listening(process.pid)
        killed_at = time.time()
        killed = json.loads((run / "processes.json").read_text())["actor-0"]
        os.kill(killed, signal.SIGKILL)  # the worker process dies as on a lost node; Ray restarts it
        replacement = lambda: [r for r in read_metrics(metrics, "actor")  # noqa: E731
                               if r["actor_id"] == 0 and r["time"] > killed_at and r["actor_steps"] > 0]  # fmt: skip
        wait_for(replacement, process, "the replacement worker's first row with env steps", timeout=600)
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=600)
    finally:
        process.kill()
    assert process.returncode == 0, output
    assert "started a local Ray on 127.0.0.1:" in output
    end = json.loads((run / "run.json").read_text())["end"]
    assert end["reason"] == "SIGINT received" and end["code"] == 0, end
    # Every Ray server this run started (GCS, raylet, workers, agents) listens on loopback only.
    assert {"gcs_server", "raylet"} <= {name for _, _, name in sockets}
    assert {ip for ip, _, _ in sockets} <= LOOPBACK, sorted(sockets)

    assert "actor-0 ended" in output and "restarting it (start 2)" in output
    rows, actors, learner = check_replaced_actor(run, killed)
    assert max(r["param_version"] for r in actors) > 1  # parameters reached the actors through the object store
    assert any(r["role"] == "evaluator" for r in rows)
    # The final checkpoint holds the step the learner stopped at; the periodic ones (every 20) are kept, 3 in all.
    stopped = load_checkpoint(run)["learner"]["steps"]
    assert learner[-1]["learner_step"] <= stopped and learner[-1]["replay_size"] > 0
    kept = sorted({*range(20, stopped + 1, 20), stopped})[-3:]
    assert [p.name for p in list_checkpoints(run / "checkpoints")] == [f"step-{s:09d}" for s in kept]

    target = (stopped // 20 + 2) * 20  # at least 20 steps more, on a checkpoint and a row
    process = launch("--resume", str(run), "--backend", "ray", "--set", f"launch.max_learner_steps={target}")
    try:
        output, _ = process.communicate(timeout=600)
    finally:
        process.kill()
    assert process.returncode == 0, output
    assert f"reached launch.max_learner_steps = {target}" in output
    resumed = read_metrics(metrics, "learner")[len(learner) :]
    assert resumed[0]["learner_step"] == (stopped // 5 + 1) * 5 and resumed[-1]["learner_step"] == target
    assert int(list_checkpoints(run / "checkpoints")[-1].name.removeprefix("step-")) == target
    assert left_in_shm(before) == set()  # replay segments and their lock files: all removed
    assert not [p for p in psutil.process_iter(["name"]) if p.info["name"] in ("gcs_server", "raylet")]


@pytest.mark.parametrize("argv", [["--address", "auto"], ["--ray-dashboard"], ["--backend", "ray", "--backend", "x"]])
def test_ray_flags_without_the_ray_backend_are_usage_errors(argv, tmp_path, capsys):
    from trail.cli.launch import main

    run = tmp_path / "run"
    assert main([*argv, "--run-dir", str(run)]) == 2
    error = capsys.readouterr().err
    assert error.startswith("trail-launch: error:") and error.count("\n") == 1 and not run.exists()
