"""`trail-launch` on the local backend, end to end with configs/ci.yaml: actors, learner, evaluator, an actor
killed and restarted, checkpoints, resume, Ctrl-C, and nothing left in /dev/shm."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch

from tests.launch.runs import CI, check_replaced_actor, launch, left_in_shm, shm_entries, wait_for
from trail.cli.launch import main as launch_main
from trail.config import load_config
from trail.envs import env_from_config
from trail.launch.rundir import RunDir
from trail.learner.checkpoint import list_checkpoints, load_checkpoint
from trail.learner.learner import Learner
from trail.telemetry.metrics import read_metrics
from trail.telemetry.recording import RECORDING_FILE, entity_paths, rerun_executable


def test_a_non_empty_run_dir_is_refused_and_left_alone(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("keep me")
    assert launch_main(["--config", CI, "--run-dir", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and str(tmp_path) in error and "--resume" in error and "--force" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_conflicting_resume_flags_are_usage_errors(tmp_path, capsys):
    assert launch_main(["--resume", str(tmp_path), "--force"]) == 2
    assert launch_main(["--resume", str(tmp_path)]) == 2  # no run there to resume
    assert launch_main(["--config", CI, "--resume", str(tmp_path)]) == 2
    assert all(line.startswith("trail-launch: error: ") for line in capsys.readouterr().err.splitlines())
    assert list(tmp_path.iterdir()) == []


def test_ci_run_restarts_a_killed_actor_checkpoints_and_resumes_after_ctrl_c(tmp_path):
    run, before = tmp_path / "run", shm_entries()
    metrics = run / "metrics.jsonl"
    process = launch("--config", CI, "--actors", "2", "--run-dir", str(run))
    try:  # actor-0 has started its loop; its first row comes only after its first 200-step episode
        log = run / "logs" / "actor-0.log"
        wait_for(lambda: log.is_file() and "starting:" in log.read_text(), process, "actor-0 starting")
        killed = json.loads((run / "processes.json").read_text())["actor-0"]
        os.kill(killed, signal.SIGKILL)
        output, _ = process.communicate(timeout=300)
    finally:
        process.kill()
    assert process.returncode == 0, output
    assert (
        f"actor-0 was killed by SIGKILL (see {run / 'logs' / 'actor-0.log'}); restarting it" in output
        and "reached launch.max_learner_steps = 60" in output
    )
    rows, actors, learner = check_replaced_actor(run, killed)
    assert all(r["param_version"] > 0 for r in actors) and max(r["param_version"] for r in actors) > 1
    assert learner[-1]["learner_step"] == 60 and learner[-1]["param_version"] > 1
    assert all(isinstance(r["learner_step"], int) and isinstance(r["time"], float) for r in learner)
    # TRAIL's constraint state on every row: the share of steps since the last row it was active, its gradient.
    assert all(0.0 <= r["constraint_active_share"] <= 1.0 and r["constraint_grad_norm"] >= 0.0 for r in learner)
    assert all(r["constraint_logit_gap"] == pytest.approx(r["constraint_expert_logit"] - r["constraint_agent_logit"],
                                                          abs=1e-4) for r in learner)  # fmt: skip
    assert any(r["role"] == "evaluator" and 0.0 <= r["eval_success"] <= 1.0 for r in rows)
    assert [p.name for p in list_checkpoints(run / "checkpoints")] == [f"step-{s:09d}" for s in (20, 40, 60)]
    assert "final checkpoint: step-000000060 already holds step 60" in (run / "logs" / "learner.log").read_text()
    for name in ("learner", "actor-0", "actor-1", "evaluator"):
        lines = (run / "logs" / f"{name}.log").read_text().splitlines()
        assert lines and all(line.startswith(f"{name} ") for line in lines), name

    # The Rerun recording holds the dashboard's series and images (ci.yaml: images every 20 steps).
    recorded = entity_paths(run / RECORDING_FILE)
    assert {"/loss/critic", "/discriminator/scores/expert_batch", "/discriminator/scores/constraint_agent",
            "/discriminator/scores/holdout_demos", "/eval/success", "/throughput/env_steps_per_s",
            "/eval/episode/frames", "/eval/episode/d_score", "/constraint/expert"} <= recorded  # fmt: skip

    # The trained policy differs from the one the learner starts from (same seed, same init).
    config = load_config(run / "config.yaml")
    env = env_from_config(config.env)
    start = Learner(config, env.observation_space, env.action_space).networks.state_dict()
    env.close()
    end = load_checkpoint(run)["learner"]["networks"]
    policy = [k for k in start if k.startswith("policy.")]
    assert policy and any(not torch.equal(start[k], end[k]) for k in policy)

    # Resume for more steps, Ctrl-C it once it has made progress: it stops cleanly with a final checkpoint.
    process = launch("--resume", str(run), "--set", "launch.max_learner_steps=1000")
    try:
        wait_for(lambda: read_metrics(metrics, "learner")[-1]["learner_step"] >= 70, process, "steps after resume")
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=600)
    finally:
        process.kill()
    assert process.returncode == 0, output
    assert "SIGINT received" in output and "resuming" in output
    assert "killing it" not in output  # every role stopped by itself within launch.stop_timeout
    resumed = read_metrics(metrics, "learner")[len(learner) :]
    assert resumed[0]["learner_step"] == 65 and resumed[0]["param_version"] > learner[-1]["param_version"]
    previous = max(r["critic_loss"] for r in learner[-4:])
    assert resumed[0]["critic_loss"] < 5 * previous + 0.5  # continues from the trained critic, no jump
    final = list_checkpoints(run / "checkpoints")[-1]
    assert int(final.name.removeprefix("step-")) >= 70
    # The resumed run rebuilt its recording (from the whole metrics history): still a valid, complete .rrd.
    verify = subprocess.run([rerun_executable(), "rrd", "verify", str(run / RECORDING_FILE)], capture_output=True)
    assert verify.returncode == 0 and "/constraint/agent" in entity_paths(run / RECORDING_FILE)
    assert left_in_shm(before) == set()  # replay and parameter segments, semaphores: all unlinked


@pytest.mark.slow  # in .ci/run's slow step: the fast suite stays under 10 min on 2 cores
def test_a_dead_learner_stops_the_run_and_says_why(tmp_path):
    run, before = tmp_path / "run", shm_entries()
    process = launch("--config", CI, "--run-dir", str(run), "--set", "launch.max_learner_steps=100000")
    try:
        wait_for(lambda: read_metrics(run / "metrics.jsonl", "learner"), process, "learner rows")
        os.kill(json.loads((run / "processes.json").read_text())["learner"], signal.SIGKILL)
        output, _ = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 1 and f"trail-launch: error: the learner was killed by SIGKILL (see {run}" in output
    assert left_in_shm(before) == set()


def test_a_second_ctrl_c_exits_at_once_and_still_unlinks_shared_memory(tmp_path):
    run, before = tmp_path / "run", shm_entries()
    process = launch("--config", CI, "--run-dir", str(run), "--set", "launch.max_learner_steps=100000")
    try:
        wait_for(lambda: read_metrics(run / "metrics.jsonl", "actor"), process, "actor rows")
        # A stopped actor holds the stop open (launch.stop_timeout), so the second Ctrl-C surely comes during it.
        os.kill(json.loads((run / "processes.json").read_text())["actor-0"], signal.SIGSTOP)
        process.send_signal(signal.SIGINT)
        launcher_log = run / "logs" / "launcher.log"  # the first Ctrl-C taken: the run is stopping
        wait_for(lambda: "stopping: SIGINT received" in launcher_log.read_text(), process, "the first Ctrl-C taken")
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 130, output
    pids = json.loads((run / "processes.json").read_text()).values()
    running = lambda: [pid for pid in pids if Path(f"/proc/{pid}").exists() and "Z" not in _state(pid)]  # noqa: E731
    _until_empty(running, "roles alive after the second Ctrl-C")
    assert left_in_shm(before) == set()


def test_a_sigkilled_launcher_takes_every_role_with_it_and_locks_its_run_while_it_lives(tmp_path, capsys):
    run, before = tmp_path / "run", shm_entries()
    process = launch("--config", CI, "--run-dir", str(run), "--set", "launch.max_learner_steps=100000")
    try:
        wait_for(lambda: read_metrics(run / "metrics.jsonl", "actor"), process, "actor rows")
        config = (run / "config.yaml").read_bytes()
        for flags in (["--resume", str(run), "--set", "learner.batch_size=8"], ["--config", CI, "--force"]):
            assert launch_main([*flags, "--run-dir", str(run)] if "--force" in flags else flags) == 2
            error = capsys.readouterr().err
            assert error.count("\n") == 1 and f"in use by a live launcher (pid {process.pid})" in error, error
        assert (run / "config.yaml").read_bytes() == config and (run / "metrics.jsonl").is_file()
        pids = json.loads((run / "processes.json").read_text())
        assert set(pids) == {"learner", "actor-0", "actor-1", "evaluator"}
        process.kill()
        process.wait(60)
        alive = lambda: [name for name, pid in pids.items() if "Z" not in _state(pid)]  # noqa: E731
        _until_empty(alive, "roles that outlived their launcher")
    finally:
        process.kill()
    assert left_in_shm(before) == set()
    RunDir(run).lock().release()  # the kernel dropped the dead launcher's lock


def _until_empty(found, what: str, timeout: float = 120.0) -> None:
    """Wait until `found()` is empty; a generous deadline guards against a hang only."""
    deadline = time.monotonic() + timeout
    while remaining := found():
        assert time.monotonic() < deadline, f"{what}: {remaining}"
        time.sleep(0.1)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return "Z"


# ~40 s; two cameras are covered fast by tests/agent/test_networks.py and tests/tasks (fast suite < 10 min)
@pytest.mark.slow
def test_ci_run_on_sawyer_lift_learns_from_both_cameras(tmp_path):
    """The Sawyer workspace in the same loop: its demos recorded, both actors' data in, parameters out."""
    run = tmp_path / "run"
    process = launch("--config", CI, "--actors", "2", "--run-dir", str(run), "--set", "env.task=sawyer/lift")
    output, _ = process.communicate(timeout=300)
    assert process.returncode == 0, output
    assert "reached launch.max_learner_steps = 60" in output
    rows = read_metrics(run / "metrics.jsonl")
    actors = [r for r in rows if r["role"] == "actor"]
    assert {r["actor_id"] for r in actors if r["actor_steps"] > 0} == {0, 1}
    assert max(r["param_version"] for r in actors) > 1
    assert any(r["role"] == "evaluator" for r in rows)
    checkpoint = load_checkpoint(run)
    config = load_config(run / "config.yaml")
    assert config.env.task == "sawyer/lift"
    env = env_from_config(config.env)
    learner = Learner(config, env.observation_space, env.action_space)
    env.close()
    both = ["pixels_front_left", "pixels_front_right"]
    assert list(learner.networks.encoder.camera_keys) == both == list(learner.discriminator.encoder.camera_keys)
    trained = checkpoint["learner"]["networks"]
    assert trained.keys() == learner.networks.state_dict().keys()
    last = [k for k in trained if k.startswith("policy.") and k.endswith("weight")][-1]
    assert trained[last].shape[0] == 7  # 6-DOF twist + gripper
