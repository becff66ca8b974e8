"""What every trail command line shares: usage errors as one line (exit code 2), not argparse's usage block."""

from __future__ import annotations

import argparse
import sys


class UsageError(Exception):
    """A command-line mistake: printed as one line, exit code 2."""


def fail(prog: str, error: BaseException | str, code: int = 2) -> int:
    """Print `error` as the command's one line on stderr and return its exit code (2: the command line's fault)."""
    print(f"{prog}: error: {error}", file=sys.stderr)
    return code


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def add_checkpoint_argument(parser: argparse.ArgumentParser) -> None:
    """The ``--checkpoint`` option of the commands that read a run's checkpoint, in the same forms everywhere."""
    parser.add_argument("--checkpoint", metavar="STEP|PATH", help="the learner step of a kept checkpoint, or a "
                        "checkpoint directory or its learner.pt (default: the run's latest)")  # fmt: skip


def add_set_argument(parser: argparse.ArgumentParser, dest: str, help: str) -> None:
    """The repeatable ``--set KEY=VALUE`` option every command has, collected into ``dest``."""
    text = f"{help} (repeatable)"
    parser.add_argument("--set", dest=dest, action="append", default=[], metavar="KEY=VALUE", help=text)


def check_episode_counts(episodes: int, holdout: int) -> None:
    """The ``--episodes`` and ``--holdout`` counts the commands that record demonstrations take (ValueError)."""
    if episodes < 1:
        raise ValueError(f"--episodes {episodes}: expected at least 1")
    if holdout < 0:
        raise ValueError(f"--holdout {holdout}: expected 0 or more")
