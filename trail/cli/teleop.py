"""``trail-teleop``: record human demonstrations of a task from a local web page, into Minari datasets."""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import errno
import signal
import socket
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from trail.cli.common import Parser, UsageError, add_set_argument, check_episode_counts, fail
from trail.cli.demos import parse_variant

PROG = "trail-teleop"
DEFAULT_PORT = 8765


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Serve a page on 127.0.0.1 that shows the task's cameras live and drives its robot from the "
        "keyboard, a gamepad or a SpaceMouse at the task's control rate; kept episodes become Minari datasets "
        "trail/<task>[-<variant>]/teleop-v0 (train) and .../teleop-holdout-v0 (holdout). An interrupted session "
        "keeps its kept episodes: run the same command again to go on.",
    )
    parser.add_argument("--task", required=True, help="task name, e.g. jaco/lift (see trail.tasks.names())")
    parser.add_argument("--out", required=True, metavar="DIR", help="datasets root (MINARI_DATASETS_PATH layout)")
    parser.add_argument("--episodes", type=int, default=10, metavar="N", help="train episodes to keep (default 10)")
    parser.add_argument("--holdout", type=int, default=2, metavar="M", help="holdout episodes to keep (0: none)")
    parser.add_argument("--seed", type=int, default=0, help="first train seed; holdout seeds start 1,000,000 later")
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"page port on 127.0.0.1 (default {DEFAULT_PORT})"
    )
    parser.add_argument("--view-size", type=int, default=256, metavar="PX",
                        help="rendered view per camera on the page (0: the 64x64 observations, scaled)")  # fmt: skip
    access = parser.add_mutually_exclusive_group()
    access.add_argument("--token", metavar="TOKEN",
                        help="the token the page's URL carries (default: a new random one each run)")  # fmt: skip
    access.add_argument("--no-token", action="store_true",
                        help="no token: any local process may drive it (unsafe on a shared machine)")  # fmt: skip
    parser.add_argument("--spacemouse", action="store_true", help="also read a 3Dconnexion SpaceMouse (refused "
                        "without the spacemouse extra, pip install -e '.[spacemouse]', the system's libhidapi "
                        "and a device)")  # fmt: skip
    parser.add_argument("--force", action="store_true", help="replace datasets that already exist")
    add_set_argument(parser, "sets", "task variant option, e.g. --set distractors=2 --set episode_length=100")
    return parser


def _check(args: argparse.Namespace) -> None:
    check_episode_counts(args.episodes, args.holdout)
    if args.token is not None and (len(args.token) < 16 or not args.token.isascii() or not args.token.isprintable()
                                   or any(c in args.token for c in " &#%?/")):  # fmt: skip
        raise ValueError(f"--token {args.token!r}: expected at least 16 printable ASCII characters, none of ' &#%?/'")
    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port {args.port}: expected a port from 1 to 65535")
    if args.view_size != 0 and not 64 <= args.view_size <= 1024:
        raise ValueError(f"--view-size {args.view_size}: expected 0 or 64 to 1024 pixels")


def _check_port(port: int) -> None:
    """Fail before the env is built if another process listens on the port (bound as the server binds it)."""
    from trail.teleop.server import HOST

    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((HOST, port))
        except OSError as error:
            reason = "is in use" if error.errno == errno.EADDRINUSE else f"cannot be bound ({error.strerror})"
            raise ValueError(f"--port {port}: {HOST}:{port} {reason}; expected a free port") from None


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        variant = parse_variant(args.sets)
        _check(args)
    except (UsageError, ValueError) as error:
        return fail(PROG, error)

    from trail.demos.episodes import DemoError
    from trail.demos.store import check_writable, datasets_root
    from trail.tasks.registry import TaskError, resolve
    from trail.teleop.session import TeleopSession, splits

    try:
        resolve(args.task, variant)
        root = datasets_root(args.out)
        wanted = splits(args.task, variant, args.episodes, args.holdout, args.seed)
        for split in wanted:
            check_writable(split.dataset_id, root, args.force)
        _check_port(args.port)
        spacemouse = None
        if args.spacemouse:
            from trail.teleop.spacemouse import SpaceMouse

            spacemouse = SpaceMouse.open()
    except (TaskError, DemoError, ValueError) as error:
        return fail(PROG, error)

    # The env renders on this one thread for the whole session (a GL context belongs to its thread).
    env_thread = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="teleop-env")
    try:
        session = env_thread.submit(TeleopSession, args.task, variant, wanted, root, view_size=args.view_size).result()
    except (TaskError, DemoError, ValueError) as error:
        return fail(PROG, error)
    # Ctrl-C stops the session even where it was started with SIGINT ignored (a script's background job).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return _serve(args, session, env_thread, spacemouse)
    finally:
        if spacemouse is not None:
            spacemouse.close()
        env_thread.submit(session.close).result()
        env_thread.shutdown()


def _serve(args: argparse.Namespace, session: Any, env_thread: Any, spacemouse: Any) -> int:
    from trail.teleop.server import TeleopServer

    written: list[Path] = []

    def write(latency: dict[str, float]) -> None:
        written.extend(session.write(force=args.force, latency=latency))

    from trail.teleop.guard import new_token

    token = None if args.no_token else (args.token or new_token())
    server = TeleopServer(session, env_thread, args.port, token=token, extra_command=spacemouse and spacemouse.command,
                          on_done=write)  # fmt: skip
    if session.resumed:
        print(
            f"{PROG}: resuming: {session.resumed} episodes kept earlier, staged in {session.staging.path}", flush=True
        )
    print(f"{PROG}: open {server.url} to drive {args.task} ({1 / session.period:.0f} Hz); Ctrl-C stops", flush=True)
    try:
        asyncio.run(server.serve())
    except OSError as error:
        print(f"{PROG}: error: --port {args.port}: {error.strerror or error}; expected a free port", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        kept = sum(len(v) for v in session.kept.values())
        where = f"staged in {session.staging.path}" if kept else "nothing was staged"
        print(f"{PROG}: interrupted: {kept} kept episodes {where}; run the same command again to go on",
              file=sys.stderr)  # fmt: skip
        return 130
    finally:
        latency = server.latency_summary()
        if latency["count"]:
            print(f"{PROG}: key-to-frame latency median {latency['median_ms']} ms, 95th percentile "
                  f"{latency['p95_ms']} ms over {latency['count']} commands", flush=True)  # fmt: skip
    if server.error is not None:
        what = "writing the datasets" if session.done else "the session"
        print(f"{PROG}: error: {what} failed: {type(server.error).__name__}: {server.error}", file=sys.stderr)
        if not session.done:
            print(f"{PROG}: kept episodes stay staged in {session.staging.path}", file=sys.stderr)
        return 1
    counts = ", ".join(
        f"{path} ({len(session.kept[s.name])} episodes)" for s, path in zip(session.wanted, written, strict=True)
    )
    print(f"{PROG}: wrote {counts}; discarded {session.discarded}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
