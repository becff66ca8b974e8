"""The experiment archive: records of finished runs, known by config digest, from which a report is rebuilt alone."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from tests.experiments.fakes import CONFIGS, write_run
from trail.cli.experiment import main
from trail.config import load_config
from trail.experiments.archive import Archive, config_digest
from trail.experiments.report import planned_digest, write_report
from trail.experiments.runner import plan_run
from trail.experiments.spec import SpecError, build_spec, config_dirs, read_spec_file
from trail.launch.rundir import RunDir


def test_the_digest_ignores_the_wall_safety_the_demo_paths_and_the_recording_but_not_what_is_measured():
    base = load_config(CONFIGS / "gail.yaml")
    same = load_config(CONFIGS / "gail.yaml", ["launch.max_wall_seconds=99", "replay.demos=/elsewhere/d",
                                               "rerun.record=false"])  # fmt: skip
    assert config_digest(same) == config_digest(base)
    on_ray = load_config(CONFIGS / "gail.yaml", ["launch.backend=ray", "launch.ray_address=10.0.0.1:6379",
                                                 "launch.actor_cpus=0.1", "launch.learner_cpus=0.9",
                                                 "learner.threads=1"])  # fmt: skip
    assert config_digest(on_ray) == config_digest(base)  # a matrix cell run on Ray is the local run's record
    for change in ("learner.seed=1", "discriminator.learning_rate=3e-4", "launch.max_learner_steps=5",
                   "replay.demo_episodes=5"):  # fmt: skip
        assert config_digest(load_config(CONFIGS / "gail.yaml", [change])) != config_digest(base), change


def _spec(**extra):
    data = {"name": "mine", "tasks": "jaco/reach", "methods": "trail,gail_aes", "seeds": 2, "budget": "80steps",
            **extra}  # fmt: skip
    return build_spec(data, config_dirs())


def _write_runs(spec, out: Path, demos: str) -> None:
    for run in spec.runs(out):
        final = 0.9 if run.method.name == "trail" else 0.1 * (run.seed + 1)
        write_run(run.path, f"{run.method.name}.yaml", [0.0, 0.5, final, final], 0.1, [11, 12, 30], demos,
                  spec.run_overrides(run), colour=2.0 if run.method.name == "trail" else None)  # fmt: skip


def _tables(report: str) -> list[str]:
    """The report's table rows, less the line that says when and where it was written."""
    return [line for line in report.splitlines() if line.startswith("| ")]


def test_a_report_rebuilt_from_the_archive_alone_equals_the_one_from_the_runs(tmp_path, demos):
    spec, archive = _spec(), Archive(tmp_path / "results" / "mine")
    _write_runs(spec, tmp_path / "runs", demos)
    from_runs = write_report(spec, tmp_path / "runs", archive).read_text()
    assert sorted(p.name for p in (archive.root / "runs" / "jaco/reach" / "trail").iterdir()) == [
        "seed0.json", "seed1.json"]  # fmt: skip
    record = json.loads(archive.path(spec.runs(tmp_path)[0]).read_text())
    assert record["summary"]["final_success"] == pytest.approx((0.5 + 0.9 + 0.9) / 3)
    assert record["end"]["learner_step"] == 80 and len(record["summary"]["evaluations"]) == 4
    assert record["config_digest"] == config_digest(RunDir(spec.runs(tmp_path / "runs")[0].path).read_config())
    # A clone with the archive and nothing else: the same tables and figures.
    from_archive = write_report(spec, archive.root, archive).read_text()
    assert _tables(from_archive) == _tables(from_runs) and len(_tables(from_runs)) > 10
    assert "| jaco/reach | trail | 0 | 2.000 | 4.000 | 0.200 | 0.750 |" in from_archive  # issue 40's figures kept
    assert record["holdout_reliance"] is None  # one body for demos and agent: nothing to compare
    assert (archive.root / "curves-jaco-reach.png").is_file()
    figures = json.loads((archive.root / "report.json").read_text())
    seeds = figures["tasks"]["jaco/reach"]["gail_aes"]["seeds"]
    assert [s["final_success"] for s in seeds] == pytest.approx([(0.5 + 0.2) / 3, (0.5 + 0.4) / 3])


