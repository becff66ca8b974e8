"""The diagnostic's budget B by its pre-registered rule, on hand-made evaluation curves."""

from __future__ import annotations

import dataclasses

import pytest

from trail.experiments.analysis import RunSummary
from trail.experiments.calibration import choose_budget, final_at


def summary(successes: list[float], every: int = 10_000) -> RunSummary:
    """A run evaluated every `every` steps from step 0 with these successes, to its last evaluation's step."""
    evaluations = tuple({"learner_step": every * i, "eval_success": s} for i, s in enumerate(successes))
    fields = {f.name: None for f in dataclasses.fields(RunSummary)}
    return RunSummary(**fields | {"evaluations": evaluations, "learner_step": every * (len(successes) - 1)})


def test_final_at_a_step_is_the_mean_of_the_last_three_evaluations_up_to_it():
    run = summary([0.0, 0.2, 0.5, 0.8, 0.9, 1.0, 0.7])
    assert final_at(run, 30_000) == pytest.approx((0.2 + 0.5 + 0.8) / 3)
    assert final_at(run, 35_000) == pytest.approx((0.2 + 0.5 + 0.8) / 3)  # the evaluations at or before it
    assert final_at(run, 60_000) == pytest.approx((0.9 + 1.0 + 0.7) / 3)
    assert final_at(run, 70_000) is None  # the run stopped at 60k: it says nothing of 70k


@pytest.mark.parametrize(
    ("seeds", "budget"),
    [
        ([[0, 0, 0.8, 0.8, 0.8, 0.9, 0.9], [0, 0.1, 0.7, 0.9, 0.9, 0.9, 0.9]], 40_000),  # seed 1 reaches it at 40k
        ([[0, 0.8, 0.8, 0.8, 0.8, 0.8, 0.8]] * 2, 30_000),  # both at 30k (20k holds 0, 0.8: 0.53)
        ([[0, 0, 0, 0.2, 0.9, 0.9, 0.9], [0] * 7], None),  # one seed never: no B, the calibration is the result
        ([[0, 0, 0, 0, 0.9, 0.9, 0.9]] * 2, 60_000),  # 40k holds 0, 0, 0.9 (0.3), 60k holds 0.9
    ],
)
def test_b_is_the_smallest_ladder_step_where_every_seed_reaches_the_bar(seeds, budget):
    assert choose_budget([summary(s) for s in seeds]) == budget
