"""How many values loaded YAML holds once its aliases are expanded: a few lines of anchors can stand for
billions, which every walk of the data (validation, a repr in an error message, a JSON dump) then visits."""

from __future__ import annotations

from typing import Any

MAX_VALUES = 10_000  # a resolved config holds about 200, an experiment spec fewer


def too_large(data: Any, limit: int = MAX_VALUES) -> bool:
    """Whether `data` holds more than `limit` values, each alias counted as often as it is reached (a
    self-referencing alias reaches the limit too); stops counting there, so the check itself stays cheap."""
    count, pending = 0, [data]
    while pending:
        value = pending.pop()
        count += 1
        if count > limit:
            return True
        if isinstance(value, dict):
            pending += [*value.keys(), *value.values()]
        elif isinstance(value, list | tuple | set | frozenset):
            pending.extend(value)
    return False
