"""Which way of applying TRAIL's constraint is the default: the pre-registered sweep over the mechanism benchmark.

Every candidate runs benchmarks/discriminator_mechanism.py's three TRAIL arms with actor early stopping (early
frames K = 2, early frames K = 10, random-policy sets), 5 seeds, features and 24x24 pixels, all on the same
rolled-out episodes. One JSON per candidate goes into DIR (the mechanism benchmark's own format), and the table
and the decision are rebuilt from those files alone. The rule, written into docs/learner.md before the runs:

- r, per cell (mode x arm) and seed: D on late held-out demo frames in the agent's body / as recorded. A seed
  scores min(r, 1/r) (a D that scores the agent's body above the expert's reads the colour too).
- A candidate's score: the mean over its 6 cells of the mean over seeds; its worst seed: the smallest
  min(r, 1/r) of any cell and seed; its standard error: that of the per-seed means over cells.
- Veto: max |logit| on D's training rows over the last quarter of training above 1e3 in any cell and seed.
- Winner: the best score not vetoed; the paper's literal form wins instead when its own score is within the
  larger of the two standard errors of the best.

Usage:
  python benchmarks/constraint_sweep.py --out results/constraint-sweep     # the runs, ~40 minutes on 2 cores
  python benchmarks/constraint_sweep.py --table results/constraint-sweep   # table and decision from the JSON
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import multiprocessing
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ARMS = ("trail_early_k2", "trail_early_k10", "trail_random")
MODES = ("features", "pixels")
SEEDS = 5
VETO_LOGIT = 1e3
LITERAL = "paper_literal"
# name -> (what it is, its discriminator settings); each states its whole constraint.
CANDIDATES: dict[str, tuple[str, dict[str, Any]]] = {
    LITERAL: ("reversed, accuracy rule, unbounded (the paper's literal form)",
              {"constraint_rule": "accuracy", "logit_bound": None, "logit_penalty": 0.0}),
    "accuracy_bound10": ("reversed, accuracy rule, logit bound 10",
                         {"constraint_rule": "accuracy", "logit_bound": 10.0, "logit_penalty": 0.0}),
    "accuracy_penalty": ("reversed, accuracy rule, logit penalty 1e-3",
                         {"constraint_rule": "accuracy", "logit_bound": None, "logit_penalty": 1e-3}),
    "score_gap_penalty": ("reversed, score-gap rule, logit penalty 1e-3",
                          {"constraint_rule": "score_gap", "logit_bound": None, "logit_penalty": 1e-3}),
}  # fmt: skip


def _mechanism():
    path = Path(__file__).with_name("discriminator_mechanism.py")
    spec = importlib.util.spec_from_file_location("discriminator_mechanism", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module


mechanism = _mechanism()


def _job(job: tuple[str, str, str, int, dict[str, Any]]) -> tuple[str, str, str, int, dict[str, Any], float]:
    name, mode, arm, seed, overrides = job
    start = time.monotonic()
    result = mechanism.train_arm(mode, arm, seed, mechanism._DATA[mode, seed], overrides)
    return name, mode, arm, seed, result, time.monotonic() - start


def closeness(ratio: float) -> float:
    """min(r, 1/r): 1 when D scores the agent's body as the expert's, towards 0 either way it reads the colour."""
    if ratio <= 0.0 or not math.isfinite(ratio):
        return 0.0
    return min(ratio, 1.0 / ratio)


def score(document: dict[str, Any]) -> dict[str, Any]:
    """One candidate's figures under the rule: per-cell closeness, score, worst seed, standard error, veto."""
    cells: dict[str, float] = {}
    per_seed: dict[int, list[float]] = {}
    worst, logits = 1.0, 0.0
    for mode, arms in document["results"].items():
        for arm in ARMS:
            seeds = arms[arm]["seeds"]
            values = [closeness(s["ratio"]) for s in seeds]
            cells[f"{mode}/{arm}"] = float(np.mean(values))
            worst = min(worst, *values)
            logits = max(logits, *(s["logit_abs_max_tail"] for s in seeds))
            for s, value in zip(seeds, values, strict=True):
                per_seed.setdefault(s["seed"], []).append(value)
    means = [float(np.mean(v)) for v in per_seed.values()]
    error = float(np.std(means, ddof=1) / math.sqrt(len(means))) if len(means) > 1 else 0.0
    return {"cells": cells, "score": float(np.mean(list(cells.values()))), "worst_seed": worst,
            "standard_error": error, "max_abs_logit_tail": logits, "vetoed": logits > VETO_LOGIT}  # fmt: skip


def decide(scored: dict[str, dict[str, Any]]) -> tuple[str | None, str]:
    """The winner among scored candidates by the rule, and why (None when every candidate is vetoed)."""
    standing = {name: s for name, s in scored.items() if not s["vetoed"]}
    if not standing:
        return None, "every candidate is vetoed"
    best = max(standing, key=lambda name: standing[name]["score"])
    literal = standing.get(LITERAL)
    if best != LITERAL and literal is not None:
        margin = standing[best]["score"] - literal["score"]
        error = max(standing[best]["standard_error"], literal["standard_error"])
        if margin <= error:
            return LITERAL, f"the literal form is within {error:.3f} (a standard error) of {best}: it wins the tie"
    return best, "the best score among those not vetoed"


