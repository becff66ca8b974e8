"""Two threads parsing at once, the way CPython gh-106905 bites, made to happen every time: run as
``python -m tests.ast_race raw|guarded``; prints one JSON line.

The main thread parses a long module. At each garbage collection inside that parse a callback (in the main
thread) has a second thread parse a short expression from a deeper stack, and waits until that thread has
finished, or has entered trail's guard (where it waits for the main thread's parse). `raw` parses with
``compile(..., PyCF_ONLY_AST)``, which no guard covers; `guarded` imports trail and calls ``ast.parse``.
"""

from __future__ import annotations

import ast
import gc
import json
import sys
import threading
from types import FrameType
from typing import Any

SOURCE = "\n".join(f"x{i} = [{i}, ({i}, {{'k': {i}}})]" for i in range(4000))


def nested(depth: int, parse: Any) -> Any:
    return parse() if depth == 0 else nested(depth - 1, parse)


def main(mode: str) -> dict[str, Any]:
    if mode == "guarded":
        import trail  # noqa: F401  (installs the guard)

        guard = ast.parse.__code__ if hasattr(ast.parse, "__wrapped__") else None
        parse_module = lambda: ast.parse(SOURCE)  # noqa: E731
    else:
        guard = None
        parse_module = lambda: compile(SOURCE, "<race>", "exec", ast.PyCF_ONLY_AST)  # noqa: E731
    go, handed_back, done = threading.Event(), threading.Event(), threading.Event()
    stop, order, errors, interruptions = [], [], [], [0]

    def profile(frame: FrameType, event: str, arg: Any) -> None:
        if event == "call" and frame.f_code is guard:
            handed_back.set()  # it waits in the guard until the main thread's parse is over

    def second() -> None:
        sys.setprofile(profile)
        while True:
            go.wait()
            go.clear()
            if stop:
                return
            try:
                value = nested(60, lambda: ast.literal_eval("{'a': [1, (2, 3)]}"))
                order.append("second" if value == {"a": [1, (2, 3)]} else f"second parsed {value!r}")
            except SystemError as error:
                errors.append(f"second: {error}")
            done.set()
            handed_back.set()

    def on_collection(phase: str, info: dict[str, int]) -> None:
        main_parse = threading.current_thread() is threading.main_thread() and parsing
        if phase != "start" or not main_parse or (interruptions[0] and not done.is_set()):
            return  # not in the parse, or the second thread still waits in the guard
        interruptions[0] += 1
        done.clear()
        handed_back.clear()
        go.set()
        handed_back.wait()

    worker = threading.Thread(target=second, daemon=True)
    worker.start()
    parsing = True
    gc.callbacks.append(on_collection)
    try:
        parse_module()
        order.append("main")
    except SystemError as error:
        errors.append(f"main: {error}")
    finally:
        parsing = False
        gc.callbacks.remove(on_collection)
    if interruptions[0]:
        done.wait()
    stop.append(True)
    go.set()
    worker.join()
    return {"errors": errors, "order": order, "interruptions": interruptions[0], "guarded": guard is not None}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])))
