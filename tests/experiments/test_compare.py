"""Reproducing a published matrix: --fresh runs it without its archive, --compare sets the rerun beside it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.experiments.fakes import write_run
from trail.cli.experiment import main
from trail.experiments.archive import Archive
from trail.experiments.report import write_report
from trail.experiments.spec import build_spec, config_dirs

SPEC = {"name": "mine", "tasks": "jaco/reach", "methods": "trail,gail_aes", "seeds": 2, "budget": "80steps"}


def _publish(root: Path, demos: str) -> Archive:
    """An archive as a finished matrix leaves it: trail at 0.77 on both seeds, gail_aes at 0.23 and 0.30."""
    spec, archive = build_spec(SPEC, config_dirs()), Archive(root / "results" / "mine")
    for run in spec.runs(root / "published"):
        final = 0.9 if run.method.name == "trail" else 0.1 * (run.seed + 1)
        write_run(run.path, f"{run.method.name}.yaml", [0.0, 0.5, final, final], 0.1, [11], demos,
                  spec.run_overrides(run))  # fmt: skip
    write_report(spec, root / "published", archive)
    (archive.root / "experiment.yaml").write_text(spec.to_yaml())
    return archive


def test_fresh_starts_every_run_the_archive_holds_and_leaves_the_archive_as_it_was(tmp_path, demos, monkeypatch,
                                                                                   capsys):  # fmt: skip
    archive = _publish(tmp_path, demos)
    spec_file = tmp_path / "mine.yaml"
    spec_file.write_text(json.dumps(SPEC))
    before = {p: p.read_bytes() for p in archive.root.rglob("*") if p.is_file()}
    monkeypatch.chdir(tmp_path)  # results/mine is the default archive of the spec named mine
    assert main(["--spec", str(spec_file), "--out", "plain", "--dry-run"]) == 0
    assert capsys.readouterr().out.count("skip (in the archive)") == 4
    assert main(["--spec", str(spec_file), "--out", "again", "--fresh", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and all(": start " in line for line in lines)
    assert {p: p.read_bytes() for p in archive.root.rglob("*") if p.is_file()} == before
    assert main(["--spec", str(spec_file), "--out", "again", "--fresh", "--archive", "elsewhere"]) == 2
    assert "--fresh reads and writes no archive" in capsys.readouterr().err


def test_compare_sets_each_rerun_beside_its_published_seed_and_the_arms_spread(tmp_path, demos, capsys):
    archive = _publish(tmp_path, demos)
    spec = build_spec({**SPEC, "methods": "gail_aes"}, config_dirs())
    out = tmp_path / "rerun"
    finals = {0: 0.25, 1: 0.2}  # seed 0 ends 0.10 above its published 0.23, seed 1 as published
    for run in spec.runs(out):
        write_run(run.path, "gail_aes.yaml", [0.0, 0.5, finals[run.seed], finals[run.seed]], 0.1, [11], demos,
                  spec.run_overrides(run))  # fmt: skip
    (out / "experiment.yaml").write_text(spec.to_yaml())
    assert main(["--compare", str(out), "--archive", str(archive.root)]) == 0
    printed = capsys.readouterr().out
    rows = json.loads((out / "compare.json").read_text())["rows"]
    assert [(r["method"], r["seed"]) for r in rows] == [("gail_aes", 0), ("gail_aes", 1)]
    first, second = rows
    assert first["published"] == pytest.approx(0.7 / 3) and first["rerun"] == pytest.approx(1.0 / 3)
    assert first["spread"] == pytest.approx([0.7 / 3, 0.9 / 3]) and first["published_seeds"] == 2
    assert first["within_spread"] is False and first["same_config"] is True  # 0.10 apart; the seeds 0.07
    assert second["difference"] == pytest.approx(0.0) and second["within_spread"] is True
    assert "| jaco/reach | gail_aes | 0 | 0.23 | 0.33 | +0.10 | 0.23–0.30 (n=2) | no |" in printed
    assert (out / "compare.md").read_text().count("| jaco/reach | gail_aes |") == 2
    assert not (out / "results").exists() and not list(archive.root.rglob("*.tmp-*"))


def test_an_arm_published_on_one_seed_is_shown_but_not_judged(tmp_path, demos, capsys):
    archive = _publish(tmp_path, demos)
    (archive.root / "runs/jaco/reach/trail/seed1.json").unlink()
    spec = build_spec({**SPEC, "methods": "trail", "seeds": 1}, config_dirs())
    out = tmp_path / "rerun"
    [run] = spec.runs(out)
    write_run(run.path, "trail.yaml", [0.0, 0.5, 0.9, 0.9], 0.1, [11], demos, spec.run_overrides(run))
    (out / "experiment.yaml").write_text(spec.to_yaml())
    assert main(["--compare", str(out), "--archive", str(archive.root)]) == 0
    [row] = json.loads((out / "compare.json").read_text())["rows"]
    assert row["difference"] == pytest.approx(0.0) and row["within_spread"] is None
    assert "not judged: 1 published seed" in capsys.readouterr().out


def test_compare_without_a_published_archive_is_refused(tmp_path, demos, capsys):
    spec = build_spec(SPEC, config_dirs())
    (tmp_path / "rerun").mkdir()
    (tmp_path / "rerun" / "experiment.yaml").write_text(spec.to_yaml())
    assert main(["--compare", str(tmp_path / "rerun"), "--archive", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "no published archive to compare with" in err and err.count("\n") == 1
