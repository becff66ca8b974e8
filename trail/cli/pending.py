"""Entry points whose features land in later issues: each parses --help and says where it stands."""

from __future__ import annotations

import argparse
import sys

_PENDING = {
    "trail-experiment": "runs method x task x seed matrices and reports them (experiments issue)",
}


def _pending(prog: str) -> int:
    parser = argparse.ArgumentParser(prog=prog, description=f"{prog} {_PENDING[prog]}. Not available yet.")
    parser.parse_known_args()
    print(f"{prog}: not available yet: {_PENDING[prog]}", file=sys.stderr)
    return 2


def experiment() -> int:
    return _pending("trail-experiment")
