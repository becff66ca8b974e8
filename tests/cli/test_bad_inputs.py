"""Bad input to the commands: exit 2, one line naming the value and what was expected, nothing on disk changed."""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from trail.cli.demos import main as demos_main
from trail.cli.experiment import main as experiment_main
from trail.cli.launch import main as launch_main

ROOT = Path(__file__).resolve().parents[2]
CI = str(ROOT / "configs" / "ci.yaml")
SPEC = str(ROOT / "configs" / "experiments" / "diagnostic_calibration.yaml")
COMMANDS: dict[str, Callable[[Sequence[str]], int]] = {
    "trail-launch": launch_main,
    "trail-demos": demos_main,
    "trail-experiment": experiment_main,
}

# (command, arguments with {tmp} for the test's directory, what the one line must name)
CASES = [
    ("trail-launch", ["--set", "env.task=jaco/lfit", "--run-dir", "{tmp}/run"], "'jaco/lfit'"),
    ("trail-launch", ["--set", "env.variant.distractorz=2", "--run-dir", "{tmp}/run"], "'distractorz'"),
    ("trail-launch", ["--set", "env.variant.distractors=99", "--run-dir", "{tmp}/run"], "distractors=99"),
    ("trail-launch", ["--set", "env.variant.appearance=purple", "--run-dir", "{tmp}/run"], "'purple'"),
    ("trail-launch", ["--set", "learner.learning_rate=.inf", "--run-dir", "{tmp}/run"], "learner.learning_rate"),
    ("trail-launch", ["--set", "learner.v_min=.nan", "--run-dir", "{tmp}/run"], "learner.v_min"),
    ("trail-launch", ["--set", "replay.samples_per_insert=.inf", "--run-dir", "{tmp}/run"], "samples_per_insert"),
    ("trail-launch", ["--config", "{tmp}", "--run-dir", "{tmp}/run"], "is a directory"),
    ("trail-launch", ["--config", CI, "--run-dir", "/proc/x"], "/proc/x"),
    ("trail-launch", ["--config", CI, "--run-dir", "{tmp}/notes.txt/run"], "notes.txt"),
    ("trail-demos", ["--task", "jaco/reach", "--episodes", "1", "--out", "/proc/x"], "/proc"),
    ("trail-demos", ["--task", "jaco/reach", "--episodes", "1", "--out", "{tmp}/notes.txt"], "is a file"),
    ("trail-experiment", ["--spec", SPEC, "--set", "env.task=jaco/lfit", "--out", "{tmp}/x"], "env.task=jaco/lfit"),
]


def _snapshot(root: Path) -> dict[str, str]:
    files = (path for path in root.rglob("*") if path.is_file())
    return {str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest() for path in files}


@pytest.mark.parametrize(("command", "arguments", "named"), CASES, ids=[" ".join(c[1][:2]) for c in CASES])
def test_bad_input_is_one_line_and_exit_2_with_nothing_written(command, arguments, named, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("keep me")
    before = _snapshot(tmp_path)
    code = COMMANDS[command]([arg.replace("{tmp}", str(tmp_path)) for arg in arguments])
    error = capsys.readouterr().err
    assert code == 2, error
    assert error.startswith(f"{command}: error: ") and error.count("\n") == 1, error
    assert named in error, error
    assert _snapshot(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
