"""trail-experiment end to end: a matrix cell runs, stops on Ctrl-C, resumes, is skipped once finished, reports."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from trail.cli.experiment import main
from trail.telemetry.metrics import read_metrics

ROOT = Path(__file__).resolve().parents[2]


def write_spec(path: Path, **changes) -> Path:
    spec = {
        "tasks": ["jaco/lift"],
        "methods": {"trail": {"config": str(ROOT / "configs" / "ci.yaml")}},
        "seeds": 1,
        "budget": "120steps",  # ends on its steps: no wall limit decides it on a slow machine
    } | changes
    path.write_text(yaml.safe_dump(spec))
    return path


def experiment(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "trail.cli.experiment", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip


def one_line_error(capsys: pytest.CaptureFixture[str], code: int, needle: str) -> None:
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("trail-experiment: error: ") and err.count("\n") == 1, err
    assert needle in err, err


def test_usage_errors_are_one_line_and_leave_the_directory_alone(tmp_path, capsys):
    one_line_error(capsys, main(["--tasks", "jaco/lift"]), "expected --out DIR")
    one_line_error(capsys, main(["--report", str(tmp_path)]), "holds no experiment.yaml")
    one_line_error(capsys, main(["--spec", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)]), "does not exist")
    spec = str(write_spec(tmp_path / "s.yaml"))
    one_line_error(capsys, main(["--spec", spec, "--out", str(tmp_path / "o"), "--address", "auto"]),
                   "--address auto with backend local: expected --backend ray")  # fmt: skip
    out = tmp_path / "exp"
    out.mkdir()
    stored = write_spec(out / "experiment.yaml").read_text()
    one_line_error(capsys, main(["--out", str(out), "--seeds", "2"]), "seeds differ")
    assert (out / "experiment.yaml").read_text() == stored and sorted(p.name for p in out.iterdir()) == [
        "experiment.yaml"
    ]


@pytest.mark.slow  # in .ci/run's slow step: the fast suite stays under 10 min on 2 cores
def test_a_matrix_cell_runs_resumes_after_ctrl_c_is_skipped_when_done_and_is_reported(tmp_path):
    spec, out = write_spec(tmp_path / "spec.yaml"), tmp_path / "exp"
    run = out / "jaco" / "lift" / "trail" / "seed0"
    archive = ["--archive", str(tmp_path / "archive")]
    first = experiment("--spec", str(spec), "--out", str(out), *archive)
    deadline = time.monotonic() + 900  # a hang guard
    while not any(r.get("learner_step", 0) >= 10 for r in _rows(run, "learner")):
        assert first.poll() is None, first.communicate()[0]
        assert time.monotonic() < deadline, "no learner steps within 900 s"
        time.sleep(0.2)
    first.send_signal(signal.SIGINT)
    output = first.communicate(timeout=600)[0]
    assert first.returncode == 130, output
    assert "resumes on the next run" in output
    end = json.loads((run / "run.json").read_text())["end"]
    assert end["complete"] is False and end["reason"] == "SIGINT received"
    stopped_at = _rows(run, "learner")[-1]["learner_step"]
    assert stopped_at < 120

    again = experiment("--out", str(out), *archive)  # the stored spec: no matrix flags needed to resume
    output = again.communicate(timeout=1200)[0]
    assert again.returncode == 0, output
    assert "jaco/lift trail seed0: resumed" in output and "finished in" in output
    state = json.loads((run / "run.json").read_text())
    assert state["end"]["complete"] is True and state["end"]["reason"] == "reached launch.max_learner_steps = 120"
    steps = [r["learner_step"] for r in _rows(run, "learner")]
    assert steps[-1] == 120 and min(s for s in steps if s > stopped_at) <= stopped_at + 10  # continued, not restarted
    report = (out / "report.md").read_text()
    assert "| jaco/lift | trail |" in report and "| 1/1 |" in report
    assert (out / "curves-jaco-lift.png").stat().st_size > 0
    assert (out / "demos").is_dir() and not (run / "demos").exists()  # demos recorded once, shared

    assert (tmp_path / "archive" / "runs" / "jaco" / "lift" / "trail" / "seed0.json").is_file()
    third = experiment("--out", str(out), *archive)
    output = third.communicate(timeout=600)[0]
    assert third.returncode == 0 and "jaco/lift trail seed0: finished in the archive" in output, output


def _rows(run: Path, role: str) -> list[dict]:
    path = run / "metrics.jsonl"
    return read_metrics(path, role) if path.is_file() else []


def test_set_flags_go_after_a_specs_config_sections(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", set={"replay": {"demo_episodes": 5, "n_step": 5}})
    code = main(["--spec", str(spec), "--out", str(tmp_path / "o"), "--set", "replay.demo_episodes=10", "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "--set replay.demo_episodes=5 --set replay.n_step=5 --set replay.demo_episodes=10" in out
