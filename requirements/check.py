"""Print what this environment has installed, as `pip freeze` would, and fail unless it is the locked set.

Every installed distribution must be in requirements/constraints.txt at exactly its locked version. Three are
not locked there and not checked here: the installer (pip), this project (trail) and torch, which the install
commands pin on their own (`pip install torch==...`, the CPU build first).
Run with the environment's own Python: `python requirements/check.py`.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

LOCK = Path(__file__).with_name("constraints.txt")
UNLOCKED = {"pip", "trail", "torch"}


def canonical(name: str) -> str:
    """PEP 503 normalised name: `Jinja2`, `typing_extensions` -> `jinja2`, `typing-extensions`."""
    return re.sub(r"[-_.]+", "-", name).lower()


def locked(text: str) -> dict[str, str]:
    """`name==version` lines of a pip-compile output (comments, options and markers aside)."""
    pins = {}
    for line in text.splitlines():
        match = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)", line)
        if match:
            pins[canonical(match[1])] = match[2]
    return pins


def installed() -> dict[str, str]:
    return {canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}


def mismatches(have: dict[str, str], pins: dict[str, str]) -> list[str]:
    """One line per installed distribution that the lock does not pin at its version."""
    problems = []
    for name, version in sorted(have.items()):
        if name in UNLOCKED:
            continue
        if name not in pins:
            problems.append(f"{name}=={version} is installed but not in {LOCK.name}")
        elif pins[name] != version:
            problems.append(f"{name}=={version} is installed, {LOCK.name} pins {pins[name]}")
    return problems


def main() -> int:
    have = installed()
    for name, version in sorted(have.items()):
        print(f"{name}=={version}")
    problems = mismatches(have, locked(LOCK.read_text()))
    for problem in problems:
        print(f"lock: {problem}", file=sys.stderr)
    if problems:
        return 1
    print(f"lock: all {len(have) - len(UNLOCKED & have.keys())} installed distributions match {LOCK}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
