"""``trail-demos``: record scripted-expert demonstrations of a task as a train and a holdout Minari dataset,
or merge demonstration datasets of one task (scripted, teleoperated) into one."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

from trail.cli.common import Parser, UsageError, add_set_argument, check_episode_counts, fail

PROG = "trail-demos"
Track = Callable[[str, int], Callable[[int, int], None]]  # (label, episodes wanted) -> progress callback


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Record successful scripted-expert episodes of a task as Minari datasets "
        "trail/<task>[-<variant>]/expert-v0 (train) and .../holdout-v0 (holdout, from other seeds); "
        "or, with --merge, join datasets of one task and variant into one.",
    )
    parser.add_argument("--task", help="task name, e.g. jaco/lift (see trail.tasks.names()); required unless --merge")
    parser.add_argument("--episodes", type=int, default=100, metavar="N", help="successful train episodes to keep")
    parser.add_argument("--holdout", type=int, default=25, metavar="N", help="successful holdout episodes (0: none)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="datasets root (MINARI_DATASETS_PATH layout); default $MINARI_DATASETS_PATH or ~/.minari/datasets",
    )
    parser.add_argument("--workers", type=int, default=1, metavar="N", help="recording processes (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="first train seed; holdout seeds start 1,000,000 later")
    parser.add_argument("--force", action="store_true", help="replace datasets that already exist")
    add_set_argument(parser, "sets", "task variant option, e.g. --set distractors=2 --set appearance=expert")
    parser.add_argument("--preview", metavar="PNG", help="only render the task's first and success frames to PNG")
    parser.add_argument(
        "--merge",
        nargs="+",
        metavar="SRC",
        help="instead of recording, merge these datasets (ids under --out, or directories) in order; needs --into",
    )
    parser.add_argument("--into", metavar="DATASET_ID", help="id of the merged dataset, e.g. trail/jaco-lift/mixed-v0")
    return parser


def _check_mode(args: argparse.Namespace) -> None:
    """Record mode needs --task; merge mode needs --merge and --into together and takes no recording-only option."""
    if args.merge is None:
        if args.into is not None:
            raise UsageError("--into needs --merge SRC [SRC ...]")
        if args.task is None:
            raise UsageError("the following arguments are required: --task (or --merge SRC [SRC ...] --into ID)")
        return
    if args.into is None:
        raise UsageError("--merge needs --into DATASET_ID")
    given = {"--task": args.task, "--set": args.sets, "--preview": args.preview}
    extra = [flag for flag, value in given.items() if value]
    if extra:
        raise UsageError(f"--merge takes no {', '.join(extra)}: the sources' metadata names the task and variant")


def parse_variant(sets: Sequence[str]) -> dict[str, Any]:
    """`["distractors=2", "appearance=expert"]` -> `{"distractors": 2, "appearance": "expert"}` (YAML values)."""
    variant: dict[str, Any] = {}
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. distractors=2")
        try:
            variant[key.strip()] = yaml.safe_load(text) if text else ""
        except yaml.YAMLError:
            variant[key.strip()] = text
    return variant


def _check_counts(args: argparse.Namespace) -> None:
    check_episode_counts(args.episodes, args.holdout)
    if args.workers < 1:
        raise ValueError(f"--workers {args.workers}: expected at least 1")


@contextlib.contextmanager
def _progress(interactive: bool) -> Iterator[Track]:
    """Progress callbacks: a rich bar on a terminal, else a plain line every tenth of the episodes."""
    if not interactive:

        def plain(label: str, total: int) -> Callable[[int, int], None]:
            every, last = max(1, total // 10), 0

            def update(attempts: int, kept: int) -> None:
                nonlocal last
                if kept != last and (kept % every == 0 or kept == total):
                    print(f"[demos] {label}: {kept}/{total} kept, expert success {kept / attempts:.0%}", flush=True)
                last = kept

            return update

        yield plain
        return

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[rate]}"))
    with Progress(*columns, TimeElapsedColumn()) as bar:

        def rich(label: str, total: int) -> Callable[[int, int], None]:
            task = bar.add_task(label, total=total, rate="")

            def update(attempts: int, kept: int) -> None:
                bar.update(task, completed=kept, rate=f"expert success {kept / attempts:.0%} ({kept}/{attempts})")

            return update

        yield rich


def _preview(task: str, variant: dict[str, Any], path: str) -> int:
    try:
        from trail.tasks.preview import render_preview
    except ImportError as error:
        print(f"{PROG}: error: --preview needs trail.tasks.preview ({error})", file=sys.stderr)
        return 2
    try:
        render_preview([(task, variant)], Path(path))
    except OSError as error:
        return fail(PROG, error)
    print(f"{PROG}: wrote preview {path}", flush=True)
    return 0


def _merge(sources: Sequence[str], dataset_id: str, out: str | None, force: bool) -> int:
    """Merge `sources` into `dataset_id` under `out`; every refusal is one line and exit code 2."""
    from trail.demos.episodes import DemoError
    from trail.demos.loading import count_episodes
    from trail.demos.merging import merge_datasets
    from trail.demos.store import datasets_root

    root = datasets_root(out)
    try:
        counts = [count_episodes(source, root) for source in sources]
        merge_datasets(sources, dataset_id, root, force=force)
    except DemoError as error:
        return fail(PROG, error)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    parts = ", ".join(f"{count} from {source}" for source, count in zip(sources, counts, strict=True))
    print(f"{PROG}: wrote {dataset_id} under {root}: {sum(counts)} episodes ({parts})", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        _check_mode(args)
        variant = parse_variant(args.sets)
        _check_counts(args)
    except (UsageError, ValueError) as error:
        return fail(PROG, error)
    if args.merge is not None:
        return _merge(args.merge, args.into, args.out, args.force)

    # The task modules (MuJoCo, dm_control, Minari) load only now, so --help and usage errors stay fast.
    from trail.demos.episodes import DemoError
    from trail.demos.record import HOLDOUT_SEED_OFFSET, record
    from trail.demos.store import check_writable, dataset_ids, datasets_root, write_dataset
    from trail.tasks.registry import TaskError, resolve

    try:
        resolve(args.task, variant)
        if args.preview:
            return _preview(args.task, variant, args.preview)
        root = datasets_root(args.out)
        train_id, holdout_id = dataset_ids(args.task, variant)
        wanted = [(train_id, args.episodes, args.seed)]
        if args.holdout:
            wanted.append((holdout_id, args.holdout, args.seed + HOLDOUT_SEED_OFFSET))
        for dataset_id, _, _ in wanted:
            check_writable(dataset_id, root, args.force)
    except (TaskError, DemoError) as error:
        return fail(PROG, error)

    start = time.monotonic()
    try:
        # Both splits are recorded before either is written, so a failed holdout leaves no train dataset.
        with _progress(sys.stdout.isatty()) as track:
            recordings = [
                record(
                    args.task,
                    count,
                    seed=seed,
                    workers=args.workers,
                    variant=variant,
                    progress=track(dataset_id, count),
                )
                for dataset_id, count, seed in wanted
            ]
        for (dataset_id, _, seed), recording in zip(wanted, recordings, strict=True):
            extra = {"trail_first_seed": seed, "trail_attempts": recording.attempts}
            write_dataset(
                dataset_id, recording.episodes, root, task=args.task, variant=variant, force=args.force, metadata=extra
            )
    except DemoError as error:
        return fail(PROG, error, 1)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130

    kept = sum(len(r.episodes) for r in recordings)
    attempts = sum(r.attempts for r in recordings)
    pairs = zip(wanted, recordings, strict=True)
    written = " and ".join(f"{dataset_id} ({len(r.episodes)} episodes)" for (dataset_id, _, _), r in pairs)
    print(
        f"{PROG}: wrote {written} under {root}; kept {kept}, discarded {attempts - kept}; "
        f"expert success rate {kept / attempts:.1%}; {time.monotonic() - start:.1f}s",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
