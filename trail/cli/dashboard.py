"""``trail-dashboard``: open a run's Rerun recording (or a comparison of several runs) in the Rerun viewer."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import urllib.parse
from collections.abc import Sequence
from pathlib import Path

from trail.cli.common import Parser, UsageError, fail

PROG = "trail-dashboard"


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Open the Rerun recording of a run (DIR/recording.rrd, laid out to show whether the "
        "discriminator is cheating) in the Rerun viewer; several DIRs open one comparison recording built from "
        "their metrics.jsonl, one line per run.",
    )
    parser.add_argument("runs", nargs="+", metavar="DIR", help="run directories")
    parser.add_argument("--web", action="store_true", help="serve the web viewer on localhost instead")
    parser.add_argument("--port", type=int, default=9090, help="web viewer port with --web (default 9090)")
    parser.add_argument("--grpc-port", type=int, default=9876, help="the viewer's gRPC port (default 9876)")
    return parser


def run_names(runs: Sequence[Path]) -> dict[str, Path]:
    """A distinct short name per run: its directory name, with the parent's prepended where names collide."""
    names: dict[str, Path] = {}
    for run in runs:
        name = run.name if sum(r.name == run.name for r in runs) == 1 else f"{run.parent.name}/{run.name}"
        names[name] = run
    return names


def _check(args: argparse.Namespace) -> list[Path]:
    from trail.telemetry.recording import RECORDING_FILE, RecordingError, check_recording

    for port in (args.port, args.grpc_port):
        if not 1 <= port <= 65535:
            raise UsageError(f"port {port}: expected 1 to 65535")
    runs = [Path(run) for run in args.runs]
    for run in runs:
        if not run.is_dir():
            raise UsageError(f"run directory {run} does not exist")
        if len(runs) == 1 and not (run / RECORDING_FILE).is_file():
            raise UsageError(f"{run / RECORDING_FILE} does not exist: expected a run recorded with rerun.record on")
        if len(runs) > 1 and not (run / "metrics.jsonl").is_file():
            raise UsageError(f"{run / 'metrics.jsonl'} does not exist: expected a run directory with metrics")
    if len(set(runs)) != len(runs):
        raise UsageError("a run directory is given twice: expected distinct runs")
    if len(runs) == 1:
        try:
            check_recording(runs[0] / RECORDING_FILE)
        except RecordingError as error:
            raise UsageError(str(error)) from None
    return runs


def viewer_command(recording: Path, *, web: bool, port: int, grpc_port: int) -> list[str]:
    """The `rerun` command that opens `recording` on localhost: the native viewer, or the web viewer."""
    from trail.telemetry.recording import local_viewer_command

    command = local_viewer_command(str(recording), port=grpc_port)
    if web:
        command += ["--serve-web", "--web-viewer-port", str(port)]
    return command


def web_url(port: int, grpc_port: int) -> str:
    from trail.telemetry.recording import grpc_url

    return f"http://127.0.0.1:{port}/?url={urllib.parse.quote(grpc_url(f'127.0.0.1:{grpc_port}'), safe=':/')}"


def serve(command: list[str]) -> int:
    """Run the viewer until it exits; Ctrl-C or SIGTERM stop it and everything it started (its own process
    group: the `rerun` command is a wrapper that starts the viewer binary as a child)."""
    process = subprocess.Popen(command, start_new_session=True)
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(0))
    try:
        return process.wait()
    except (KeyboardInterrupt, SystemExit):
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGTERM)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        runs = _check(args)
    except UsageError as error:
        return fail(PROG, error)
    from trail.telemetry.recording import RECORDING_FILE, write_comparison

    with tempfile.TemporaryDirectory(prefix="trail-dashboard-") as scratch:
        if len(runs) == 1:
            recording = runs[0] / RECORDING_FILE
        else:
            recording = Path(scratch) / "comparison.rrd"
            write_comparison(run_names(runs), recording)
        command = viewer_command(recording, web=args.web, port=args.port, grpc_port=args.grpc_port)
        if args.web:
            print(f"serving the web viewer at {web_url(args.port, args.grpc_port)} (Ctrl-C to stop)", flush=True)
        try:
            return serve(command)
        except FileNotFoundError as error:
            return fail(PROG, error)


if __name__ == "__main__":
    sys.exit(main())
