"""Bad input to the commands: exit 2, one line naming the value and what was expected, nothing on disk changed."""

from __future__ import annotations

import hashlib
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
import rerun as rr

from tests.fuzzing import inputs, json_content, jsonl_content, no_content, run_property, torch_content, yaml_content
from trail.cli import dashboard
from trail.cli.dashboard import main as dashboard_main
from trail.cli.demos import main as demos_main
from trail.cli.eval import main as eval_main
from trail.cli.experiment import main as experiment_main
from trail.cli.export import main as export_main
from trail.cli.launch import main as launch_main
from trail.cli.plot import main as plot_main
from trail.config import validate_config
from trail.envs import env_from_config
from trail.launch.rundir import RunDir
from trail.learner.checkpoint import LEARNER_FILE, save_checkpoint
from trail.learner.learner import Learner
from trail.telemetry.metrics import MetricsWriter
from trail.telemetry.recording import RECORDING_FILE, recording_stream

ROOT = Path(__file__).resolve().parents[2]
CI = str(ROOT / "configs" / "ci.yaml")
SPEC = str(ROOT / "configs" / "experiments" / "diagnostic_calibration.yaml")
COMMANDS: dict[str, Callable[[Sequence[str]], int]] = {
    "trail-launch": launch_main,
    "trail-demos": demos_main,
    "trail-eval": eval_main,
    "trail-plot": plot_main,
    "trail-dashboard": dashboard_main,
    "trail-experiment": experiment_main,
    "trail-export": export_main,
}
LOCK_PID = "4242\n"  # the pid a stopped run's .lock still names


def _tear_run_json(run: Path) -> None:
    (run / "run.json").write_text('{"demos": {"train": "/x"')


def _damage_every_checkpoint(run: Path) -> None:
    for learner in run.glob("checkpoints/step-*/learner.pt"):
        learner.write_bytes(learner.read_bytes()[:100])


def _widen_the_policy(run: Path) -> None:
    """The run's config asks for a wider policy than its checkpoints hold."""
    rundir = RunDir(run)
    rundir.write_config(rundir.read_config(["learner.policy_hidden_sizes=[32]"]))


SETUPS: dict[str, Callable[[Path], None]] = {
    "torn-run-json": _tear_run_json,
    "damaged": _damage_every_checkpoint,
    "widened": _widen_the_policy,
}

