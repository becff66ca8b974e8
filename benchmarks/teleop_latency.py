"""Key-to-frame latency of trail-teleop's page in headless Chromium, against the page's own ping in the same run.

For each task, a `trail-teleop` session (an episode long enough not to end) is driven over Chromium's DevTools
protocol: `--presses` key presses, each held 0.15-0.35 s and started at a random phase of the control period,
as a person's would be. The page measures each from the key event's timestamp to the paint after the first
frame whose step used that command (what it shows as "key -> frame"). The baseline is the page's ping: a
message the server answers at once with the current frame, measured the same way (transport, JPEG decode and
draw, without the wait for the next control step). The ratio is key-to-frame / ping, both medians.

    MUJOCO_GL=egl python benchmarks/teleop_latency.py [--tasks jaco/lift sawyer/lift] [--presses 40] [--json FILE]

Needs Chromium (`apt-get install chromium`). Goal: key-to-frame median < 100 ms on this machine.
"""

from __future__ import annotations

import argparse
import base64
import itertools
import json
import os
import random
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import websocket

from trail.testing import free_port, get

MOTION_KEYS = ("KeyW", "KeyS", "KeyA", "KeyD", "KeyR", "KeyF", "KeyQ", "KeyE")
_KEY_NAMES = {"Space": (" ", 32), "Enter": ("Enter", 13), "Backspace": ("Backspace", 8), "Escape": ("Escape", 27)}


def listening_addresses(port: int) -> set[str]:
    """The local IPv4 addresses a socket listens on at `port` (/proc/net/tcp, state 0A), e.g. {"127.0.0.1"}."""
    addresses = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        address, _, hex_port = fields[1].partition(":")
        if fields[3] == "0A" and int(hex_port, 16) == port:
            addresses.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return addresses


