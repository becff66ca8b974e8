"""``trail-track``: send finished runs' metrics.jsonl, or an experiment archive's records, to TensorBoard, MLflow
or W&B afterwards.

Each run continues the tracker run its launcher started (tracking.json), from the last row that one was sent, so
sending twice sends nothing new and a run whose tracker was down during the run gets the rest. An archive's
record (results/<name>/runs/...) holds a run's evaluations and a sample of its learner rows, not their times:
those go to a directory per record under ``--out``, each point stamped with the time the run ended.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from trail.cli.common import Parser, UsageError, fail
from trail.sections import TrackingConfig, mlflow_target_problem

PROG = "trail-track"


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Send runs' metrics (every metrics.jsonl row, by role, each at its own step), their config "
        "and their media to a tracker, continuing the tracker run the launcher started, if any (docs/tracking.md).",
    )
    parser.add_argument("dirs", nargs="+", metavar="RUN_DIR", help="a run directory, an experiment directory "
                        "(trail-experiment --out): every run under it, or an experiment archive (results/<name>): "
                        "every record in it, with --out")  # fmt: skip
    parser.add_argument("--to", required=True, choices=("tensorboard", "mlflow", "wandb"), help="the tracker")
    parser.add_argument("--uri", help="mlflow: a tracking URI, or local (default: the run's tracking.mlflow, "
                        "else local: <run dir>/mlflow)")  # fmt: skip
    parser.add_argument("--mode", choices=("offline", "online"), help="wandb: default the run's tracking.wandb, "
                        "else offline (<run dir>/wandb)")  # fmt: skip
    parser.add_argument("--project", help="the MLflow experiment or W&B project (default the run's tracking.project)")
    parser.add_argument("--out", metavar="DIR", help="an archive's records: where their trackers write "
                        "(DIR/<task>/<method>/seed<k>/), never into the archive")  # fmt: skip
    return parser


def is_archive(path: Path) -> bool:
    """Whether `path` is an experiment archive (experiment.yaml and runs/ of records, no run directories)."""
    return (path / "experiment.yaml").is_file() and (path / "runs").is_dir() and not any(path.rglob("metrics.jsonl"))


def run_dirs(given: Path) -> list[Path]:
    """`given` if it is a run directory, else every run directory under it (an experiment's), in order."""
    if (given / "config.yaml").is_file():
        return [given]
    if not given.is_dir():
        raise UsageError(f"{given}: no such directory (expected a run directory or an experiment directory)")
    found = sorted(p.parent for p in given.rglob("config.yaml") if (p.parent / "metrics.jsonl").exists())
    if not found:
        raise UsageError(f"{given} holds no run (expected a directory with config.yaml and metrics.jsonl, or an "
                         "experiment archive)")  # fmt: skip
    return found


def _target(args: argparse.Namespace, tracking: TrackingConfig) -> str:
    if args.to == "tensorboard":
        return "tensorboard"
    if args.to == "mlflow":
        return args.uri or tracking.mlflow or "local"
    return args.mode or tracking.wandb or "offline"


def _send(where: Path, config: dict[str, Any], tracking: TrackingConfig, rows: list[dict[str, Any]], complete: bool,
          args: argparse.Namespace) -> str:  # fmt: skip
    """Send `rows` to the tracker of `args` from `where` (its tracking.json); the line that says what went where."""
    from trail.tracking.forwarder import Sender

    target = _target(args, tracking)
    said: list[str] = []
    sender = Sender(where, config, {args.to: target}, args.project or tracking.project, said.append, rows)
    if args.to not in sender.trackers:
        raise RuntimeError(said[-1] if said else f"{args.to} could not be opened")
    continuing = bool(sender.sent[args.to])
    sent = sender.send(rows)
    sender.finish(complete)
    if said:
        raise RuntimeError(said[-1])
    what = f"{sent} new row(s)" if sent else "nothing new"
    return f"{where}: {what} sent to {args.to} ({target}{'' if continuing else ', a new tracker run'})"


def send(run_dir: Path, args: argparse.Namespace) -> str:
    """Send one run."""
    from trail.launch.rundir import RunDir
    from trail.telemetry.metrics import read_metrics

    run = RunDir(run_dir)
    lock = run.lock()  # a live launcher forwards its own rows; two senders would send them twice
    try:
        config = run.read_config()
        complete = bool(run.read_state().get("end", {}).get("complete"))
        return _send(run.path, config.model_dump(mode="json"), config.tracking, read_metrics(run.metrics_file),
                     complete, args)  # fmt: skip
    finally:
        lock.release()


def send_archive(archive: Path, out: Path, args: argparse.Namespace) -> list[str]:
    """Send every record of an experiment archive, each from its own directory under `out`."""
    from trail.config import ConfigError, load_config
    from trail.experiments.archive import RUNS, record_from_json
    from trail.experiments.spec import build_spec, config_dirs, read_spec_file

    spec = build_spec(read_spec_file(archive / "experiment.yaml"), config_dirs([archive]))
    cells = {(run.task, run.method.name, run.seed): run for run in spec.runs(out)}
    lines = []
    for path in sorted((archive / RUNS).rglob("seed*.json")):
        record = record_from_json(json.loads(path.read_text()), path)
        run = cells.get((record.task, record.method, record.seed))
        try:
            config = (
                {} if run is None else load_config(run.method.config, spec.run_overrides(run)).model_dump(mode="json")
            )
        except ConfigError:  # a method config renamed since: the record's own fields still go
            config = {}
        identity = {"task": record.task, "method": record.method, "seed": record.seed, "commit": record.commit,
                    "config_digest": record.config_digest, "archived": record.archived}  # fmt: skip
        when = float(record.end.get("time") or 0.0)
        rows = [{"time": when, "role": "evaluator", **row} for row in record.summary.evaluations]
        rows += [{"time": when, "role": "learner", **row} for row in record.summary.learner_curve]
        where = out / record.task / record.method / f"seed{record.seed}"
        where.mkdir(parents=True, exist_ok=True)
        lines.append(_send(where, {**config, "record": identity}, TrackingConfig(), rows,
                           bool(record.end.get("complete")), args))  # fmt: skip
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        if args.uri is not None and args.to != "mlflow":
            raise UsageError(f"--uri {args.uri}: only --to mlflow takes a tracking URI")
        if args.mode is not None and args.to != "wandb":
            raise UsageError(f"--mode {args.mode}: only --to wandb takes a mode")
        if args.uri is not None and (problem := mlflow_target_problem(args.uri)):
            raise UsageError(f"--uri {args.uri!r}: {problem}")
        archives = [Path(given) for given in args.dirs if is_archive(Path(given))]
        if archives and args.out is None:
            raise UsageError(f"{archives[0]} is an experiment archive: expected --out DIR, where its records' "
                             "trackers write (never into the archive)")  # fmt: skip
        if args.out is not None and not archives:
            raise UsageError(f"--out {args.out}: only an experiment archive's records take one (a run's trackers "
                             "write into its own directory)")  # fmt: skip
        runs = [run for given in args.dirs if not is_archive(Path(given)) for run in run_dirs(Path(given))]
    except UsageError as error:
        return fail(PROG, error)

    from trail.config import ConfigError
    from trail.experiments.spec import SpecError
    from trail.launch.rundir import RunDirError

    code = 0
    jobs = [lambda run=run: [send(run, args)] for run in runs]
    jobs += [lambda archive=archive: send_archive(archive, Path(args.out), args) for archive in archives]
    for job in jobs:
        try:
            print("\n".join(job()), flush=True)
        except (RunDirError, ConfigError, SpecError, RuntimeError, ValueError) as error:
            code = fail(PROG, error, 1)
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted", file=sys.stderr)
            return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