# (command, arguments with {tmp} for the test's directory and {run} for a stopped run in it, what the one line
# must name, and the setup that spoils the run first)
CASES = [
    # trail-launch: config values
    ("trail-launch", ["--set", "env.task=jaco/lfit", "--run-dir", "{tmp}/new"], "'jaco/lfit'", None),
    ("trail-launch", ["--set", "env.variant.distractorz=2", "--run-dir", "{tmp}/new"], "'distractorz'", None),
    ("trail-launch", ["--set", "env.variant.distractors=99", "--run-dir", "{tmp}/new"], "distractors=99", None),
    ("trail-launch", ["--set", "env.variant.appearance=purple", "--run-dir", "{tmp}/new"], "'purple'", None),
    ("trail-launch", ["--set", "learner.learning_rate=.inf", "--run-dir", "{tmp}/new"], "learner.learning_rate", None),
    ("trail-launch", ["--set", "learner.v_min=.nan", "--run-dir", "{tmp}/new"], "learner.v_min", None),
    ("trail-launch", ["--set", "replay.samples_per_insert=.inf", "--run-dir", "{tmp}/new"], "samples_per_insert", None),
    ("trail-launch", ["--set", "replay.capacity=-5", "--run-dir", "{tmp}/new"], "replay.capacity", None),
    ("trail-launch", ["--set", "nosuch.key=1", "--run-dir", "{tmp}/new"], "nosuch", None),
    ("trail-launch", ["--set", "learner.device=tpu", "--run-dir", "{tmp}/new"], "'tpu'", None),
    (
        "trail-launch",
        ["--set", "launch.stall_seconds=10", "--set", "launch.stall_restart_seconds=5", "--run-dir", "{tmp}/new"],
        "launch.stall_restart_seconds = 5",
        None,
    ),
    ("trail-launch", ["--actors", "10000", "--run-dir", "{tmp}/new"], "launch.actors = 10000", None),
    ("trail-launch", ["--actors", "0", "--run-dir", "{tmp}/new"], "launch.actors", None),
    ("trail-launch", ["--actors", "two", "--run-dir", "{tmp}/new"], "'two'", None),
    ("trail-launch", ["--address", "10.0.0.1:6379", "--run-dir", "{tmp}/new"], "--address", None),
    # trail-launch: files and directories
    ("trail-launch", ["--config", "{tmp}", "--run-dir", "{tmp}/new"], "is a directory", None),
    ("trail-launch", ["--config", "{tmp}/missing.yaml", "--run-dir", "{tmp}/new"], "missing.yaml", None),
    ("trail-launch", ["--config", "{tmp}/notes.txt", "--run-dir", "{tmp}/new"], "notes.txt", None),
    ("trail-launch", ["--config", CI, "--run-dir", "/proc/x"], "/proc/x", None),
    ("trail-launch", ["--config", CI, "--run-dir", "{tmp}/notes.txt/run"], "notes.txt", None),
    ("trail-launch", ["--config", CI, "--run-dir", "{run}"], "is not empty", None),
    ("trail-launch", ["--resume", "{tmp}/nothing"], "nothing", None),
    ("trail-launch", ["--resume", "{run}", "--force"], "--force", None),
    ("trail-launch", ["--resume", "{run}", "--config", CI], "--config", None),
    ("trail-launch", ["--resume", "{run}", "--set", "env.task=jaco/lfit"], "'jaco/lfit'", None),
    ("trail-launch", ["--resume", "{run}", "--set", "learner.learning_rate=.nan"], "learner.learning_rate", None),
    ("trail-launch", ["--resume", "{run}"], "run.json", "torn-run-json"),
    ("trail-launch", ["--resume", "{run}"], "none of its 2 checkpoints verifies", "damaged"),
    # trail-eval
    ("trail-eval", ["--run-dir", "{run}", "--episodes", "1"], "run.json", "torn-run-json"),
    ("trail-eval", ["--run-dir", "{tmp}/nothing"], "nothing", None),
    ("trail-eval", ["--run-dir", "{run}", "--checkpoint", "{tmp}/notes.txt"], "notes.txt", None),
    ("trail-eval", ["--run-dir", "{run}", "--episodes", "0"], "--episodes 0", None),
    ("trail-eval", ["--run-dir", "{run}", "--seed", "-3"], "--seed -3", None),
    ("trail-eval", ["--run-dir", "{run}", "--task", "jaco/lfit"], "'jaco/lfit'", None),
    ("trail-eval", ["--run-dir", "{run}", "--video", "{tmp}/notes.txt"], "already exists", None),
    ("trail-eval", ["--run-dir", "{run}", "--set", "learner.v_max=.inf"], "learner.v_max", None),
    ("trail-eval", ["--run-dir", "{run}"], "config: size mismatch for", "widened"),
    # trail-demos
    ("trail-demos", ["--task", "jaco/reach", "--episodes", "1", "--out", "/proc/x"], "/proc", None),
    ("trail-demos", ["--task", "jaco/reach", "--episodes", "1", "--out", "{tmp}/notes.txt"], "is a file", None),
    ("trail-demos", ["--task", "jaco/lfit", "--episodes", "1", "--out", "{tmp}/d"], "'jaco/lfit'", None),
    ("trail-demos", ["--task", "jaco/reach", "--episodes", "0", "--out", "{tmp}/d"], "--episodes", None),
    ("trail-demos", ["--task", "jaco/reach", "--set", "distractors=99", "--out", "{tmp}/d"], "distractors=99", None),
    # trail-plot
    ("trail-plot", ["{tmp}/nothing", "--out", "{tmp}/p.png"], "nothing", None),
    ("trail-plot", ["{run}", "--out", "{tmp}/notes.txt"], "notes.txt", None),
    ("trail-plot", ["{run}", "--out", "{tmp}/p.png", "--size", "10x"], "'10x'", None),
    ("trail-plot", ["{run}", "--out", "{tmp}/p.png", "--metric", "bogus"], "'bogus'", None),
    ("trail-plot", ["{run}", "{run}", "--out", "{tmp}/p.png"], "given twice", None),
    # trail-dashboard
    ("trail-dashboard", ["{tmp}/nothing"], "nothing", None),
    ("trail-dashboard", ["{run}"], "recording.rrd", None),
    ("trail-dashboard", ["{run}", "--port", "70000"], "70000", None),
    ("trail-dashboard", ["{run}", "--grpc-port", "abc"], "'abc'", None),
    # trail-experiment
    (
        "trail-experiment",
        ["--spec", SPEC, "--set", "env.task=jaco/lfit", "--out", "{tmp}/x"],
        "env.task=jaco/lfit",
        None,
    ),
    ("trail-experiment", ["--spec", "{tmp}/none.yaml", "--out", "{tmp}/x"], "none.yaml", None),
    ("trail-experiment", ["--spec", "{tmp}/notes.txt", "--out", "{tmp}/x"], "notes.txt", None),
    ("trail-experiment", ["--spec", SPEC, "--seeds", "0", "--out", "{tmp}/x"], "seeds", None),
    ("trail-experiment", ["--spec", SPEC, "--budget", "5parsecs", "--out", "{tmp}/x"], "5parsecs", None),
    ("trail-experiment", ["--spec", SPEC, "--parallel", "0", "--out", "{tmp}/x"], "parallel", None),
    ("trail-experiment", ["--spec", SPEC, "--tasks", "jaco/lfit", "--out", "{tmp}/x"], "'jaco/lfit'", None),
    ("trail-experiment", ["--report", "{run}"], "--report", None),
    ("trail-experiment", ["--spec", SPEC, "--methods", "nope", "--out", "{tmp}/x"], "--methods nope", None),
    ("trail-experiment", ["--spec", "{tmp}/" + "s" * 300 + ".yaml", "--out", "{tmp}/x"], "File name too long", None),
    # trail-launch: a user's env
    (
        "trail-launch",
        ["--set", "env.task=gym:NoSuchEnv-v0", "--set", "replay.demos={tmp}/d", "--run-dir", "{tmp}/new"],
        "'NoSuchEnv-v0' is not a registered gymnasium id",
        None,
    ),
    (
        "trail-launch",
        ["--set", "env.task=entry:no_such_module:make", "--set", "replay.demos={tmp}/d", "--run-dir", "{tmp}/new"],
        "'no_such_module' does not import",
        None,
    ),
    ("trail-launch", ["--set", "env.task=gym:Pendulum-v1", "--run-dir", "{tmp}/new"], "no scripted expert", None),
    # trail-export
    ("trail-export", ["--run-dir", "{run}", "--out", "{tmp}/policy.zip"], "policy.zip", None),
    ("trail-export", ["--run-dir", "{run}", "--out", "{tmp}/notes.txt"], "notes.txt", None),
    ("trail-export", ["--run-dir", "{tmp}/nothing", "--out", "{tmp}/p.pt"], "nothing", None),
    ("trail-export", ["--run-dir", "{run}", "--out", "{tmp}/no/dir/p.pt"], "does not exist", None),
    ("trail-export", ["--run-dir", "{run}", "--checkpoint", "15", "--out", "{tmp}/p.pt"], "kept: 10, 20", None),
    ("trail-export", ["--run-dir", "{run}", "--out", "{tmp}/p.pt"], "config: size mismatch for", "widened"),
    (
        "trail-export",
        ["--run-dir", "{run}", "--checkpoint", "{tmp}/notes.txt", "--out", "{tmp}/p.pt"],
        "notes.txt",
        None,
    ),
]


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run as a stopped launcher leaves it: config, run.json, metrics, two checkpoints, a stale .lock."""
    config = validate_config(
        {
            "env": {"task": "jaco/reach", "observation": "features", "episode_length": 20},
            "learner": {"method": "d4pgfd", "device": "cpu", "policy_hidden_sizes": [16], "critic_hidden_sizes": [16]},
        }
    )  # fmt: skip
    run = RunDir(tmp_path_factory.mktemp("stopped") / "run")
    run.prepare()
    run.write_config(config)
    run.write_state({"demos": {"train": str(run.demos / "train"), "holdout": None}, "wall_seconds": 12.0})
    (run.path / ".lock").write_text(LOCK_PID)
    env = env_from_config(config.env)
    learner = Learner(config, env.observation_space, env.action_space)
    env.close()
    with MetricsWriter(run.metrics_file) as writer:
        for step in (10, 20):
            learner.steps = step
            writer.write({"time": 1_700_000_000.0 + step, "role": "learner", "learner_step": step})
            save_checkpoint(run.checkpoints, {"learner": learner.state_dict(), "config": {}})
    assert len(list(run.checkpoints.glob(f"step-*/{LEARNER_FILE}"))) == 2
    return run.path


def _snapshot(root: Path) -> dict[str, str]:
    files = (path for path in root.rglob("*") if path.is_file())
    return {str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest() for path in files}


@pytest.mark.parametrize(("command", "arguments", "named", "setup"), CASES,
                         ids=[f"{c[0]} {' '.join(c[1][:2])} {c[3] or ''}".strip() for c in CASES])  # fmt: skip
def test_bad_input_is_one_line_and_exit_2_with_nothing_written(command, arguments, named, setup, stopped_run,
                                                              tmp_path, capsys):  # fmt: skip
    (tmp_path / "notes.txt").write_text("keep me")
    run = tmp_path / "run"
    shutil.copytree(stopped_run, run)
    if setup is not None:
        SETUPS[setup](run)
    before = _snapshot(tmp_path)
    code = COMMANDS[command]([arg.replace("{tmp}", str(tmp_path)).replace("{run}", str(run)) for arg in arguments])
    error = capsys.readouterr().err
    assert code == 2, error
    assert error.startswith(f"{command}: error: ") and error.count("\n") == 1, error
    assert named in error, error
    assert "Traceback" not in error and "weights_only" not in error, error
    assert _snapshot(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "run"]


def test_the_corpus_covers_every_command_with_at_least_40_cases():
    assert len(CASES) >= 40 and {case[0] for case in CASES} == set(COMMANDS)


# ---- fuzzed files at the command line ---------------------------------------------------------------------------
# (command, arguments, the file of the stopped run it reads, that file's wrong-content strategy, what it writes
# when it succeeds). Each command either succeeds (a fuzzed file can still be a valid one) or exits 2 with one
# line, and changes nothing on disk but its own output. trail-eval is not given a fuzzed config: a valid one can
# ask for an episode of any length.
CLI_FAST, CLI_SLOW = 8, 200
NEWEST = "checkpoints/step-000000020/learner.pt"
FUZZED = [
    ("trail-eval", ["--run-dir", "{run}", "--episodes", "1"], NEWEST, torch_content, None),
    ("trail-eval", ["--run-dir", "{run}", "--episodes", "1"], "run.json", json_content, None),
    ("trail-export", ["--run-dir", "{run}", "--out", "{tmp}/p.pt"], NEWEST, torch_content, "p.pt"),
    ("trail-plot", ["{run}", "--out", "{tmp}/p.png"], "metrics.jsonl", jsonl_content, "p.png"),
    ("trail-plot", ["{run}", "--out", "{tmp}/p.png"], "config.yaml", yaml_content, "p.png"),
    ("trail-dashboard", ["{run}"], RECORDING_FILE, no_content, None),
    ("trail-experiment", ["--spec", "{run}/spec.yaml", "--out", "{tmp}/x", "--dry-run"], "spec.yaml", yaml_content,
     None),
]  # fmt: skip


def _fuzz_command(command, arguments, file, content, output, stopped_run, tmp_path, capsys, monkeypatch, examples,
                  derandomize) -> None:  # fmt: skip
    monkeypatch.setattr(dashboard, "serve", lambda command: 0)  # a valid recording would open the viewer
    run = tmp_path / "run"
    shutil.copytree(stopped_run, run)
    stream = recording_stream()
    stream.set_sinks(rr.FileSink(str(run / RECORDING_FILE)))
    stream.log("learner/loss", rr.Scalars(1.0))
    stream.flush()
    stream.disconnect()
    shutil.copy(SPEC, run / "spec.yaml")
    path = run / file
    valid = path.read_bytes()
    argv = [arg.replace("{tmp}", str(tmp_path)).replace("{run}", str(run)) for arg in arguments]

    def check(data: bytes) -> None:
        path.write_bytes(data)
        before = _snapshot(tmp_path)
        try:
            code = COMMANDS[command](argv)
            error = capsys.readouterr().err
            assert code in (0, 2), error
            if code == 2:
                assert error.startswith(f"{command}: error: ") and error.count("\n") == 1, error
                assert "Traceback" not in error, error
            after = _snapshot(tmp_path)
            for made in (output, f"{output}.json") if output is not None and code == 0 else ():
                after.pop(made, None)
            assert after == before
        finally:
            for made in (output, f"{output}.json") if output is not None else ():
                (tmp_path / made).unlink(missing_ok=True)
            path.write_bytes(valid)

    run_property(check, inputs(valid, content(valid)), examples, derandomize)


FUZZ_IDS = [f"{c[0]} {c[2]}" for c in FUZZED]


@pytest.mark.parametrize(("command", "arguments", "file", "content", "output"), FUZZED, ids=FUZZ_IDS)
def test_fuzzed_files_give_exit_2_and_one_line_or_a_result(command, arguments, file, content, output, stopped_run,
                                                           tmp_path, capsys, monkeypatch):  # fmt: skip
    _fuzz_command(command, arguments, file, content, output, stopped_run, tmp_path, capsys, monkeypatch, CLI_FAST,
                  derandomize=True)  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("command", "arguments", "file", "content", "output"), FUZZED, ids=FUZZ_IDS)
def test_fuzzed_files_give_exit_2_and_one_line_or_a_result_slow(command, arguments, file, content, output, stopped_run,
                                                                tmp_path, capsys, monkeypatch):  # fmt: skip
    _fuzz_command(command, arguments, file, content, output, stopped_run, tmp_path, capsys, monkeypatch, CLI_SLOW,
                  derandomize=False)  # fmt: skip
