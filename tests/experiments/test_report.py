"""report.md from hand-written run directories: the numbers in its tables and the figures beside it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from tests.experiments.fakes import write_run
from trail.experiments.analysis import expert_progress, mean_std, summarize_run
from trail.experiments.report import write_report
from trail.experiments.spec import build_spec, config_dirs
from trail.launch.rundir import RunDir


def test_the_summary_counts_restarted_actors_and_averages_the_last_evaluations(tmp_path, demos):
    write_run(tmp_path / "r", "trail.yaml", [0.0, 0.5, 1.0, 0.75], gap=0.2, stops=[11, 12, 30, 13], demos=demos)
    summary = summarize_run(tmp_path / "r", complete=True)
    assert (summary.final_success, summary.best_success, len(summary.evaluations)) == (0.75, 1.0, 4)
    assert summary.episodes == 7 and summary.early_stops == 4 and summary.stop_steps == (11, 12, 13, 30)
    assert summary.stop_step_counts == {11: 1, 12: 1, 13: 1, 30: 1}
    steps, success = summary.curve("eval_success")
    assert steps.tolist() == [0, 20, 40, 60] and success.tolist() == [0.0, 0.5, 1.0, 0.75]
    assert [row["learner_step"] for row in summary.learner_curve] == list(range(10, 81, 10))
    assert summary.d_train - summary.d_holdout == pytest.approx(0.2)
    assert summary.learner_step == 80 and summary.actor_steps == 4000


def test_mean_std_is_the_sample_std_and_skips_missing_values():
    assert mean_std([0.2, 0.4, None]) == pytest.approx((0.3, float(np.std([0.2, 0.4], ddof=1)), 2))
    assert mean_std([0.5]) == (0.5, 0.0, 1) and mean_std([None]) is None


def test_expert_progress_is_zero_at_the_reset_and_grows_with_k(demos):
    progress = expert_progress(demos, (1, 5, 20))
    assert progress.episodes == 3
    assert 0.0 <= progress.approach_at[1] < progress.approach_at[5] < progress.approach_at[20] <= 1.0
    assert progress.first_success_step is not None and 1 <= progress.first_success_step < 30


def test_the_report_tables_mean_and_std_over_seeds_with_figures(tmp_path, demos):
    spec = build_spec({"tasks": "jaco/reach", "methods": "trail,gail_aes", "seeds": 2, "budget": "1h"}, config_dirs())
    final = {("trail", 0): 0.8, ("trail", 1): 1.0, ("gail_aes", 0): 0.1, ("gail_aes", 1): 0.3}
    for run in spec.runs(tmp_path):
        gap = 0.02 if run.method.name == "trail" else 0.4
        successes = [0.0, 0.5, final[(run.method.name, run.seed)], final[(run.method.name, run.seed)]]
        write_run(run.path, f"{run.method.name}.yaml", successes, gap, stops=[10, 11, 12, 40], demos=demos)
    report = write_report(spec, tmp_path).read_text()
    # Final success is the mean of the last 3 evaluations: (0.5 + 0.8 + 0.8) / 3 = 0.7 and 2.5 / 3 for trail.
    final_means = {(method, seed): (0.5 + 2 * value) / 3 for (method, seed), value in final.items()}
    trail = mean_std(final_means["trail", seed] for seed in (0, 1))
    best_std = np.std([0.8, 1.0], ddof=1)
    best = f"0.90 ± {best_std:.2f} (n=2)"
    assert f"| jaco/reach | trail | {trail[0]:.2f} ± {trail[1]:.2f} (n=2) | {best} | 80 | 4000 | 2/2 |" in report
    gail = mean_std(final_means["gail_aes", seed] for seed in (0, 1))
    assert f"| jaco/reach | gail_aes | {gail[0]:.2f} ± {gail[1]:.2f} (n=2) |" in report
    figures = json.loads((tmp_path / "report.json").read_text())
    seeds = figures["tasks"]["jaco/reach"]["trail"]["seeds"]
    assert [s["seed"] for s in seeds] == [0, 1]
    assert [s["final_success"] for s in seeds] == pytest.approx([0.7, 2.5 / 3])
    assert [s["best_success"] for s in seeds] == pytest.approx([0.8, 1.0])
    assert all(s["reliance_ratio"] is None for s in seeds)  # one body for demos and agent: nothing to compare
    assert "| jaco/reach | trail | 0.90 ± 0.00 (n=2) | 0.800 ± 0.000 (n=2) | 0.780" in report
    # The trivial state, spelled out for each run: accuracy ½, active on every step, no gap, both sets at the bound.
    for seed in (0, 1):
        assert f"| jaco/reach | trail | {seed} | 0.500 | 1.000 | 0.010 | -9.990 | -10.000 | 0.005 | – |" in report
    assert "| jaco/reach | trail | 1 | 0.83 | 1.00 | 80 | – |" in report  # every run on its own row
    assert "| 0.400 ± 0.000 (n=2) |" in report  # gail_aes's train - held-out gap
    quartiles = " / ".join(f"{q:.0f}" for q in np.percentile([10, 11, 12, 40], [25, 50, 75]))
    assert f"| jaco/reach | trail | 1 | 7 | 57% | {quartiles} | 10–40 |" in report  # 4 of 7 episodes ended by AES
    assert "| jaco/reach | 3 |" in report  # the expert progress row, from the runs' demos
    [trail_row] = [line for line in report.splitlines() if line.startswith("| trail | `trail.yaml`")]
    [gail_row] = [line for line in report.splitlines() if line.startswith("| gail_aes | `gail_aes.yaml`")]
    assert "first K = 10 frames" in trail_row and "K =" not in gail_row  # K only where early frames apply
    for name in ("curves-jaco-reach.png", "demo-scores-jaco-reach.png"):
        assert f"]({name})" in report
        with Image.open(tmp_path / name) as image:
            assert image.size[0] >= 900


def test_runs_that_measured_the_colour_effect_get_its_table_and_figures_and_older_runs_do_not(tmp_path, demos):
    spec = build_spec({"tasks": "jaco/reach", "methods": "trail,gail_aes", "seeds": 1, "budget": "1h"}, config_dirs())
    for run in spec.runs(tmp_path):  # only trail's run measured the issue-40 figures
        colour = 4.0 if run.method.name == "trail" else None
        write_run(run.path, f"{run.method.name}.yaml", [0.0, 0.5, 0.5], 0.1, stops=[12], demos=demos, colour=colour)
    report = write_report(spec, tmp_path).read_text()
    assert "## Where the colour effect sits" in report
    assert "| jaco/reach | trail | 0 | 4.000 | 8.000 | 0.400 | 0.750 | – / – |" in report
    assert "| jaco/reach | gail_aes | 0 | 4" not in report
    seeds = json.loads((tmp_path / "report.json").read_text())["tasks"]["jaco/reach"]
    trail, gail = seeds["trail"]["seeds"][0], seeds["gail_aes"]["seeds"][0]
    assert (trail["late_demos_colour_effect"], trail["holdout_late_demos_colour_effect"]) == (4.0, 8.0)
    assert trail["constraint_colour_effect"] == pytest.approx(0.4) and trail["constraint_auc"] == 0.75
    assert not {"late_demos_colour_effect", "constraint_auc", "holdout_reliance_ratio"} & set(gail)
    for run in spec.runs(tmp_path / "older"):  # runs from before issue 40: no such section at all
        write_run(run.path, f"{run.method.name}.yaml", [0.0, 0.5, 0.5], 0.1, stops=[12], demos=demos)
    assert "## Where the colour effect sits" not in write_report(spec, tmp_path / "older").read_text()


def test_a_report_of_runs_that_have_not_started_says_so(tmp_path):
    spec = build_spec({"tasks": "jaco/lift", "methods": "trail", "seeds": 3, "budget": "1h"}, config_dirs())
    report = write_report(spec, tmp_path).read_text()
    assert "| jaco/lift | trail | – | – | – | – | 0/3 |" in report
    assert "![" not in report


@pytest.mark.parametrize(("uses_bit", "expected_gap"), [(True, 1.0), (False, 0.0)])
def test_appearance_reliance_replays_demos_in_the_agent_body(tmp_path, uses_bit, expected_gap):
    """A D trained to read body_appearance scores the replayed demos like an agent; one that ignores it does not."""
    import torch

    from trail.agent.networks import discriminator_from_config
    from trail.config import validate_config
    from trail.envs import env_from_config
    from trail.experiments.analysis import appearance_reliance
    from trail.launch.rundir import ensure_demos
    from trail.learner.checkpoint import save_checkpoint

    config = validate_config({
        "env": {"task": "jaco/reach", "observation": "features", "episode_length": 20,
                "variant": {"appearance": "agent"}},
        "learner": {"method": "gail"},
        "discriminator": {"feature_keys": ["body_appearance", "prop_offsets"]},
        "replay": {"demo_variant": {"appearance": "expert"}, "demo_episodes": 2, "holdout_episodes": 0},
    })  # fmt: skip
    run = RunDir(tmp_path / "run")
    run.prepare()
    run.write_config(config)
    paths = ensure_demos(config, run, say=lambda _: None)
    run.write_state({"demos": {"train": paths.train, "holdout": None}})
    d = discriminator_from_config(config, env_from_config(config.env).observation_space)
    optimiser = torch.optim.Adam(d.parameters(), 1e-2)
    bits = torch.tensor([[0.0], [1.0]]).repeat(32, 1)
    offsets = torch.randn(64, 3) * 0.1
    for _ in range(300):  # logit = f(bit) when uses_bit, else a constant score of ~0.5
        logits = d({"body_appearance": bits, "prop_offsets": offsets})
        target = bits[:, 0] if uses_bit else torch.full((64,), 0.5)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    save_checkpoint(run.checkpoints, {"learner": {"steps": 1, "discriminator": d.state_dict()}})
    reliance = appearance_reliance(run.path)
    assert reliance is not None and reliance.episodes == 2
    assert reliance.recorded - reliance.agent_body == pytest.approx(expected_gap, abs=0.08)
    assert appearance_reliance(run.path, split="holdout") is None  # this run holds no held-out demonstrations
    run.write_state({"demos": {"train": paths.train, "holdout": paths.train}})  # as if they were held out
    held_out = appearance_reliance(run.path, split="holdout")
    assert held_out is not None and held_out.recorded - held_out.agent_body == pytest.approx(expected_gap, abs=0.08)
    # A demo variant that names the agent's own appearance leaves nothing to compare.
    run.write_config(config.model_copy(update={"replay": config.replay.model_copy(
        update={"demo_variant": {"appearance": "agent"}})}))  # fmt: skip
    assert appearance_reliance(run.path) is None
