"""Print one of README.md's set-up commands exactly as it stands, for .ci/run to execute.

A command is the body of the fenced code block that follows a `<!-- readme-command: NAME -->` line in README.md
(the marker is an HTML comment, so readers of the page never see it). Usage: python3 .ci/readme_commands.py NAME
(NAME: main, the install and default run; test, the install and test run). Exits 2 naming what is missing.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
MARKER = re.compile(r"^<!-- readme-command: (?P<name>[a-z]+) -->\n```[a-z]*\n(?P<body>.*?)\n```$", re.M | re.S)


def commands(text: str) -> dict[str, str]:
    """Every marked command of a README's text, by name (a name marked twice is an error)."""
    found: dict[str, str] = {}
    for match in MARKER.finditer(text):
        if match["name"] in found:
            raise ValueError(f"README.md marks readme-command {match['name']!r} twice: expected once")
        found[match["name"]] = match["body"]
    return found


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python3 .ci/readme_commands.py NAME", file=sys.stderr)
        return 2
    try:
        found = commands(README.read_text())
    except ValueError as error:
        print(f"readme_commands: {error}", file=sys.stderr)
        return 2
    if argv[0] not in found:
        known = ", ".join(sorted(found)) or "none"
        print(f"readme_commands: no command {argv[0]!r} in {README.name}: expected one of {known}", file=sys.stderr)
        return 2
    print(found[argv[0]])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
