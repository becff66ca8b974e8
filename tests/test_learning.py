"""The loop learns, not just runs: D4PGfD and GAIL reach >= 0.8 evaluation success on jaco/reach from
features within 20 minutes on 2 cores (slow; the measured curves are in docs/results.md)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "learning_check", Path(__file__).resolve().parents[1] / "benchmarks" / "learning_check.py"
)
learning_check = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(learning_check)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["d4pgfd", "gail"])
def test_reach_from_features_is_learned_within_20_minutes(tmp_path, method):
    rows = learning_check.run_check(method, tmp_path / method)
    assert rows, "no evaluation ran"
    reached = [r for r in rows if r["eval_success"] >= 0.8]
    assert reached and reached[0]["wall"] <= 1200, learning_check.table(method, rows)
