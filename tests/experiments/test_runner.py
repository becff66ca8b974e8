"""Resumability: what the runner does with a run from its directory, and the trail-launch command it builds."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from trail.config import load_config
from trail.experiments.runner import ExperimentRunner, launch_command, plan_run
from trail.experiments.spec import SpecError, build_spec, config_dirs, read_spec_file
from trail.launch.rundir import RunDir

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture
def spec():
    return build_spec({"tasks": "jaco/lift", "methods": "trail", "seeds": 1, "budget": "100s"}, config_dirs())


def stopped_run(path: Path, state: dict) -> None:
    """A run directory as trail-launch leaves it: config.yaml and run.json."""
    run = RunDir(path)
    run.prepare()
    run.write_config(load_config(CONFIGS / "trail.yaml"))
    run.write_state(state)


def test_a_new_run_starts_with_the_whole_budget_and_the_shared_demos(spec, tmp_path):
    run = spec.runs(tmp_path)[0]
    plan = plan_run(spec, run)
    assert plan.action == "start" and plan.seconds_left == 100.0
    command = launch_command(plan, ("/d/train", "/d/holdout"))
    assert command[command.index("--config") + 1] == str(run.method.config)
    assert command[command.index("--run-dir") + 1] == str(run.path) and "--force" not in command
    sets = [command[i + 1] for i, arg in enumerate(command) if arg == "--set"]
    assert sets[-2:] == ["replay.demos=/d/train", "replay.holdout_demos=/d/holdout"]
    assert "launch.max_wall_seconds=100.0" in sets and "env.task=jaco/lift" in sets


def test_a_folder_left_without_a_config_starts_over_with_force(spec, tmp_path):
    run = spec.runs(tmp_path)[0]
    (run.path / "logs").mkdir(parents=True)  # a launch that died before writing config.yaml
    plan = plan_run(spec, run)
    assert plan.action == "start" and "--force" in launch_command(plan, None)


def test_a_run_that_ended_complete_is_skipped(spec, tmp_path):
    run = spec.runs(tmp_path)[0]
    stopped_run(run.path, {"wall_seconds": 100.2, "end": {"complete": True, "learner_step": 40, "code": 0}})
    assert plan_run(spec, run).action == "skip"


def test_an_interrupted_run_resumes_with_what_is_left_of_its_wall_budget(spec, tmp_path):
    run = spec.runs(tmp_path)[0]
    stopped_run(run.path, {"wall_seconds": 62.5, "end": {"complete": False, "reason": "SIGINT received"}})
    plan = plan_run(spec, run)
    assert plan.action == "resume" and plan.seconds_left == pytest.approx(37.5)
    command = launch_command(plan, None)
    assert command[command.index("--resume") + 1] == str(run.path) and "--config" not in command
    assert command[-2:] == ["--set", "launch.max_wall_seconds=37.5"]


def test_a_killed_run_without_an_end_resumes_and_one_out_of_budget_is_finished(spec, tmp_path):
    killed, spent = spec.runs(tmp_path / "a")[0], spec.runs(tmp_path / "b")[0]
    stopped_run(killed.path, {"wall_seconds": 20.0})  # SIGKILLed: no "end", only the periodic wall time
    stopped_run(spent.path, {"wall_seconds": 98.0})
    assert plan_run(spec, killed).action == "resume"
    assert plan_run(spec, spent).action == "skip"


def test_a_step_budget_counts_the_learner_steps_the_run_reached(tmp_path):
    spec = build_spec({"tasks": "jaco/lift", "methods": "trail", "seeds": 1, "budget": "50steps"}, config_dirs())
    run = spec.runs(tmp_path)[0]
    stopped_run(run.path, {"wall_seconds": 5.0, "end": {"complete": False, "learner_step": 50}})
    assert plan_run(spec, run).action == "skip"
    stopped_run(tmp_path / "other", {})
    plan = plan_run(spec, spec.runs(tmp_path)[0])
    assert plan.seconds_left is None


def test_a_config_the_overrides_break_is_a_one_line_error_naming_the_run(tmp_path):
    spec = build_spec(
        {"tasks": "jaco/lift", "methods": "trail", "seeds": 1, "budget": "1h", "set": ["learner.batch_size=-1"]},
        config_dirs(),
    )
    with pytest.raises(SpecError, match=r"jaco/lift trail seed0: config key 'learner.batch_size' = -1"):
        plan_run(spec, spec.runs(tmp_path)[0])


def test_every_run_of_every_committed_spec_has_a_valid_config(tmp_path):
    for file in sorted((CONFIGS / "experiments").glob("*.yaml")):
        spec = build_spec(read_spec_file(file), config_dirs([file.parent, file.parent.parent]))
        for run in spec.runs(tmp_path):
            plan = plan_run(spec, run)
            assert plan.config.env.task == run.task and plan.config.launch.seed == run.seed, json.dumps(str(file))


def test_a_run_a_launcher_still_holds_waits_and_the_next_free_one_starts(tmp_path):
    spec = build_spec({"tasks": "jaco/lift", "methods": "trail", "seeds": 2, "budget": "100s", "parallel": 2},
                      config_dirs())  # fmt: skip
    runs = spec.runs(tmp_path)
    for run in runs:
        stopped_run(run.path, {"wall_seconds": 10.0, "end": {"complete": False, "reason": "SIGINT received"}})
    plans = [plan_run(spec, run) for run in runs]
    said: list[str] = []
    runner = ExperimentRunner(spec, tmp_path)
    runner.say = said.append
    lock = RunDir(runs[0].path).lock()  # a launcher a killed driver left, still checkpointing
    try:
        assert RunDir(runs[0].path).holder() == os.getpid() and RunDir(runs[1].path).holder() is None
        assert runner._next(plans) is plans[1]
        assert runner._next(plans[:1]) is None and runner._next(plans[:1]) is None
        assert said == [f"{runs[0].label}: waiting for the launcher still holding it (pid {os.getpid()}) to end"]
    finally:
        lock.release()
    assert RunDir(runs[0].path).holder() is None and runner._next(plans) is plans[0]
