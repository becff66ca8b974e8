"""trail-track: a finished run, or every run of an experiment, sent to a tracker afterwards, once; bad input is one
line with exit code 2, a run a live launcher holds is refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.extras import reason
from trail.cli.track import main
from trail.config import load_config
from trail.launch.rundir import RunDir
from trail.synthetic import synthetic_run
from trail.tracking.forwarder import read_state

ROOT = Path(__file__).resolve().parents[2]
ARCHIVE = ROOT / "results" / "diagnostic_remedies"


def _run(path: Path) -> Path:
    RunDir(path).prepare()
    RunDir(path).write_config(load_config(ROOT / "configs" / "ci.yaml"))
    synthetic_run(path, with_media=False)
    return path


def test_an_experiment_s_runs_are_sent_once_and_sending_again_sends_nothing_new(tmp_path, capsys):
    pytest.importorskip("tensorboard", reason=reason("tensorboard"))
    runs = [_run(tmp_path / "jaco" / "reach" / "gail" / f"seed{seed}") for seed in (0, 1)]
    assert main([str(tmp_path), "--to", "tensorboard"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and all("new row(s) sent to tensorboard" in line and "a new tracker run" in line
                                   for line in lines)  # fmt: skip
    assert all((run / "tensorboard" / "learner").is_dir() and "learner" in read_state(run)["tensorboard"]["sent"]
               for run in runs)  # fmt: skip
    assert main([str(runs[0]), "--to", "tensorboard"]) == 0
    assert capsys.readouterr().out.strip() == f"{runs[0]}: nothing new sent to tensorboard (tensorboard)"


@pytest.mark.parametrize(
    ("arguments", "expected"),
    [
        (["--to", "tensorboard", "--uri", "local"], "--uri local: only --to mlflow takes a tracking URI"),
        (["--to", "mlflow", "--mode", "offline"], "--mode offline: only --to wandb takes a mode"),
        (["--to", "mlflow", "--uri", "nowhere"], "--uri 'nowhere': expected local or a tracking URI"),
        (["--to", "comet"], "argument --to: invalid choice: 'comet'"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, capsys, arguments, expected):
    assert main([str(_run(tmp_path / "run")), *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith(f"trail-track: error: {expected}") and "\n" not in error


def test_what_is_not_a_run_is_named_with_what_was_expected(tmp_path, capsys):
    assert main([str(tmp_path / "missing"), "--to", "tensorboard"]) == 2
    assert "no such directory (expected a run directory or an experiment directory)" in capsys.readouterr().err
    assert main([str(ARCHIVE), "--to", "tensorboard"]) == 2
    assert "is an experiment archive: expected --out DIR" in capsys.readouterr().err
    assert main([str(_run(tmp_path / "run")), "--to", "tensorboard", "--out", str(tmp_path / "o")]) == 2
    assert "--out " in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_an_archive_s_records_go_to_their_own_directories_under_out_and_the_archive_is_untouched(tmp_path, capsys):
    pytest.importorskip("tensorboard", reason=reason("tensorboard"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from trail.experiments.archive import record_from_json

    before = sorted((p.relative_to(ARCHIVE), p.stat().st_mtime_ns) for p in ARCHIVE.rglob("*"))
    records = sorted((ARCHIVE / "runs").rglob("seed*.json"))
    assert main([str(ARCHIVE), "--to", "tensorboard", "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(records) == 12 and all("a new tracker run" in line for line in lines)
    record = record_from_json(json.loads(records[0].read_text()), records[0])
    events = EventAccumulator(str(tmp_path / record.task / record.method / f"seed{record.seed}" / "tensorboard" /
                                  "evaluator"), size_guidance={"scalars": 0})  # fmt: skip
    events.Reload()
    expected = [(e["learner_step"], e["eval_success"]) for e in record.summary.evaluations]
    assert [(e.step, pytest.approx(e.value)) for e in events.Scalars("evaluator/eval_success")] == expected
    assert sorted((p.relative_to(ARCHIVE), p.stat().st_mtime_ns) for p in ARCHIVE.rglob("*")) == before
    assert main([str(ARCHIVE), "--to", "tensorboard", "--out", str(tmp_path)]) == 0
    assert all("nothing new" in line for line in capsys.readouterr().out.strip().splitlines())


def test_a_run_a_live_launcher_holds_is_refused_and_left_as_it_was(tmp_path, capsys):
    run = _run(tmp_path / "run")
    lock = RunDir(run).lock()  # what a live launcher holds
    try:
        assert main([str(run), "--to", "tensorboard"]) == 1
    finally:
        lock.release()
    assert "is in use by a live launcher" in capsys.readouterr().err
    assert not (run / "tensorboard").exists() and not (run / "tracking.json").exists()
