"""Who may use the teleop page: requests naming this server's own host and origin, with the run's token.

Binding to 127.0.0.1 is not enough: a browser lets any page the operator has open connect to a localhost
websocket, and a DNS-rebinding page can read localhost's HTTP answers. So, as Jupyter's server does, every
request must carry a Host of 127.0.0.1:PORT or localhost:PORT, an Origin (where the client sends one) of
http:// and the same, and the token printed in the page's URL (as ?token=, or the cookie the page sets).
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass

COOKIE = "trail_teleop_token"


def new_token() -> str:
    """A random token for one run: 32 URL-safe characters (192 bits)."""
    return secrets.token_urlsafe(24)


@dataclass(frozen=True)
class Guard:
    """The checks for a server on 127.0.0.1:`port`; `token` None turns the token check off (--no-token)."""

    port: int
    token: str | None

    @property
    def hosts(self) -> frozenset[str]:
        return frozenset({f"127.0.0.1:{self.port}", f"localhost:{self.port}"})

    def refusal(
        self, host: str | None, origin: str | None, query_token: str | None, cookie_token: str | None
    ) -> str | None:
        """Why a request with these headers and tokens is refused, or None when it is allowed."""
        if host not in self.hosts:
            return f"Host {host!r} is not this server's (expected one of {sorted(self.hosts)})"
        if origin is not None and origin not in {f"http://{name}" for name in self.hosts}:
            return f"Origin {origin!r} is not this server's page"
        if self.token is None:
            return None
        for given in (query_token, cookie_token):
            if given is not None and secrets.compare_digest(given.encode(), self.token.encode()):
                return None
        return "missing or wrong token: open the URL trail-teleop printed, with its ?token="
