"""The mechanism benchmark's claims that hold on main (benchmarks/discriminator_mechanism.py, docs/results.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "discriminator_mechanism", Path(__file__).resolve().parents[1] / "benchmarks" / "discriminator_mechanism.py"
)
mechanism = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = mechanism  # its dataclasses look their module up while it loads
_SPEC.loader.exec_module(mechanism)


@pytest.mark.slow
def test_on_features_gail_reads_the_body_colour_and_aes_is_what_lets_trail_random_ignore_it():
    report = mechanism.run(["features"], list(mechanism.ARMS), 3, {}, workers=2)
    arms = report["results"]["features"]
    # GAIL, with or without AES, scores the expert's late frames in the agent's body as agent frames.
    assert arms["gail"]["ratio"] <= 0.05 and arms["gail_aes"]["ratio"] <= 0.05
    # Without AES the agent's near-target frames enter D's data and every TRAIL arm falls back on the colour.
    for arm in ("trail_early_k2", "trail_early_k10", "trail_random"):
        assert arms[f"{arm}_no_aes"]["ratio"] <= 0.1, arm
    # With AES, TRAIL-Random's D gives the agent's body most of the recorded score, on average over seeds.
    assert arms["trail_random"]["ratio"] >= 0.5
    assert arms["trail_random"]["ratio"] > 10 * arms["gail_aes"]["ratio"]
    for arm in arms.values():
        assert {"ratio", "rank_correlation", "logit_gap", "active_share", "seeds"} <= set(arm)
        assert [s["seed"] for s in arm["seeds"]] == [0, 1, 2]


@pytest.mark.slow
def test_on_pixels_gail_reads_the_body_colour():
    report = mechanism.run(["pixels"], ["gail", "gail_aes"], 3, {}, workers=2)
    for arm in ("gail", "gail_aes"):
        assert report["results"]["pixels"][arm]["ratio"] <= 0.05, arm
