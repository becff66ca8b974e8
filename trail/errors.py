"""How a caught exception becomes part of a one-line error message."""

from __future__ import annotations


def first_line(error: BaseException, limit: int = 200) -> str:
    """The exception's type and the first line of its text, cut to `limit` characters: what a reader that
    refuses a damaged file says about the failure underneath."""
    text = (str(error).strip().splitlines() or [""])[0][:limit]
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