def table(documents: dict[str, dict[str, Any]]) -> str:
    """The markdown table of every candidate's cells, score, worst seed and veto, and the decision."""
    scored = {name: score(doc) for name, doc in documents.items()}
    cells = [f"{mode}/{arm}" for mode in MODES for arm in ARMS]
    short = {"trail_early_k2": "K=2", "trail_early_k10": "K=10", "trail_random": "Random"}
    head = " | ".join(f"{mode[:3]} {short[arm]}" for mode in MODES for arm in ARMS)
    lines = [f"| candidate | {head} | score ± s.e. | worst seed | max abs logit (last quarter) |",
             "|---|" + "---|" * (len(cells) + 3)]  # fmt: skip
    for name, s in scored.items():
        what = CANDIDATES[name][0] if name in CANDIDATES else name
        figures = " | ".join(f"{s['cells'][c]:.2f}" for c in cells)
        veto = " (vetoed)" if s["vetoed"] else ""
        lines.append(f"| {what} | {figures} | {s['score']:.3f} ± {s['standard_error']:.3f} | {s['worst_seed']:.3f}"
                     f" | {s['max_abs_logit_tail']:.4g}{veto} |")  # fmt: skip
    winner, why = decide(scored)
    named = "none" if winner is None else CANDIDATES.get(winner, (winner,))[0]
    return "\n".join([*lines, "", f"Winner: {named} ({why})."])


def load(directory: Path) -> dict[str, dict[str, Any]]:
    """Every candidate's JSON in `directory`, in the order of CANDIDATES."""
    found = {path.stem: json.loads(path.read_text()) for path in sorted(directory.glob("*.json"))}
    if not found:
        raise SystemExit(f"--table {directory}: no candidate JSON files there: expected the --out of a sweep")
    return {name: found[name] for name in [*CANDIDATES, *sorted(set(found) - set(CANDIDATES))] if name in found}


def run(out: Path, names: list[str], seeds: int, workers: int) -> None:
    overrides = {name: {"discriminator": CANDIDATES[name][1]} for name in names}
    for name in names:  # validated once, before any episode is rolled out
        for mode in MODES:
            for arm in ARMS:
                mechanism.arm_config(mode, arm, overrides[name])
    out.mkdir(parents=True, exist_ok=True)
    load_average = os.getloadavg()[0]
    print(f"{len(names)} candidates x {len(MODES)} modes x {len(ARMS)} arms x {seeds} seeds, {workers} workers,"
          f" load average {load_average:.2f}", flush=True)  # fmt: skip
    context = multiprocessing.get_context("fork")
    start = time.monotonic()
    with context.Pool(workers) as pool:
        jobs = [(mode, seed) for mode in MODES for seed in range(seeds)]
        mechanism._DATA.update(pool.map(mechanism._seed_job, jobs))
    print(f"episodes rolled out in {time.monotonic() - start:.0f} s", flush=True)
    jobs = [(name, mode, arm, seed, overrides[name]) for name in names for mode in MODES for arm in ARMS
            for seed in range(seeds)]  # fmt: skip
    per_seed: dict[str, dict[tuple[str, str], list[dict[str, Any]]]] = {name: {} for name in names}
    seconds = dict.fromkeys(names, 0.0)
    with context.Pool(workers) as pool:
        for name, mode, arm, seed, result, took in pool.imap_unordered(_job, jobs):
            per_seed[name].setdefault((mode, arm), []).append({"seed": seed, **result})
            seconds[name] += took
            print(f"  {name:18} {mode:8} {arm:16} seed {seed}: ratio {result['ratio']:.3f}"
                  f" max|logit| tail {result['logit_abs_max_tail']:.3g} ({took:.0f} s)", flush=True)  # fmt: skip
    for name in names:
        results = {mode: {arm: mechanism.summarise(sorted(per_seed[name][mode, arm], key=lambda s: s["seed"]))
                          for arm in ARMS} for mode in MODES}  # fmt: skip
        document = {"candidate": CANDIDATES[name][0], "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
                    "load_average": load_average, "overrides": overrides[name], "results": results,
                    "arm_seconds": seconds[name]}  # fmt: skip
        (out / f"{name}.json").write_text(json.dumps(document, indent=1) + "\n")
    print(f"\n{time.monotonic() - start:.0f} s in all\n")
    print(table(load(out)))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, metavar="DIR", help="run the sweep, one JSON per candidate into DIR")
    where.add_argument("--table", type=Path, metavar="DIR", help="only print the table and decision from DIR")
    parser.add_argument("--candidates", nargs="+", choices=list(CANDIDATES), default=list(CANDIDATES))
    parser.add_argument("--seeds", type=int, default=SEEDS)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    args = parser.parse_args(argv)
    if args.table is not None:
        print(table(load(args.table)))
        return
    if args.seeds < 2:
        parser.error(f"--seeds {args.seeds}: expected at least 2 (the rule needs a standard error)")
    run(args.out, args.candidates, args.seeds, args.workers)


if __name__ == "__main__":
    main()
