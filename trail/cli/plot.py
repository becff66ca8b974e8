"""``trail-plot``: learning curves of runs' evaluations against actor steps and wall time, as one PNG."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from trail.cli.common import Parser, UsageError, fail

PROG = "trail-plot"
METRIC_CHOICES = ("eval_return", "eval_success")
MIN_SIZE, MAX_SIZE = (300, 200), (10_000, 10_000)


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Draw learning curves from the evaluator rows of runs' metrics.jsonl: the metric against actor "
        "steps and against wall time. Runs of one method on one task are seeds of one curve (mean, min-max band).",
    )
    parser.add_argument("run_dirs", nargs="+", metavar="DIR", help="run directories (each holds config.yaml)")
    parser.add_argument("--out", required=True, metavar="PNG", help="the PNG file to write")
    parser.add_argument("--metric", choices=METRIC_CHOICES, default="eval_return", help="default eval_return")
    parser.add_argument("--size", default="1400x500", metavar="WxH", help="image size in pixels (default 1400x500)")
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    return parser


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` in pixels, within MIN_SIZE and MAX_SIZE."""
    match = re.fullmatch(r"(\d+)[xX](\d+)", text.strip())
    if match is None:
        raise UsageError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1400x500")
    width, height = int(match[1]), int(match[2])
    if not (MIN_SIZE[0] <= width <= MAX_SIZE[0] and MIN_SIZE[1] <= height <= MAX_SIZE[1]):
        raise UsageError(
            f"--size {text}: expected a width of {MIN_SIZE[0]} to {MAX_SIZE[0]} and a height of "
            f"{MIN_SIZE[1]} to {MAX_SIZE[1]} pixels"
        )
    return width, height


def _check_args(args: argparse.Namespace) -> tuple[int, int]:
    size = parse_size(args.size)
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise UsageError(f"--out {out}: expected a .png file")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: directory {out.parent} does not exist")
    if out.is_dir():
        raise UsageError(f"--out {out} is a directory: expected a .png file")
    if out.exists() and not args.force:
        raise UsageError(f"--out {out} already exists: expected a new file (--force overwrites it)")
    seen: set[Path] = set()
    for run_dir in args.run_dirs:
        resolved = Path(run_dir).resolve()
        if resolved in seen:
            raise UsageError(f"run directory {run_dir} is given twice: expected each run once")
        seen.add(resolved)
    return size


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        size = _check_args(args)
    except UsageError as error:
        return fail(PROG, error)

    from trail.launch.rundir import RunDirError
    from trail.telemetry.plotting import PlotError, group_curves, load_curve, plot_curves

    try:
        curves = [load_curve(run_dir, args.metric) for run_dir in args.run_dirs]
        plot_curves(curves, args.out, size, args.metric)
    except ImportError as error:
        print(f"{PROG}: error: {error.name or error}: not installed (pip install matplotlib)", file=sys.stderr)
        return 2
    except (PlotError, RunDirError) as error:
        return fail(PROG, error)
    except OSError as error:
        print(f"{PROG}: error: cannot write {args.out}: {error.strerror or error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    groups = group_curves(curves)
    print(f"wrote {args.out}: {len(groups)} curve(s) from {len(curves)} run(s), {size[0]}x{size[1]} pixels")
    return 0


if __name__ == "__main__":
    sys.exit(main())
