"""What every trail command line shares: usage errors as one line (exit code 2), not argparse's usage block."""

from __future__ import annotations

import argparse


class UsageError(Exception):
    """A command-line mistake: printed as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)