class Browser:
    """Headless Chromium and one DevTools connection to its page: navigate, evaluate, keys, screenshots."""

    def __init__(self, chromium: str, width: int = 1400, height: int = 860):
        self.port = free_port()
        self.process = subprocess.Popen(
            [chromium, "--headless", "--no-sandbox", "--hide-scrollbars", f"--window-size={width},{height}",
             f"--remote-debugging-port={self.port}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.calls = itertools.count(1)
        targets = json.loads(get(f"http://127.0.0.1:{self.port}/json", time.monotonic() + 60))
        self.attach(next(t for t in targets if t["type"] == "page"))

    @staticmethod
    def find() -> str | None:
        return shutil.which("chromium") or shutil.which("chromium-browser")

    def attach(self, target: dict) -> None:
        self.target = target
        self.connection = websocket.create_connection(target["webSocketDebuggerUrl"], timeout=60)

    def call(self, method: str, **params: object) -> dict:
        number = next(self.calls)
        self.connection.send(json.dumps({"id": number, "method": method, "params": params}))
        while (message := json.loads(self.connection.recv())).get("id") != number:
            pass
        if "error" in message:
            raise RuntimeError(f"DevTools {method}: {message['error']}")
        return message.get("result", {})

    def evaluate(self, expression: str) -> Any:
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def reopen(self, url: str) -> None:
        """Close the tab (its websocket goes with it), then open `url` in a new one."""
        self.connection.close()
        get(f"http://127.0.0.1:{self.port}/json/close/{self.target['id']}", time.monotonic() + 10)
        time.sleep(0.5)
        request = urllib.request.Request(f"http://127.0.0.1:{self.port}/json/new?{url}", method="PUT")
        with urllib.request.urlopen(request, timeout=10) as response:
            self.attach(json.loads(response.read()))

    def key(self, code: str, kind: str) -> None:
        """A key event as a keyboard sends it (`code` as KeyboardEvent.code: KeyW, Space, Enter, ...)."""
        key, virtual = _KEY_NAMES.get(code, (code[-1].lower(), ord(code[-1])))
        self.call("Input.dispatchKeyEvent", type=kind, key=key, code=code, windowsVirtualKeyCode=virtual,
                  text=key if kind == "keyDown" and len(key) == 1 else "")  # fmt: skip

    def hold(self, code: str, seconds: float) -> None:
        self.key(code, "keyDown")
        time.sleep(seconds)
        self.key(code, "keyUp")

    def press(self, code: str) -> None:
        self.hold(code, 0.0)

    def status(self) -> dict:
        """The page's last header from the server (state, step, kept, ...)."""
        return json.loads(self.evaluate("JSON.stringify(status)") or "null") or {}

    def wait(self, condition: Callable[[dict], bool], timeout: float = 180.0) -> dict:
        deadline = time.monotonic() + timeout
        while not condition(status := self.status()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"the page never got there: {status}")
            time.sleep(0.05)
        return status

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=30)


TOKEN = "benchmark-token-0123456789"  # given with --token, so the page's URL is known before the server prints it


def page_url(port: int) -> str:
    return f"http://127.0.0.1:{port}/?token={TOKEN}"


def serve(task: str, out: Path, port: int, length: int, episodes: int = 1) -> subprocess.Popen:
    """`trail-teleop` for `task` on `port`, writing under `out`, its episodes `length` steps long."""
    command = [sys.executable, "-m", "trail.cli.teleop", "--task", task, "--out", str(out), "--episodes",
               str(episodes), "--holdout", "0", "--set", f"episode_length={length}", "--port", str(port),
               "--token", TOKEN]  # fmt: skip
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _summary(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    return {"count": len(ordered), "median_ms": round(statistics.median(ordered), 1),
            "p95_ms": round(ordered[round(0.95 * (len(ordered) - 1))], 1), "max_ms": round(ordered[-1], 1)}  # fmt: skip


def measure(browser: Browser, task: str, out: Path, presses: int, rng: random.Random) -> dict[str, Any]:
    port = free_port()
    server = serve(task, out, port, length=100_000)
    url = page_url(port)
    try:
        get(url, time.monotonic() + 120)
        bound = sorted(listening_addresses(port))
        browser.open(url)
        status = browser.wait(lambda s: s.get("state") == "ready")
        period = status["period_ms"] / 1000.0
        for _ in range(presses):
            time.sleep(rng.uniform(0.0, period))  # a random phase of the control period
            browser.hold(rng.choice(MOTION_KEYS), rng.uniform(0.15, 0.35))
            time.sleep(0.2 + rng.uniform(0.0, period))
            browser.evaluate("ping()")
            time.sleep(0.15)
        time.sleep(0.5)
        keys, pings = browser.evaluate("latencies"), browser.evaluate("pingTimes")
        late = browser.status()["late_steps"]
    finally:
        server.send_signal(signal.SIGINT)  # nothing was kept: nothing to stage
        server.communicate(timeout=60)
    key, ping = _summary(keys), _summary(pings)
    return {"period_ms": 1000.0 * period, "key_to_frame": key, "ping": ping, "late_steps": late, "bound_to": bound,
            "ratio": round(key["median_ms"] / ping["median_ms"], 2)}  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["jaco/lift", "sawyer/lift"])
    parser.add_argument("--presses", type=int, default=40, help="key presses per task (each a press and a release)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = parser.parse_args()
    chromium = Browser.find()
    if chromium is None:
        print("teleop_latency: needs chromium (apt-get install chromium)", file=sys.stderr)
        return 2
    import tempfile

    rng = random.Random(args.seed)
    figures: dict[str, Any] = {"load_average": list(os.getloadavg()), "tasks": {}}
    browser = Browser(chromium)
    try:
        with tempfile.TemporaryDirectory() as out:
            for task in args.tasks:
                result = measure(browser, task, Path(out) / task.replace("/", "-"), args.presses, rng)
                figures["tasks"][task] = result
                key, ping = result["key_to_frame"], result["ping"]
                print(f"{task} ({1000 / result['period_ms']:.0f} Hz): key-to-frame median {key['median_ms']} ms, "
                      f"p95 {key['p95_ms']} ms, max {key['max_ms']} ms over {key['count']} key events; ping "
                      f"median {ping['median_ms']} ms; ratio {result['ratio']}; late steps {result['late_steps']}; "
                      f"listening on {', '.join(result['bound_to'])}",
                      flush=True)  # fmt: skip
    finally:
        browser.close()
    figures["load_average_after"] = list(os.getloadavg())
    print(f"load average {figures['load_average'][0]:.2f} before, {figures['load_average_after'][0]:.2f} after")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
