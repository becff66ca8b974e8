"""trail-plot on hand-written run directories: the PNG's size, seed grouping, derived actor steps, one-line errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from trail.cli.plot import main
from trail.config import config_to_yaml, load_config, validate_config
from trail.telemetry.metrics import MetricsWriter
from trail.telemetry.plotting import actor_steps_at, group_curves, load_curve, mean_curve, method_label

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
T0 = 1_700_000_000.0


def write_run(path: Path, config: dict[str, Any], returns: list[float], *, evaluated: bool = True) -> Path:
    """A run dir: config.yaml, learner rows every 10 steps (100 actor steps per learner step), an eval every 20."""
    path.mkdir(parents=True)
    (path / "config.yaml").write_text(config_to_yaml(validate_config(config)))
    with MetricsWriter(path / "metrics.jsonl") as writer:
        writer.write({"time": T0, "role": "actor", "actor_id": 0, "actor_steps": 0, "learner_step": 0})
        for step in range(10, 20 * len(returns) + 1, 10):
            writer.write({"time": T0 + step, "role": "learner", "learner_step": step, "actor_steps": 100 * step})
        for i, value in enumerate(returns if evaluated else []):
            step = 20 * i
            row = {"time": T0 + step + 1, "role": "evaluator", "learner_step": step, "eval_return": value,
                   "eval_success": value / 100, "eval_success_stderr": 0.0, "eval_episodes": 10, "param_version": i,
                   "d_train_demos": None, "d_holdout_demos": None, "d_agent": None}  # fmt: skip
            writer.write(row)
    return path


def config(method: str, seed: int, **sections: dict[str, Any]) -> dict[str, Any]:
    return {"env": {"task": "jaco/lift"}, "learner": {"method": method}, "launch": {"seed": seed}, **sections}


@pytest.fixture
def runs(tmp_path: Path) -> list[Path]:
    """Two seeds of trail (returns 0..40 and 10..50, 5 evaluations) and one of gail."""
    return [
        write_run(tmp_path / "trail_0", config("trail", 0), [0, 10, 20, 30, 40]),
        write_run(tmp_path / "trail_1", config("trail", 1), [10, 20, 30, 40, 50]),
        write_run(tmp_path / "gail_0", config("gail", 0, actor={"early_stopping": "none"}), [5, 5, 5]),
    ]


def one_line_error(capsys: pytest.CaptureFixture[str], code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("trail-plot: error: ") and err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def test_writes_a_png_of_exactly_the_requested_size(runs, tmp_path, capsys):
    out = tmp_path / "curves.png"
    assert main([*map(str, runs), "--out", str(out), "--size", "1234x567"]) == 0
    assert Image.open(out).size == (1234, 567)
    assert "2 curve(s) from 3 run(s)" in capsys.readouterr().out
    default = tmp_path / "default.png"
    assert main([*map(str, runs), "--out", str(default), "--metric", "eval_success"]) == 0
    assert Image.open(default).size == (1400, 500)
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".png") == ["curves.png", "default.png"]


def test_seeds_of_one_method_form_one_curve_whose_mean_is_the_seeds_mean(runs):
    groups = group_curves([load_curve(run) for run in runs])
    assert list(groups) == [("jaco/lift", "gail"), ("jaco/lift", "trail")]
    trail = groups[("jaco/lift", "trail")]
    assert sorted(curve.seed for curve in trail) == [0, 1]
    mean = mean_curve([curve.actor_steps for curve in trail], [curve.y for curve in trail])
    # Evaluations at learner steps 0..80 sit at actor steps 0..8000; halfway, 4000, the seeds have 20 and 30.
    assert mean.x[0] == 0 and mean.x[-1] == 8000
    assert np.interp(4000, mean.x, mean.mean) == pytest.approx(25.0)
    assert np.interp(4000, mean.x, mean.low) == pytest.approx(20.0)
    assert np.interp(4000, mean.x, mean.high) == pytest.approx(30.0)


def test_mean_curve_spans_only_the_range_every_seed_covers():
    mean = mean_curve([np.array([0.0, 10.0]), np.array([4.0, 20.0])], [np.array([0.0, 10.0]), np.array([4.0, 4.0])])
    assert (mean.x[0], mean.x[-1]) == (4.0, 10.0)
    assert mean.mean[0] == pytest.approx(4.0) and mean.mean[-1] == pytest.approx(7.0)


def test_actor_steps_at_an_evaluation_come_from_the_learner_rows():
    rows = [{"role": "learner", "learner_step": 10, "actor_steps": 500},
            {"role": "learner", "learner_step": 20, "actor_steps": 700}]  # fmt: skip
    got = actor_steps_at(rows, np.array([5.0, 10.0, 15.0, 20.0, 30.0]))
    assert got.tolist() == [0.0, 500.0, 600.0, 700.0, 700.0]  # 0 before the first row, linear between rows


def test_a_curve_has_wall_seconds_since_the_first_row_and_derived_actor_steps(runs):
    curve = load_curve(runs[0])
    assert curve.wall_seconds.tolist() == [1.0, 21.0, 41.0, 61.0, 81.0]
    assert curve.actor_steps.tolist() == [0.0, 2000.0, 4000.0, 6000.0, 8000.0]
    assert curve.y.tolist() == [0, 10, 20, 30, 40] and curve.label == "trail" and curve.task == "jaco/lift"


@pytest.mark.parametrize(
    ("file", "label"),
    [("trail", "trail"), ("trail_random", "trail_random"), ("gail", "gail"), ("gail_aes", "gail_aes"),
     ("gail_spectral", "gail_spectral"), ("d4pgfd", "d4pgfd"), ("bc", "bc"), ("oracle", "oracle")],
)  # fmt: skip
def test_method_label_names_each_method_config_as_its_file(file, label):
    assert method_label(load_config(CONFIGS / f"{file}.yaml")) == label


def test_method_label_marks_discriminator_settings_that_differ_from_the_method_config():
    assert method_label(validate_config(config("gail", 0, actor={"early_stopping": "none"}))) == "gail"
    assert method_label(validate_config(config("gail", 0, actor={"early_stopping": "adaptive"}))) == "gail_aes"
    assert method_label(validate_config(config("trail", 0, actor={"early_stopping": "none"}))) == "trail_no_aes"
    assert method_label(validate_config(config("d4pgfd", 0, actor={"early_stopping": "adaptive"}))) == "d4pgfd"


def test_a_missing_metrics_file_is_a_one_line_error_and_writes_nothing(runs, tmp_path, capsys):
    (runs[1] / "metrics.jsonl").unlink()
    out = tmp_path / "curves.png"
    one_line_error(capsys, main([*map(str, runs), "--out", str(out)]), f"{runs[1]}/metrics.jsonl does not exist")
    assert not out.exists()


def test_a_run_without_evaluations_is_a_one_line_error_and_writes_nothing(tmp_path, capsys):
    run = write_run(tmp_path / "fresh", config("trail", 0), [0, 10], evaluated=False)
    out = tmp_path / "curves.png"
    code = main([str(run), "--out", str(out)])
    one_line_error(capsys, code, f"{run}/metrics.jsonl has no evaluator rows with eval_return")
    assert not out.exists()


def test_a_missing_run_dir_or_config_is_a_one_line_error_and_writes_nothing(runs, tmp_path, capsys):
    out = tmp_path / "curves.png"
    one_line_error(capsys, main([str(runs[0]), str(tmp_path / "nope"), "--out", str(out)]), f"{tmp_path / 'nope'}")
    (runs[0] / "config.yaml").unlink()
    one_line_error(capsys, main([str(runs[0]), "--out", str(out)]), f"{runs[0]} is not a run directory")
    assert not out.exists()


@pytest.mark.parametrize("size", ["1400", "0x500", "axb", "1400x50"])
def test_a_bad_size_or_out_directory_is_a_one_line_error(runs, tmp_path, capsys, size):
    one_line_error(capsys, main([str(runs[0]), "--out", str(tmp_path / "c.png"), "--size", size]), "--size")
    one_line_error(capsys, main([str(runs[0]), "--out", str(tmp_path / "no" / "c.png")]), f"{tmp_path / 'no'}")
    assert not any(p.suffix == ".png" for p in tmp_path.rglob("*"))


def test_an_existing_out_is_kept_unless_force(runs, tmp_path, capsys):
    out = tmp_path / "curves.png"
    out.write_bytes(b"keep me")
    one_line_error(capsys, main([str(runs[0]), "--out", str(out)]), "already exists")
    assert out.read_bytes() == b"keep me"
    assert main([str(runs[0]), "--out", str(out), "--force", "--size", "600x400"]) == 0
    assert Image.open(out).size == (600, 400)
