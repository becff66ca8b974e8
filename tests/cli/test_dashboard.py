"""trail-dashboard: usage errors, the viewer command, and (slow) the web viewer in headless Chromium."""

from __future__ import annotations

import base64
import io
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.extras import reason
from trail.cli.dashboard import main, run_names, viewer_command, web_url
from trail.synthetic import synthetic_run
from trail.telemetry.recording import RECORDING_FILE, RunRecorder
from trail.testing import free_port, get


def test_usage_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    assert main([str(tmp_path / "missing")]) == 2
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2  # one run: needs its recording
    assert main([str(tmp_path / "empty"), str(tmp_path / "empty")]) == 2
    synthetic_run(tmp_path / "a", with_media=False)
    assert main([str(tmp_path / "a"), "--port", "0"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 4 and all(line.startswith("trail-dashboard: error: ") for line in lines)
    assert "missing does not exist" in lines[0] and "recording.rrd does not exist" in lines[1]
    assert "port 0" in lines[3]


def test_run_names_are_distinct():
    runs = [Path("x/gail"), Path("y/gail"), Path("y/trail")]
    assert list(run_names(runs)) == ["x/gail", "y/gail", "trail"]


def test_viewer_command_serves_the_recording_on_localhost_with_web(tmp_path):
    native = viewer_command(tmp_path / RECORDING_FILE, web=False, port=9090, grpc_port=9877)
    assert native[1:] == [str(tmp_path / RECORDING_FILE), "--port", "9877", "--bind", "127.0.0.1"]
    assert Path(native[0]).name == "rerun"
    web = viewer_command(tmp_path / RECORDING_FILE, web=True, port=9091, grpc_port=9877)
    assert web[1:] == [str(tmp_path / RECORDING_FILE), "--port", "9877", "--bind", "127.0.0.1", "--serve-web",
                       "--web-viewer-port", "9091"]  # fmt: skip
    assert web_url(9091, 9877) == "http://127.0.0.1:9091/?url=rerun%2Bhttp://127.0.0.1:9877/proxy"


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and text in (proc / "cmdline").read_bytes().decode(errors="replace"):
                found.append(int(proc.name))
        except OSError:
            continue
    return found


def _colours(png: bytes) -> int:
    return len(np.unique(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3), axis=0))


def screenshot_dashboard(run: Path, out: Path, width: int = 1600, height: int = 1000, timeout: float = 150.0) -> None:
    """Serve `run`'s dashboard with --web, open it in headless Chromium and screenshot it into `out` once the
    viewer has drawn (over the DevTools protocol: --screenshot fires before the viewer's wasm has loaded)."""
    import websocket

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip(reason("chromium"))
    port, grpc_port, devtools = free_port(), free_port(), free_port()
    command = [sys.executable, "-m", "trail.cli.dashboard", str(run), "--web", "--port", str(port),
               "--grpc-port", str(grpc_port)]  # fmt: skip
    browser_command = [chromium, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                       "--hide-scrollbars", f"--window-size={width},{height}", f"--remote-debugging-port={devtools}",
                       "about:blank"]  # fmt: skip
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    browser = subprocess.Popen(browser_command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    try:
        get(f"http://127.0.0.1:{port}/", deadline)  # the web viewer is up
        pages = json.loads(get(f"http://127.0.0.1:{devtools}/json", deadline))
        page = next(p for p in pages if p["type"] == "page")
        connection = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=60)
        calls = iter(range(1, 1_000_000))

        def call(method: str, **params: object) -> dict:
            number = next(calls)
            connection.send(json.dumps({"id": number, "method": method, "params": params}))
            while (message := json.loads(connection.recv())).get("id") != number:
                pass
            return message.get("result", {})

        call("Page.navigate", url=web_url(port, grpc_port))
        png, previous = b"", -1
        while time.monotonic() < deadline:  # until two shots in a row show the same, drawn, page
            time.sleep(3)
            png = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
            colours = _colours(png)
            if colours > 1000 and abs(colours - previous) < 0.02 * colours:
                break
            previous = colours
        out.write_bytes(png)
        connection.close()
    finally:
        browser.terminate()
        server.terminate()
        browser.wait(timeout=30)
        server.wait(timeout=30)


@pytest.mark.slow
def test_the_web_viewer_shows_a_non_blank_dashboard(tmp_path):
    synthetic_run(tmp_path / "run")
    RunRecorder(tmp_path / "run").start().close()
    out = tmp_path / "dashboard.png"
    screenshot_dashboard(tmp_path / "run", out)
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape[1] == 1600 and image.shape[0] > 500
    # SIGTERM to trail-dashboard stops the viewer it started, not just its wrapper.
    deadline = time.monotonic() + 120  # a hang guard
    while left := _processes_mentioning(str(tmp_path / "run")):
        assert time.monotonic() < deadline, f"still running after the dashboard stopped: {left}"
        time.sleep(0.1)
    # Drawn: plots and frames give ~26,000 distinct colours; the viewer's loading page (anti-aliased text on
    # a flat background) ~700, a blank or error page a handful.
    colours = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colours) > 5000 and image.std() > 10
