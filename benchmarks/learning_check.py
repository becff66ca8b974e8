"""The learning check of the loop (issue 5): D4PGfD and GAIL on jaco/reach from features must reach 0.8
evaluation success within 20 minutes on 2 cores. Runs `trail-launch` per method and prints the curve
(evaluation success vs wall time and learner steps) as the markdown table docs/results.md holds."""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from trail.telemetry.metrics import read_metrics

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("d4pgfd", "gail")


def run_check(method: str, run_dir: Path, overrides: list[str] = ()) -> list[dict]:
    """Run configs/jaco_reach_<method>.yaml into `run_dir`; returns its evaluator rows with `wall` seconds."""
    config = ROOT / "configs" / f"jaco_reach_{method}.yaml"
    command = [sys.executable, "-m", "trail.cli.launch", "--config", str(config), "--run-dir", str(run_dir)]
    for override in overrides:
        command += ["--set", override]
    subprocess.run(command, check=True, cwd=ROOT)
    rows = read_metrics(run_dir / "metrics.jsonl")
    start = min(r["time"] for r in rows)  # the first row of any process: the processes are up
    evaluations = [r for r in rows if r["role"] == "evaluator"]
    for row in evaluations:
        row["wall"] = row["time"] - start
    return evaluations


def table(method: str, rows: list[dict], every: float = 0.0) -> str:
    """The curve as markdown; with `every` (seconds) one row per interval, plus the first and the best."""
    best = max(rows, key=lambda r: r["eval_success"]) if rows else None
    kept, last = [], -float("inf")
    for row in rows:
        if row["wall"] - last >= every or row is best or row is rows[-1]:
            kept.append(row)
            last = row["wall"]
    lines = [f"| {method}: wall s | learner step | eval success ± s.e. | return |", "|---|---|---|---|"]
    lines += [f"| {r['wall']:.0f} | {r['learner_step']} | {r['eval_success']:.2f} ± {r['eval_success_stderr']:.2f} | "
              f"{r['eval_return']:.1f} |" for r in kept]  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", metavar="DIR", help="keep the run directories here (default: a temporary one)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as directory:
        root = Path(args.out or directory)
        for method in args.methods:
            rows = run_check(method, root / method, args.overrides)
            best = max((r for r in rows), key=lambda r: r["eval_success"])
            print(table(method, rows, every=120.0))
            print(f"\n{method}: best success {best['eval_success']:.2f} at {best['wall']:.0f} s, "
                  f"step {best['learner_step']}\n", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
