"""Every test waits for an event, not for a time: a `time.sleep(...)` followed by an assertion, or an assertion
that bounds a wall-clock time, passes or fails by the machine's speed. This guard finds both in tests/, outside
a short allow-list whose every entry says why it cannot fail for want of speed."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
CLOCKS = {"time", "monotonic", "perf_counter", "monotonic_ns", "time_ns", "perf_counter_ns"}
# Keys and names that hold a measured duration: an ordering bound on one is a wall-clock bound.
DURATIONS = {"wall", "wall_seconds", "elapsed", "duration", "took"}
ORDER = (ast.Lt, ast.LtE, ast.Gt, ast.GtE)

# (file under tests/, function, rule) -> why it holds on a machine of any speed.
ALLOWED = {
    ("cli/test_teleop.py", "_record", "sleep then assert"): (
        "a negative check: nothing may step while the episode is paused; it can fail only if something steps, "
        "never because the machine is slow"
    ),
    ("learner/test_checkpoint.py", "test_the_manifest_records_when_the_save_began", "wall-clock bound"): (
        "an ordering of timestamps (before <= written <= after), true at any speed"
    ),
    ("launch/test_supervision.py", "test_a_heartbeat_touches_its_file_at_most_once_a_period", "wall-clock bound"): (
        "a start stamped 3 s in the past: the silence measured from it only grows, at any speed"
    ),
}


def _is_sleep(node: ast.stmt) -> bool:
    if not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)):
        return False
    function = node.value.func
    return (isinstance(function, ast.Attribute) and function.attr == "sleep") or (
        isinstance(function, ast.Name) and function.id == "sleep"
    )


def _reads_a_clock(node: ast.AST) -> bool:
    for inner in ast.walk(node):
        function = inner.func if isinstance(inner, ast.Call) else None
        clock = isinstance(function, ast.Attribute) and function.attr in CLOCKS
        if clock and isinstance(function.value, ast.Name) and function.value.id == "time":
            return True
    return False


def _names_a_duration(node: ast.AST) -> bool:
    for inner in ast.walk(node):
        if isinstance(inner, ast.Name) and inner.id in DURATIONS:
            return True
        if isinstance(inner, ast.Constant) and inner.value in DURATIONS:  # row["wall"], state["wall_seconds"]
            return True
    return False


def _a_deadline(node: ast.AST) -> bool:
    """`deadline`, `self.deadline`: the hang guard of a polling loop (`assert time.monotonic() < deadline`)."""
    name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else ""
    return "deadline" in name


def _bounds_a_duration(test: ast.AST) -> bool:
    for compare in (n for n in ast.walk(test) if isinstance(n, ast.Compare)):
        if not all(isinstance(op, ORDER) for op in compare.ops):
            continue
        operands = [compare.left, *compare.comparators]
        if any(_a_deadline(operand) for operand in operands):
            continue
        if any(_reads_a_clock(operand) or _names_a_duration(operand) for operand in operands):
            return True
    return False


def timed_waits(source: str) -> list[tuple[int, str, str]]:
    """(line, enclosing function, rule) of every sleep-then-assert and every wall-clock bound in `source`."""
    found: list[tuple[int, str, str]] = []

    def visit(node: ast.AST, function: str) -> None:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            function = node.name
        for field in ("body", "orelse", "finalbody", "handlers"):
            block = getattr(node, field, None)
            if isinstance(block, list):
                for before, after in itertools.pairwise(block):
                    if isinstance(before, ast.stmt) and _is_sleep(before) and isinstance(after, ast.Assert):
                        found.append((after.lineno, function, "sleep then assert"))
        if isinstance(node, ast.Assert) and _bounds_a_duration(node.test):
            found.append((node.lineno, function, "wall-clock bound"))
        for child in ast.iter_child_nodes(node):
            visit(child, function)

    visit(ast.parse(source), "<module>")
    return found


@pytest.mark.parametrize(
    "source",
    [
        "def t():\n    go()\n    time.sleep(0.5)\n    assert done()\n",
        "def t():\n    with x:\n        sleep(1)\n        assert not alive()\n",
        "def t():\n    start = time.monotonic()\n    run()\n    assert time.monotonic() - start < 60\n",
        "def t():\n    assert rows[0]['wall'] <= 1200\n",
        "def t():\n    assert state['wall_seconds'] <= 150 + 30\n",
        "def t():\n    elapsed = stop - start\n    assert 0.02 < elapsed < 0.2\n",
        "def t():\n    assert time.perf_counter() > begun + 1\n",
    ],
)
def test_a_sleep_before_an_assertion_or_a_wall_clock_bound_is_found(source):
    assert timed_waits(source), source


@pytest.mark.parametrize(
    "source",
    [
        "def t():\n    while not done():\n        assert time.monotonic() < deadline\n        time.sleep(0.2)\n",
        "def t():\n    while not done():\n        time.sleep(0.2)\n    assert result() == 3\n",
        "def t():\n    assert curve.wall_seconds.tolist() == [1.0, 21.0]\n",
        "def t():\n    time.sleep(0.01)\n    x = 1\n",
        "def t():\n    assert self.deadline > time.monotonic()\n",
    ],
)
def test_polling_with_a_deadline_and_equalities_are_left_alone(source):
    assert timed_waits(source) == [], source


def test_no_test_waits_for_a_time_outside_the_allow_list():
    found, used = [], set()
    for path in sorted(TESTS.rglob("*.py")):
        relative = path.relative_to(TESTS).as_posix()
        for line, function, rule in timed_waits(path.read_text()):
            if (relative, function, rule) in ALLOWED:
                used.add((relative, function, rule))
            else:
                found.append(f"tests/{relative}:{line} in {function}: {rule}")
    assert found == [], "wait for the event instead (see tests/launch/runs.py wait_for):\n" + "\n".join(found)
    assert used == set(ALLOWED), f"allow-list entries that match nothing any more: {set(ALLOWED) - used}"
