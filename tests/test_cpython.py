"""The guard against CPython gh-106905: two threads in ``ast.parse`` at once (tests/ast_race.py makes them meet
inside the parse every time, in a process of its own)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from trail.cpython import ast_parse_is_thread_safe

ROOT = Path(__file__).resolve().parents[1]


def race(mode: str) -> dict:
    command = [sys.executable, "-m", "tests.ast_race", mode]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    return json.loads(result.stdout)


@pytest.mark.parametrize(
    "version, safe",
    [((3, 11, 0), False), ((3, 11, 7), False), ((3, 11, 8), True), ((3, 12, 1), False), ((3, 12, 2), True),
     ((3, 13, 0), True), ((3, 11, 7, "final", 0), False)],
)  # fmt: skip
def test_the_releases_with_the_bug_are_3_11_before_3_11_8_and_3_12_before_3_12_2(version, safe):
    assert ast_parse_is_thread_safe(version) is safe


def test_this_interpreter_has_the_bug_exactly_when_the_release_says_so():
    raw = race("raw")
    assert raw["interruptions"] > 0  # the second thread parsed inside the main thread's parse
    if ast_parse_is_thread_safe():
        assert raw["errors"] == []
    else:
        assert raw["errors"] and all("recursion depth mismatch" in e for e in raw["errors"]), raw["errors"]


def test_with_trail_imported_a_parse_that_meets_another_waits_for_it_and_both_succeed():
    guarded = race("guarded")
    assert guarded["errors"] == []
    assert guarded["interruptions"] > 0
    if ast_parse_is_thread_safe():
        assert not guarded["guarded"]  # nothing to guard: ast.parse is CPython's own
    else:
        assert guarded["guarded"]
        assert guarded["order"] == ["main", "second"]  # the second parse waited for the first to end


def test_the_guard_keeps_ast_parse_what_it_was():
    import trail  # noqa: F401

    tree = ast.parse("x = (1, 'a')", filename="<t>", mode="exec", type_comments=True)
    flags = ast.PyCF_ONLY_AST | ast.PyCF_TYPE_COMMENTS
    assert ast.dump(tree) == ast.dump(compile("x = (1, 'a')", "<t>", "exec", flags))
    assert ast.literal_eval("{'k': [1, 2.5, None]}") == {"k": [1, 2.5, None]}
    with pytest.raises(SyntaxError):
        ast.parse("x = (")
    assert ast.parse.__name__ == "parse" and ast.parse.__doc__
