"""(slow) trail-teleop in headless Chromium: keys pressed on the real page record Minari datasets, end to end.

Chromium's DevTools protocol sends the key events; the test records two short jaco/lift episodes (one
discarded, one kept, with the tab closed and reopened in the middle) and one sawyer/lift episode, then
checks the datasets against the keys pressed and against a replay of the recorded actions from their seeds.
With TRAIL_WRITE_DOCS=1 the page's screenshot also replaces docs/teleop.png (otherwise a run leaves the
checkout as it found it).
"""

from __future__ import annotations

import http.server
import importlib.util
import itertools
import os
import random
import shutil
import signal
import threading
import time
from pathlib import Path

import minari
import numpy as np
import pytest

from tests.extras import reason
from trail.demos.loading import load_episodes
from trail.demos.store import dataset_ids
from trail.tasks import make
from trail.teleop.commands import KEYS, Command, CommandMapper

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
pytestmark = pytest.mark.slow


def _benchmark():
    """benchmarks/teleop_latency.py, whose DevTools client drives the page here too."""
    spec = importlib.util.spec_from_file_location("teleop_latency", ROOT / "benchmarks" / "teleop_latency.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bench = _benchmark()
Browser = bench.Browser


@pytest.fixture
def chromium() -> str:
    path = Browser.find()
    if path is None:
        pytest.skip(reason("chromium"))
    return path


def _runs(commands: np.ndarray) -> list[tuple[float, ...]]:
    """The commands with repeats collapsed: the sequence of what the operator held."""
    return [tuple(command) for command, _ in itertools.groupby(commands.tolist())]


def _record(browser: Browser, task: str, out: Path, length: int, keys: list[tuple[str, float]], **hooks) -> tuple:
    port = bench.free_port()
    server = bench.serve(task, out, port, length)
    url = bench.page_url(port)
    latencies: list[float] = []
    jitter = random.Random(0)
    try:
        bench.get(url, time.monotonic() + 60)
        assert bench.listening_addresses(port) == {"127.0.0.1"}  # loopback only
        if "foreign_page" in hooks:
            hooks["foreign_page"](browser, port)
        browser.open(url)
        browser.wait(lambda s: s.get("state") == "ready")
        if "discard_first" in hooks:  # an episode driven a little, then thrown away
            browser.hold("KeyD", 0.3)
            browser.wait(lambda s: s["step"] > 0)
            browser.press("Backspace")
            browser.wait(lambda s: s["discarded"] == 1 and s["state"] == "ready")
        for index, (code, seconds) in enumerate(keys):
            if code == "Space":
                browser.press("Space")
            else:
                browser.hold(code, seconds)
            # A pause between keys keeps their commands apart in the record; its random part puts the next key
            # at any phase of the control period, as a person's would be (latency figures depend on it).
            time.sleep(0.3 + jitter.uniform(0.0, 0.1))
            if index == 1 and "reopen" in hooks:
                before = browser.status()["step"]
                latencies = browser.evaluate("latencies")  # the new tab measures afresh
                browser.reopen(url)
                paused = browser.wait(lambda s: s.get("state") == "paused")
                # Paused where the page went (a loaded machine may step a few more before it sees the tab close).
                assert before <= paused["step"] < length and paused["pause_reason"] == "the page was closed"
                time.sleep(0.3)  # six control periods: a paused episode that stepped would show it
                assert browser.status()["step"] == paused["step"]  # nothing stepped while paused
                browser.press("KeyP")
                browser.wait(lambda s: s["state"] == "running")
        if "screenshot" in hooks:
            hooks["screenshot"].write_bytes(browser.screenshot())
        browser.wait(lambda s: s["state"] == "ended")
        latencies = [*latencies, *browser.evaluate("latencies")]
        browser.press("Enter")
        out_text, err = server.communicate(timeout=300)
        assert server.returncode == 0, err
    except BaseException:
        server.send_signal(signal.SIGINT)
        print(server.communicate(timeout=30))  # what the server said, in the failure's captured output
        raise
    finally:
        if server.poll() is None:
            server.send_signal(signal.SIGKILL)
            server.wait()
    return out_text, latencies


def _check_dataset(task: str, out: Path, length: int, keys: list[tuple[str, float]], seed: int, monkeypatch) -> None:
    base = dataset_ids(task, {"episode_length": length})[0].rsplit("/", 1)[0]
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(out))
    dataset = minari.load_dataset(f"{base}/teleop-v0")
    assert dataset.total_episodes == 1 and dataset.total_steps == length
    (episode,) = load_episodes(f"{base}/teleop-v0", out)
    env = make(task, episode_length=length).unwrapped
    assert set(episode.observations) == set(env.observation_space.spaces) and episode.seed == seed
    assert len(episode.actions) == length and len(episode.successes) == length + 1

    # The commands are the keys pressed, in order, with the grip toggled by Space.
    expected, grip = [], 0.0
    for code, _ in keys:
        if code == "Space":
            grip = 1.0 - grip
            expected.append(Command(grip=grip).as_list())
            continue
        axis, value = KEYS[code]
        expected += [Command(**{axis: value, "grip": grip}).as_list(), Command(grip=grip).as_list()]
    assert _runs(episode.commands) == [tuple(c) for c, _ in itertools.groupby(expected)]

    # The actions are those commands' actions, and the frames a replay of the actions from the seed.
    observation, _ = env.reset(seed=episode.seed)
    mapper = CommandMapper(env)
    mapper.reset()
    for t, (action, command) in enumerate(zip(episode.actions, episode.commands, strict=True)):
        for key, value in observation.items():
            np.testing.assert_array_equal(value, episode.observations[key][t], err_msg=f"{key} at step {t}")
        np.testing.assert_allclose(mapper(Command(*command)), action, atol=1e-6)
        observation, *_ = env.step(action)
    for key, value in observation.items():
        np.testing.assert_array_equal(value, episode.observations[key][length])


