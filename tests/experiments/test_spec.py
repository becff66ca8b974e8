"""Matrix specs: budgets, seeds, method lookup, one-line errors, and the YAML round trip an experiment stores."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from trail.config import load_config
from trail.experiments.spec import (
    UNLIMITED_WALL_SECONDS,
    Budget,
    SpecError,
    build_spec,
    config_dirs,
    parse_budget,
    parse_seeds,
    read_spec_file,
)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.parametrize(
    ("text", "budget"),
    [
        ("2h", Budget(7200.0)),
        ("30m", Budget(1800.0)),
        ("1h30m", Budget(5400.0)),
        ("600s", Budget(600.0)),
        ("90", Budget(90.0)),
        ("20000steps", Budget(None, 20000)),
        ("20000steps,30m", Budget(1800.0, 20000)),
    ],
)
def test_budgets_parse_to_seconds_and_learner_steps(text, budget):
    assert parse_budget(text) == budget


@pytest.mark.parametrize("text", ["", "2x", "h", "0s", "-5m", "12 parsecs"])
def test_bad_budgets_are_one_line_errors(text):
    with pytest.raises(SpecError, match="budget") as error:
        parse_budget(text)
    assert "\n" not in str(error.value)


def test_seeds_are_a_count_or_a_list():
    assert parse_seeds(3) == (0, 1, 2) and parse_seeds("2") == (0, 1) and parse_seeds([4, 7]) == (4, 7)
    for bad in (0, True, [1, 1], [-1], "x", []):
        with pytest.raises(SpecError, match="seeds"):
            parse_seeds(bad)


def spec_data(**changes):
    return {"tasks": "jaco/lift", "methods": "trail,gail", "seeds": 2, "budget": "1h"} | changes


def test_a_spec_from_flags_names_each_run_folder_and_its_overrides(tmp_path):
    spec = build_spec(spec_data(set=["learner.batch_size=64"]), config_dirs())
    runs = spec.runs(tmp_path)
    assert [r.path.relative_to(tmp_path).as_posix() for r in runs] == [
        "jaco/lift/trail/seed0", "jaco/lift/trail/seed1", "jaco/lift/gail/seed0", "jaco/lift/gail/seed1",
    ]  # fmt: skip
    assert spec.methods[0].config == (CONFIGS / "trail.yaml").resolve()
    overrides = spec.run_overrides(runs[1])
    # The spec's overrides come first so that task, seed and budget always win.
    assert overrides[0] == "learner.batch_size=64"
    assert overrides[1:] == ["env.task=jaco/lift", "launch.seed=1", "learner.seed=1", "launch.max_wall_seconds=3600.0"]


def test_a_steps_budget_sets_learner_steps_and_an_unbinding_wall_limit(tmp_path):
    spec = build_spec(spec_data(budget="500steps"), config_dirs())
    overrides = spec.run_overrides(spec.runs(tmp_path)[0])
    assert "launch.max_learner_steps=500" in overrides
    assert f"launch.max_wall_seconds={UNLIMITED_WALL_SECONDS:.1f}" in overrides


def test_methods_may_be_ablations_of_one_config_and_round_trip_through_yaml(tmp_path):
    specs = tmp_path / "configs" / "experiments"
    specs.mkdir(parents=True)
    (tmp_path / "configs" / "mine.yaml").write_text("learner:\n  method: gail\n")
    file = specs / "ablation.yaml"
    file.write_text(
        yaml.safe_dump(
            {
                "tasks": ["jaco/lift"],
                "methods": {"k1": {"config": "mine", "set": ["replay.constraint_frames=1"]}, "plain": "mine.yaml"},
                "seeds": [3],
                "budget": "10m",
                "set": ["env.image_size=32"],
            }
        )
    )
    spec = build_spec(read_spec_file(file), config_dirs([specs, specs.parent]))
    assert [m.name for m in spec.methods] == ["k1", "plain"]
    assert spec.methods[0].config == (tmp_path / "configs" / "mine.yaml").resolve()
    assert spec.methods[0].overrides == ("replay.constraint_frames=1",) and spec.seeds == (3,)
    again = build_spec(yaml.safe_load(spec.to_yaml()), config_dirs())
    assert again == spec


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"tasks": "jaco/nope"}, "unknown task 'jaco/nope'"),
        ({"methods": "nope"}, "method config 'nope' not found"),
        ({"methods": {"a/b": "trail"}}, "method name 'a/b'"),
        ({"budget": None}, "no budget"),
        ({"parallel": 0}, "parallel = 0"),
        ({"backend": "slurm"}, "backend = 'slurm'"),
        ({"colour": "red"}, "unknown experiment key 'colour'"),
        ({"set": ["learner.batch_size"]}, "section.key=value"),
    ],
)
def test_bad_specs_are_one_line_errors_naming_the_value(changes, needle):
    with pytest.raises(SpecError) as error:
        build_spec(spec_data(**changes), config_dirs())
    assert needle in str(error.value) and "\n" not in str(error.value)


def test_every_committed_experiment_spec_builds():
    files = sorted((CONFIGS / "experiments").glob("*.yaml"))
    assert files, "configs/experiments/ has no specs"
    for file in files:
        spec = build_spec(read_spec_file(file), config_dirs([file.parent, file.parent.parent]))
        assert spec.runs(Path("/tmp/x")), file


def _diagnostic(name: str):
    path = CONFIGS / "experiments" / f"{name}.yaml"
    spec = build_spec({**read_spec_file(path), "name": name}, config_dirs([path.parent, path.parent.parent]))
    return {run.method.name: load_config(run.method.config, spec.run_overrides(run)) for run in spec.runs(Path("/x"))}


def test_the_diagnostics_controls_and_arms_differ_only_where_they_should():
    calibration, matrix = _diagnostic("diagnostic_calibration"), _diagnostic("diagnostic_features")
    # The negative control is GAIL+AES at GAIL's own reward scale whose D can read nothing but the colour.
    negative = calibration["gail_aes_colour_only"]
    assert negative.learner.method == "gail" and negative.actor.early_stopping == "adaptive"
    assert negative.discriminator.feature_keys == ("body_appearance",) and negative.learner.reward_clip == "support"
    assert negative.replay.demo_variant != negative.env.variant  # the bodies differ, so the colour is there
    positive = calibration["gail_aes_clean"]
    assert positive.env.variant.get("appearance") is None and positive.discriminator.feature_keys == ("prop_offsets",)
    # GAIL+AES and TRAIL differ only in the constraining sets: the same D, regulariser, reward rule, budget, demos.
    for name in ("trail_random", "trail_early"):
        trail, gail_aes = matrix[name].model_dump(), matrix["gail_aes"].model_dump()
        for section in ("env", "discriminator", "actor", "eval"):
            assert trail[section] == gail_aes[section], (name, section)
        assert {k: v for k, v in trail["learner"].items() if k != "method"} == {
            k: v for k, v in gail_aes["learner"].items() if k != "method"}  # fmt: skip
        assert trail["launch"]["max_learner_steps"] == gail_aes["launch"]["max_learner_steps"]
    assert matrix["trail_early"].replay.constraint_frames == 2  # 5% of the 50 steps
    assert matrix["trail_random"].replay.constraint_source == "random"
