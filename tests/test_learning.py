"""The loop learns, not just runs: D4PGfD and GAIL reach >= 0.8 evaluation success on jaco/reach from
features within 40,000 learner steps, twice what they took when measured (slow; decided by steps, not by the
machine's speed: the curves and their wall times are in docs/results.md, from benchmarks/learning_check.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "learning_check", Path(__file__).resolve().parents[1] / "benchmarks" / "learning_check.py"
)
learning_check = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(learning_check)
STEPS = 40_000  # measured: D4PGfD 0.90 at 17,800 steps, GAIL 0.80 at 19,800


@pytest.mark.slow
@pytest.mark.parametrize("method", ["d4pgfd", "gail"])
def test_reach_from_features_is_learned_within_40k_learner_steps(tmp_path, method):
    # The run ends at 0.8 (launch.target_success) or on its step budget; the wall limit is only a hang guard.
    budget = [f"launch.max_learner_steps={STEPS}", "launch.max_wall_seconds=86400"]
    rows = learning_check.run_check(method, tmp_path / method, budget)
    assert rows, "no evaluation ran"
    reached = [r for r in rows if r["eval_success"] >= 0.8]
    assert reached and reached[0]["learner_step"] <= STEPS, learning_check.table(method, rows)
