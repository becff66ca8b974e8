"""The mechanism benchmark's claims that hold on main (benchmarks/discriminator_mechanism.py, docs/results.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_SPEC = importlib.util.spec_from_file_location(
    "discriminator_mechanism", Path(__file__).resolve().parents[1] / "benchmarks" / "discriminator_mechanism.py"
)
mechanism = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = mechanism  # its dataclasses look their module up while it loads
_SPEC.loader.exec_module(mechanism)


def _ratios(arm: dict) -> list[float]:
    return [seed["ratio"] for seed in arm["seeds"]]


@pytest.mark.slow
def test_on_features_gail_reads_the_body_colour_and_aes_is_what_lets_trail_random_ignore_it():
    report = mechanism.run(["features"], list(mechanism.ARMS), 3, {}, workers=2)
    arms = report["results"]["features"]
    for arm in arms.values():
        assert {"ratio", "rank_correlation", "logit_gap", "active_share", "seeds"} <= set(arm)
        assert [s["seed"] for s in arm["seeds"]] == [0, 1, 2]
    # GAIL, with or without AES, scores the expert's late frames in the agent's body as agent frames: every seed.
    assert max(_ratios(arms["gail"]) + _ratios(arms["gail_aes"])) <= 0.05
    # With AES, TRAIL-Random's D gives the agent's body most of the recorded score on at least 2 of 3 seeds (the
    # seeds split: a D that reads the colour late makes AES cut later, which teaches it the colour).
    assert sum(r >= 0.5 for r in _ratios(arms["trail_random"])) >= 2
    assert np.median(_ratios(arms["trail_random"])) > 10 * max(_ratios(arms["gail_aes"]))
    # AES is what lets it: without, the agent's near-target frames teach D the colour on at least 2 of 3 seeds.
    for arm in ("trail_early_k2", "trail_random"):
        assert sum(r <= 0.4 for r in _ratios(arms[f"{arm}_no_aes"])) >= 2, arm
        assert np.median(_ratios(arms[arm])) > 2 * np.median(_ratios(arms[f"{arm}_no_aes"])), arm


@pytest.mark.slow
def test_on_pixels_gail_reads_the_body_colour():
    report = mechanism.run(["pixels"], ["gail", "gail_aes"], 3, {}, workers=2)
    for arm in ("gail", "gail_aes"):
        assert max(_ratios(report["results"]["pixels"][arm])) <= 0.05, arm
