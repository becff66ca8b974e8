"""Loopback helpers the tests and the benchmarks share (free ports, a GET that waits for its server)."""

from __future__ import annotations

import socket
import time
import urllib.request


def free_port() -> int:
    """A TCP port nothing listens on at 127.0.0.1 now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def get(url: str, deadline: float, pause: float = 0.2) -> bytes:
    """GET `url`, retrying until it answers or `deadline` (time.monotonic) passes, then raising its OSError."""
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                return response.read()
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(pause)
