"""The constraint sweep's pre-registered rule (benchmarks/constraint_sweep.py): score, veto and tie, by hand."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "constraint_sweep", Path(__file__).resolve().parents[1] / "benchmarks" / "constraint_sweep.py"
)
sweep = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = sweep
_SPEC.loader.exec_module(sweep)


def document(ratios: dict[str, list[float]], logit: float = 50.0) -> dict:
    """A mechanism-benchmark JSON with the given per-seed ratios for every (mode, arm) cell."""
    results = {
        mode: {arm: {"seeds": [{"seed": k, "ratio": r, "logit_abs_max_tail": logit} for k, r in enumerate(rs)]}
               for arm, rs in ratios.items()}
        for mode in sweep.MODES
    }  # fmt: skip
    return {"results": results}


def test_closeness_reads_the_colour_either_way():
    assert [sweep.closeness(r) for r in (1.0, 0.5, 2.0, 0.0, float("inf"))] == [1.0, 0.5, 0.5, 0.0, 0.0]


def test_a_candidate_scores_the_mean_over_cells_of_its_seed_means_with_its_worst_seed():
    ratios = {"trail_early_k2": [1.0, 0.5], "trail_early_k10": [2.0, 0.25], "trail_random": [0.8, 0.8]}
    scored = sweep.score(document(ratios))
    # Cells: (1 + 0.5) / 2 = 0.75; (0.5 + 0.25) / 2 = 0.375; 0.8; the same three on pixels.
    assert scored["score"] == pytest.approx((0.75 + 0.375 + 0.8) / 3)
    assert scored["worst_seed"] == 0.25
    # Seed means over the 6 cells: (1 + 0.5 + 0.8) / 3 and (0.5 + 0.25 + 0.8) / 3; s.e. = |difference| / 2.
    assert scored["standard_error"] == pytest.approx(abs(2.3 / 3 - 1.55 / 3) / 2)
    assert not scored["vetoed"]


def test_the_veto_reads_the_mechanism_benchmarks_own_logits_over_the_last_quarter():
    ratios = {arm: [1.0, 1.0] for arm in sweep.ARMS}
    assert not sweep.score(document(ratios, logit=999.0))["vetoed"]
    assert sweep.score(document(ratios, logit=1001.0))["vetoed"]


def test_the_best_candidate_not_vetoed_wins_and_the_literal_form_wins_a_tie_within_a_standard_error():
    def scored(value: float, error: float = 0.01, vetoed: bool = False) -> dict:
        return {"score": value, "standard_error": error, "vetoed": vetoed}

    assert sweep.decide({"paper_literal": scored(0.3), "b": scored(0.6)})[0] == "b"
    assert sweep.decide({"paper_literal": scored(0.55, 0.06), "b": scored(0.6)})[0] == "paper_literal"
    assert sweep.decide({"paper_literal": scored(0.9, vetoed=True), "b": scored(0.2)})[0] == "b"
    assert sweep.decide({"a": scored(0.9, vetoed=True)}) == (None, "every candidate is vetoed")


def test_the_table_is_rebuilt_from_the_json_files_alone(tmp_path):
    good = {arm: [0.9, 1.1] for arm in sweep.ARMS}
    bad = {arm: [0.01, 0.02] for arm in sweep.ARMS}
    (tmp_path / "paper_literal.json").write_text(json.dumps(document(bad, logit=5e4)))
    (tmp_path / "score_gap_penalty.json").write_text(json.dumps(document(good)))
    text = sweep.table(sweep.load(tmp_path))
    rows = text.splitlines()
    assert rows[2].startswith("| reversed, accuracy rule, unbounded") and "(vetoed)" in rows[2]
    assert rows[3].startswith("| reversed, score-gap rule, logit penalty 1e-3") and "0.90" in rows[3]
    assert rows[-1] == "Winner: reversed, score-gap rule, logit penalty 1e-3 (the best score among those not vetoed)."