def test_a_record_at_another_digest_is_not_used(tmp_path, demos):
    spec, archive = _spec(), Archive(tmp_path / "archive")
    _write_runs(spec, tmp_path / "runs", demos)
    write_report(spec, tmp_path / "runs", archive)
    changed = _spec(set=["learner.batch_size=64"])
    report = write_report(changed, tmp_path / "elsewhere", archive).read_text()
    assert "| jaco/reach | trail | – | – | – | – | 0/2 |" in report


def test_a_run_the_archive_holds_is_skipped_wherever_it_ran_and_a_changed_one_is_not(tmp_path, demos):
    spec, archive = _spec(), Archive(tmp_path / "archive")
    _write_runs(spec, tmp_path / "runs", demos)
    write_report(spec, tmp_path / "runs", archive)
    plans = [plan_run(spec, run, archive) for run in spec.runs(tmp_path / "fresh")]
    assert [(p.action, p.archived) for p in plans] == [("skip", True)] * 4
    changed = _spec(set=["learner.batch_size=64"])
    assert {plan_run(changed, run, archive).action for run in changed.runs(tmp_path / "fresh")} == {"start"}


def test_a_run_its_wall_safety_stopped_short_of_its_steps_starts_again(tmp_path, demos):
    spec = _spec(budget="100steps,1h")
    run = spec.runs(tmp_path)[0]
    write_run(run.path, "trail.yaml", [0.0, 0.5, 0.9, 0.9], 0.1, [11], demos, spec.run_overrides(run))
    state = RunDir(run.path).read_state()
    RunDir(run.path).write_state({**state, "end": {**state["end"], "reason": "reached launch.max_wall_seconds = 3600"}})
    assert plan_run(spec, run).action == "start"  # 80 of 100 steps: incomplete, not reported with fewer
    assert plan_run(_spec(budget="80steps,1h"), run).action == "skip"


def test_report_on_an_archive_directory_rebuilds_it(tmp_path, demos, capsys, monkeypatch):
    spec = _spec()
    _write_runs(spec, tmp_path / "runs", demos)
    root = tmp_path / "results" / "mine"
    write_report(spec, tmp_path / "runs", Archive(root))
    (root / "experiment.yaml").write_text(spec.to_yaml())
    monkeypatch.chdir(tmp_path / "runs")  # no results/ here: the archive is the --report directory itself
    assert main(["--report", str(root)]) == 0
    assert capsys.readouterr().out == f"wrote {root / 'report.md'}\n"
    assert "| jaco/reach | trail | 0.77 ± 0.00 (n=2) |" in (root / "report.md").read_text()


def test_a_spec_method_may_have_its_own_budget_and_seeds(tmp_path):
    spec = build_spec({"tasks": "jaco/reach", "seeds": 2, "budget": "40000steps,30m", "methods": {
        "long": {"config": "gail_aes", "budget": "60000steps,50m"}, "once": {"config": "bc", "seeds": 1},
        "plain": "gail"}}, config_dirs())  # fmt: skip
    runs = spec.runs(tmp_path)
    assert [(r.method.name, r.seed) for r in runs] == [("long", 0), ("long", 1), ("once", 0), ("plain", 0),
                                                      ("plain", 1)]  # fmt: skip
    assert "launch.max_learner_steps=60000" in spec.run_overrides(runs[0])
    assert "launch.max_learner_steps=40000" in spec.run_overrides(runs[2])
    again = build_spec(__import__("yaml").safe_load(spec.to_yaml()), config_dirs())
    assert again.methods == spec.methods and again.budget == spec.budget


