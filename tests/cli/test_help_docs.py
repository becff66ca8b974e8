"""Every command's --help and its docs agree: each flag it offers is in its doc, and each flag a doc gives a
command in a shell block is one the command has."""

from __future__ import annotations

import argparse
import importlib
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# Where each command is documented: its flags are all in this page.
DOCS = {
    "trail-launch": "docs/launch.md",
    "trail-demos": "docs/tasks.md",
    "trail-eval": "docs/own-task.md",
    "trail-dashboard": "docs/dashboard.md",
    "trail-plot": "docs/dashboard.md",
    "trail-experiment": "docs/experiments.md",
    "trail-teleop": "docs/teleop.md",
    "trail-export": "docs/own-task.md",
    "trail-track": "docs/tracking.md",
}


def parser(command: str) -> argparse.ArgumentParser:
    return importlib.import_module(f"trail.cli.{command.removeprefix('trail-')}").parser()


def flags(command: str) -> set[str]:
    return {s for action in parser(command)._actions for s in action.option_strings if s.startswith("--")}


def test_every_console_script_has_a_doc():
    text = (ROOT / "pyproject.toml").read_text()
    scripts = set(re.findall(r"^(trail-[a-z]+) = ", text, flags=re.M))
    assert scripts == set(DOCS)


@pytest.mark.parametrize("command", sorted(DOCS))
def test_every_flag_of_the_help_is_in_the_commands_doc(command):
    text = (ROOT / DOCS[command]).read_text()
    missing = sorted(f for f in flags(command) - {"--help"} if not re.search(re.escape(f) + r"(?![\w-])", text))
    assert not missing, f"{command}: {DOCS[command]} does not mention {missing}"


def fenced(text: str) -> list[tuple[str, str]]:
    """The doc's fenced blocks as (language, body), fences paired in order."""
    blocks, language, body = [], None, []
    for line in text.splitlines():
        if line.startswith("```"):
            if language is None:
                language, body = line[3:].strip(), []
            else:
                blocks.append((language, "\n".join(body) + "\n"))
                language = None
        elif language is not None:
            body.append(line)
    return blocks


def shell_commands(text: str) -> list[list[str]]:
    """Every command line of the doc's shell blocks (continuations joined, comments and env assignments dropped),
    as words."""
    found = []
    for block in (body for language, body in fenced(text) if language in ("", "bash", "sh", "shell", "console")):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #")[0].strip().removeprefix("$ ")
            if not line or line.startswith("#"):
                continue
            try:
                words = shlex.split(line)
            except ValueError:  # a fragment with a placeholder that is not shell
                continue
            for part in " ".join(words).split(" && "):
                tokens = [w for w in part.split() if not re.match(r"^[A-Z_]+=", w)]
                if tokens and tokens[0] in DOCS:
                    found.append(tokens)
    return found


def test_the_shell_blocks_are_found():
    commands = shell_commands((ROOT / "docs/own-task.md").read_text())
    assert ["trail-export", "--run-dir", "runs/reacher", "--out", "policy.pt"] in commands


@pytest.mark.parametrize("page", ["README.md", *sorted(p.name for p in (ROOT / "docs").glob("*.md"))])
def test_each_flag_a_doc_gives_a_command_is_one_it_has(page):
    path = ROOT / page if page == "README.md" else ROOT / "docs" / page
    unknown = []
    for words in shell_commands(path.read_text()):
        known = flags(words[0])
        unknown += [f"{words[0]} {w}" for w in words[1:] if w.startswith("--") and w.split("=")[0] not in known]
    assert not unknown, f"{page}: {unknown}"
