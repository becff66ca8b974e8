"""Work-arounds for bugs of the CPython releases TRAIL runs on, installed once when `trail` is imported.

One so far: before 3.11.8 and 3.12.2 the AST constructor kept its recursion depth in one counter per
interpreter, so two threads in ``ast.parse`` at once corrupted each other's count whenever a garbage collection
inside one let the other run, and one raised "SystemError: AST constructor recursion depth mismatch"
(CPython gh-106905). A launcher parses in more than one thread: ``np.load``'s header ``literal_eval`` in the
recorder, ``inspect.signature`` and matplotlib's rc file in the main thread.
"""

from __future__ import annotations

import ast
import functools
import sys
import threading
from collections.abc import Callable
from typing import Any

# Reentrant: a finalizer that a collection runs inside a parse may parse again in the same thread.
_PARSE_LOCK = threading.RLock()


def ast_parse_is_thread_safe(version: tuple[int, ...] = tuple(sys.version_info[:3])) -> bool:
    """Whether `version` of CPython lets two threads run ``ast.parse`` at once (gh-106905 fixed in 3.11.8, 3.12.2)."""
    release = tuple(version[:3])
    return not ((3, 11) <= release < (3, 11, 8) or (3, 12) <= release < (3, 12, 2))


def _one_at_a_time(parse: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(parse)
    def parse_alone(*args: Any, **kwargs: Any) -> Any:
        with _PARSE_LOCK:
            return parse(*args, **kwargs)

    return parse_alone


def serialize_ast_parse() -> bool:
    """On a release where concurrent parses corrupt each other, make ``ast.parse`` (and ``ast.literal_eval``,
    ``inspect.signature`` and the rest that call it) run in one thread at a time. Returns whether it is guarded.

    ``compile(..., ast.PyCF_ONLY_AST)`` called directly bypasses it: anyio does, when MLflow imports it, in the
    tracking process, where no other thread parses (trail.tracking.forwarder)."""
    if ast_parse_is_thread_safe():
        return False
    if not hasattr(ast.parse, "__wrapped__"):  # once per process, however often trail is reloaded
        ast.parse = _one_at_a_time(ast.parse)
    return True