def test_methods_with_a_spec_pick_a_part_of_its_matrix(tmp_path, capsys):
    spec = CONFIGS / "experiments" / "diagnostic_calibration.yaml"
    args = ["--spec", str(spec), "--out", str(tmp_path), "--archive", str(tmp_path / "archive"), "--dry-run"]
    assert main([*args, "--methods", "gail_aes_clean"]) == 0  # an empty archive: the repository's holds these
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "jaco/reach gail_aes_clean seed0",
        "jaco/reach gail_aes_clean seed1",
    ]
    assert all("launch.max_learner_steps=60000" in line for line in lines)
    assert main([*args, "--methods", "nope"]) == 2
    assert "expected names of" in capsys.readouterr().err


def test_git_keeps_an_archives_records_and_ignores_a_top_level_runs_directory():
    root = CONFIGS.parent
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    paths = ["results/diagnostic_features/runs/jaco/reach/gail/seed0.json", "runs/calibration/experiment.yaml"]
    done = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=root, capture_output=True, text=True)
    assert done.stdout.split() == ["runs/calibration/experiment.yaml"], done.stdout + done.stderr


RESULTS = CONFIGS.parent / "results"
# A machine's absolute path: what a clone elsewhere does not have.
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:work|root|home|tmp|Users|mnt|opt|var|srv)/")


def test_nothing_committed_under_results_names_a_machines_absolute_path():
    found = [f"{path.relative_to(RESULTS)}: {match.group(0)}"
             for path in sorted(RESULTS.rglob("*")) if path.suffix in (".json", ".yaml", ".md")
             for match in [MACHINE_PATH.search(path.read_text())] if match]  # fmt: skip
    assert found == []


def test_an_experiment_records_a_repository_config_by_name_and_finds_one_recorded_elsewhere(tmp_path):
    spec = build_spec({"tasks": "jaco/reach", "methods": "trail,gail", "seeds": 1, "budget": "10steps"}, config_dirs())
    written = yaml.safe_load(spec.to_yaml())
    assert [m["config"] for m in written["methods"].values()] == ["trail.yaml", "gail.yaml"]
    # An archive written before, on a machine whose checkout was /elsewhere: its configs are found by name.
    moved = build_spec({**written, "methods": {"gail": {"config": "/elsewhere/checkout/configs/gail.yaml"}}},
                       config_dirs([tmp_path]))  # fmt: skip
    assert moved.methods[0].config == (CONFIGS / "gail.yaml").resolve()
    with pytest.raises(SpecError, match=re.escape("'/elsewhere/nothing.yaml' not found")):
        build_spec({**written, "methods": {"x": {"config": "/elsewhere/nothing.yaml"}}}, config_dirs([tmp_path]))


@pytest.mark.parametrize("name", sorted(p.parent.name for p in RESULTS.glob("*/experiment.yaml")))
def test_every_committed_archive_rebuilds_its_report_byte_identical_from_a_copy_at_another_path(
    name, tmp_path, monkeypatch
):
    copy = tmp_path / "a" / "copy"
    shutil.copytree(RESULTS / name, copy)
    monkeypatch.chdir(tmp_path)  # not the checkout: configs are found beside the package
    assert main(["--report", str(copy)]) == 0
    assert (copy / "report.json").read_bytes() == (RESULTS / name / "report.json").read_bytes()
    tables = [line for line in (copy / "report.md").read_text().splitlines() if line.startswith("| ")]
    assert tables == [line for line in (RESULTS / name / "report.md").read_text().splitlines() if line.startswith("| ")]


def test_gails_digest_is_as_archived_and_trails_changed_with_its_constraining_sets():
    """Issue 40 changed what TRAIL's sets hold under the same config, and nothing of GAIL's: an archived GAIL
    run is still this config's, a TRAIL one is not taken for a run of today's code (its report still shows it)."""
    spec = build_spec(read_spec_file(RESULTS / "diagnostic_features" / "experiment.yaml"),
                      config_dirs([RESULTS / "diagnostic_features"]))  # fmt: skip
    archive = Archive(RESULTS / "diagnostic_features")
    for run in spec.runs(RESULTS / "diagnostic_features"):
        archived = archive.get(run)
        assert archived is not None
        same = planned_digest(spec, run) == archived.config_digest
        assert same == (run.method.name in ("gail", "gail_aes")), run