def test_keys_on_the_page_record_jaco_and_sawyer_datasets(chromium, tmp_path, monkeypatch):
    browser = Browser(chromium)
    try:
        jaco_keys = [("KeyD", 0.4), ("KeyR", 0.4), ("Space", 0.0), ("KeyQ", 0.4)]
        shot = tmp_path / "teleop.png"
        jaco_out, jaco_latency = _record(browser, "jaco/lift", tmp_path / "jaco", 60, jaco_keys,
                                               discard_first=True, reopen=True, screenshot=shot)  # fmt: skip
        sawyer_keys = [("KeyS", 0.5), ("KeyE", 0.5), ("Space", 0.0), ("KeyA", 0.4), ("KeyR", 0.4)]
        sawyer_out, sawyer_latency = _record(browser, "sawyer/lift", tmp_path / "sawyer", 40, sawyer_keys)
    finally:
        browser.close()
    _check_dataset("jaco/lift", tmp_path / "jaco", 60, jaco_keys, 1, monkeypatch)
    _check_dataset("sawyer/lift", tmp_path / "sawyer", 40, sawyer_keys, 0, monkeypatch)
    assert "discarded 1" in jaco_out and "latency median" in jaco_out and "discarded 0" in sawyer_out

    # The page measured its key-to-frame latency (benchmarks/teleop_latency.py has the figures).
    assert len(jaco_latency) >= 6 and len(sawyer_latency) >= 8 and min(jaco_latency + sawyer_latency) > 0

    png = shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    if os.environ.get("TRAIL_WRITE_DOCS") == "1":
        shutil.copyfile(shot, DOCS / "teleop.png")


_FOREIGN = """<!doctype html><title>elsewhere</title><script>
window.result = "pending";
const socket = new WebSocket("ws://127.0.0.1:PORT/ws?token=TOKEN");
socket.onopen = () => { window.result = "open"; };
socket.onerror = () => { window.result = "refused"; };
</script>"""


def _try_from_another_origin(browser: Browser, port: int) -> None:
    """A page served from another local port, knowing even the token, opens the session's websocket: refused."""
    page = _FOREIGN.replace("PORT", str(port)).replace("TOKEN", bench.TOKEN).encode()

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(page)

        def log_message(self, *args: object) -> None:  # quiet
            pass

    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    try:
        browser.open(f"http://127.0.0.1:{other.server_address[1]}/")
        deadline = time.monotonic() + 120  # a hang guard
        while (result := browser.evaluate("window.result")) in (None, "pending"):
            assert time.monotonic() < deadline, "the foreign page's socket never settled"
            time.sleep(0.05)
        assert result == "refused"
    finally:
        other.shutdown()


def test_a_page_from_another_origin_cannot_open_the_socket_while_the_real_page_records(chromium, tmp_path):
    browser = Browser(chromium)
    try:
        out, _ = _record(browser, "jaco/lift", tmp_path, 20, [("KeyD", 0.4)], foreign_page=_try_from_another_origin)
    finally:
        browser.close()
    assert "(1 episodes); discarded 0" in out, out  # the real page, with its token, recorded its episode
