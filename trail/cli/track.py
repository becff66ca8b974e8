"""``trail-track``: send finished runs' metrics.jsonl to TensorBoard, MLflow or W&B afterwards.

Each run continues the tracker run its launcher started (tracking.json), from the last row that one was sent, so
sending twice sends nothing new and a run whose tracker was down during the run gets the rest.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from trail.cli.common import Parser, UsageError
from trail.sections import mlflow_target_problem

PROG = "trail-track"


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Send runs' metrics (every metrics.jsonl row, by role, each at its own step), their config "
        "and their media to a tracker, continuing the tracker run the launcher started, if any (docs/tracking.md).",
    )
    parser.add_argument("dirs", nargs="+", metavar="RUN_DIR", help="a run directory, or an experiment directory "
                        "(trail-experiment --out): every run under it")  # fmt: skip
    parser.add_argument("--to", required=True, choices=("tensorboard", "mlflow", "wandb"), help="the tracker")
    parser.add_argument("--uri", help="mlflow: a tracking URI, or local (default: the run's tracking.mlflow, "
                        "else local: <run dir>/mlflow)")  # fmt: skip
    parser.add_argument("--mode", choices=("offline", "online"), help="wandb: default the run's tracking.wandb, "
                        "else offline (<run dir>/wandb)")  # fmt: skip
    parser.add_argument("--project", help="the MLflow experiment or W&B project (default the run's tracking.project)")
    return parser


def run_dirs(given: Path) -> list[Path]:
    """`given` if it is a run directory, else every run directory under it (an experiment's), in order."""
    if (given / "config.yaml").is_file():
        return [given]
    if not given.is_dir():
        raise UsageError(f"{given}: no such directory (expected a run directory or an experiment directory)")
    found = sorted(p.parent for p in given.rglob("config.yaml") if (p.parent / "metrics.jsonl").exists())
    if not found:
        if (given / "experiment.yaml").is_file() and (given / "runs").is_dir():
            raise UsageError(f"{given} is an experiment archive: it keeps runs' summaries, not their metrics.jsonl; "
                             "expected the runs' directories (trail-experiment --out DIR)")  # fmt: skip
        raise UsageError(f"{given} holds no run (expected a directory with config.yaml and metrics.jsonl)")
    return found


def _target(args: argparse.Namespace, tracking: object) -> str:
    if args.to == "tensorboard":
        return "tensorboard"
    if args.to == "mlflow":
        return args.uri or getattr(tracking, "mlflow", None) or "local"
    return args.mode or getattr(tracking, "wandb", None) or "offline"


def send(run_dir: Path, args: argparse.Namespace) -> str:
    """Send one run; the line that says what went where."""
    from trail.metrics import read_metrics
    from trail.rundir import RunDir
    from trail.tracking.forwarder import Sender

    run = RunDir(run_dir)
    lock = run.lock()  # a live launcher forwards its own rows; two senders would send them twice
    try:
        config = run.read_config()
        target = _target(args, config.tracking)
        said: list[str] = []
        sender = Sender(run.path, config.model_dump(mode="json"), {args.to: target},
                        args.project or config.tracking.project, said.append)  # fmt: skip
        if args.to not in sender.trackers:
            raise RuntimeError(said[-1] if said else f"{args.to} could not be opened")
        continuing = bool(sender.sent[args.to])
        sent = sender.send(read_metrics(run.metrics_file))
        sender.finish(bool(run.read_state().get("end", {}).get("complete")))
        if said:
            raise RuntimeError(said[-1])
    finally:
        lock.release()
    what = f"{sent} new row(s)" if sent else "nothing new"
    return f"{run.path}: {what} sent to {args.to} ({target}{'' if continuing else ', a new tracker run'})"


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        if args.uri is not None and args.to != "mlflow":
            raise UsageError(f"--uri {args.uri}: only --to mlflow takes a tracking URI")
        if args.mode is not None and args.to != "wandb":
            raise UsageError(f"--mode {args.mode}: only --to wandb takes a mode")
        if args.uri is not None and (problem := mlflow_target_problem(args.uri)):
            raise UsageError(f"--uri {args.uri!r}: {problem}")
        runs = [run for given in args.dirs for run in run_dirs(Path(given))]
    except UsageError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2

    from trail.config import ConfigError
    from trail.rundir import RunDirError

    code = 0
    for run in runs:
        try:
            print(send(run, args), flush=True)
        except (RunDirError, ConfigError, RuntimeError) as error:
            print(f"{PROG}: error: {error}", file=sys.stderr)
            code = 1
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted", file=sys.stderr)
            return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
