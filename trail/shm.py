"""Named shared-memory segments as the local backend uses them: created with a recognisable name, released once."""

from __future__ import annotations

import contextlib
import os
import secrets
from multiprocessing import shared_memory


def segment_name(kind: str) -> str:
    """`trail-<kind>-<pid>-<random>`: unique, and easy to spot in /dev/shm."""
    return f"trail-{kind}-{os.getpid()}-{secrets.token_hex(4)}"


def release(segment: shared_memory.SharedMemory, owner: bool) -> None:
    """Detach from `segment`; its owner also unlinks it (already gone is fine). Drop numpy views first."""
    segment.close()
    if owner:
        with contextlib.suppress(FileNotFoundError):
            segment.unlink()
