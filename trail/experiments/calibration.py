"""The diagnostic's budget B, by its pre-registered rule, from the positive control's archived runs.

B is the smallest step of a ladder at which every seed's final success (the mean of its last 3 evaluations up to
that step) reaches the bar; None when no step of the ladder does, and then the calibration is the result.
Usage: python -m trail.experiments.calibration results/diagnostic_calibration [--method gail_aes_clean]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from trail.experiments.analysis import RunSummary
from trail.experiments.archive import RUNS, record_from_json

LADDER = (20_000, 30_000, 40_000, 60_000)
BAR = 0.8


def final_at(summary: RunSummary, step: int) -> float | None:
    """The mean of the last 3 evaluations at or before learner step `step` (None before any, or if the run did
    not reach `step`: a shorter run says nothing of it)."""
    steps, success = summary.curve("eval_success")
    if summary.learner_step < step or not len(steps):
        return None
    kept = success[steps <= step]
    return float(np.mean(kept[-3:])) if len(kept) else None


def choose_budget(summaries: Sequence[RunSummary], ladder: Sequence[int] = LADDER, bar: float = BAR) -> int | None:
    """The smallest step of `ladder` at which every run's final success is at least `bar`."""
    for step in ladder:
        finals = [final_at(s, step) for s in summaries]
        if summaries and all(f is not None and f >= bar for f in finals):
            return step
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("archive", type=Path, help="an experiment archive, e.g. results/diagnostic_calibration")
    parser.add_argument("--method", default="gail_aes_clean", help="the positive control's method name")
    parser.add_argument("--task", default="jaco/reach")
    args = parser.parse_args(argv)
    folder = args.archive / RUNS / args.task / args.method
    paths = sorted(folder.glob("seed*.json"))
    if not paths:
        print(f"calibration: no archived runs in {folder}: expected the positive control's records", file=sys.stderr)
        return 2
    summaries = [record_from_json(json.loads(path.read_text()), path).summary for path in paths]
    print(f"{args.method}: {len(summaries)} seeds; final success (mean of the last 3 evaluations up to the step):")
    for step in LADDER:
        finals = [final_at(s, step) for s in summaries]
        shown = ", ".join("–" if f is None else f"{f:.2f}" for f in finals)
        print(f"  {step:>6} steps: {shown}")
    budget = choose_budget(summaries)
    print(f"B = {budget} steps" if budget else f"no step of {list(LADDER)} reaches {BAR} on every seed: no B")
    return 0


if __name__ == "__main__":
    sys.exit(main())
