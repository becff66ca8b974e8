"""What the Rerun recording (or, with `--trackers`, the trackers) costs the loop: `trail-launch` runs with it on
and off, alternated.

Each run is the real launcher (2 actors, learner, evaluator; configs/ci.yaml on pixel jaco/lift by default)
for a fixed wall budget. From its metrics.jsonl: learner updates/s and env steps/s (all actors) between
`--skip` seconds after the first row and the end. Runs go off, on, on, off, ...; the ratio on / off of the
medians is printed (goal: >= 0.95, i.e. < 5% overhead). Images are recorded every `--image-period` learner
steps, more often than the default, so the measurement includes their cost. With `--trackers` the recording
is on in both arms and the toggle is `tracking.tensorboard=true`, `tracking.mlflow=local` and
`tracking.wandb=offline` together (docs/tracking.md), the forwarder's thread in the launcher.

    python benchmarks/recording_overhead.py [--pairs 2] [--seconds 75] [--config configs/ci.yaml] [--set K=V]
        [--trackers]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from trail.telemetry.metrics import read_metrics

ROOT = Path(__file__).resolve().parents[1]


def launch(config: Path, run_dir: Path, record: bool, args: argparse.Namespace) -> dict[str, float]:
    """One run; its learner updates/s and env steps/s after the warm-up."""
    toggle = (["tracking.tensorboard=true", "tracking.mlflow=local", "tracking.wandb=offline"] if record else []) \
        if args.trackers else [f"rerun.record={str(record).lower()}"]  # fmt: skip
    sets = [*toggle, f"rerun.image_period={args.image_period}",
            f"launch.max_wall_seconds={args.seconds}", "launch.max_learner_steps=10000000",
            "launch.checkpoint_period=10000000", *args.overrides]  # fmt: skip
    command = [sys.executable, "-m", "trail.cli.launch", "--config", str(config), "--run-dir", str(run_dir)]
    for value in sets:
        command += ["--set", value]
    subprocess.run(command, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    rows = read_metrics(run_dir / "metrics.jsonl")
    start = min(row["time"] for row in rows) + args.skip
    learner = [row for row in rows if row["role"] == "learner" and row["time"] >= start]
    first, last = learner[0], learner[-1]
    span = last["time"] - first["time"]
    result = {
        "updates_per_s": (last["learner_step"] - first["learner_step"]) / span,
        "env_steps_per_s": (last["actor_steps"] - first["actor_steps"]) / span,
    }
    if record and not args.trackers:
        result["recording_mb"] = (run_dir / "recording.rrd").stat().st_size / 1e6
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "ci.yaml")
    parser.add_argument("--pairs", type=int, default=2, help="off/on pairs (default 2)")
    parser.add_argument("--seconds", type=float, default=75.0, help="wall budget of each run (default 75)")
    parser.add_argument("--skip", type=float, default=20.0, help="warm-up seconds left out (default 20)")
    parser.add_argument("--image-period", type=int, default=200, help="learner steps between images (default 200)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--trackers", action="store_true", help="toggle the three trackers, not the recording")
    args = parser.parse_args()
    what = "trackers" if args.trackers else "record"
    results: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as scratch:
        for i in range(2 * args.pairs):
            record = i % 4 in (1, 2)  # off, on, on, off, ...: neither always runs first
            result = launch(args.config, Path(scratch) / f"run-{i}", record, args)
            results[record].append(result)
            shown = ", ".join(f"{key} {value:.2f}" for key, value in result.items())
            print(f"run {i}: {what} {'on ' if record else 'off'}  {shown}", flush=True)
    for key in ("updates_per_s", "env_steps_per_s"):
        off, on = (statistics.median(r[key] for r in results[flag]) for flag in (False, True))
        print(f"{key:16s} off {off:8.2f}  on {on:8.2f}  ratio on/off {on / off:.3f}  (goal >= 0.95)")
    if not args.trackers:
        print(f"recording size: {statistics.median(r['recording_mb'] for r in results[True]):.1f} MB per run")


if __name__ == "__main__":
    main()
