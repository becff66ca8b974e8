"""trail-teleop's server and command line, driven over its websocket as the page drives it (no browser)."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import websocket

from trail.cli.teleop import main
from trail.demos.loading import load_episodes
from trail.teleop.server import decode_frame
from trail.testing import free_port

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("teleop_latency", ROOT / "benchmarks" / "teleop_latency.py")
_benchmark = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_benchmark)
listening_addresses = _benchmark.listening_addresses  # /proc/net/tcp, shared with the browser test

LENGTH = 40  # 2 s at 20 Hz: a closed page is seen long before the episode could end
TRAIN = f"trail/jaco-lift-episode_length{LENGTH}/teleop-v0"
TOKEN = "test-token-0123456789abcdef"


def _start(out: Path, port: int) -> subprocess.Popen:
    command = [sys.executable, "-m", "trail.cli.teleop", "--task", "jaco/lift", "--out", str(out), "--episodes", "2",
               "--holdout", "0", "--set", f"episode_length={LENGTH}", "--port", str(port), "--view-size", "0",
               "--token", TOKEN]  # fmt: skip
    # Started with SIGINT ignored, as a script's background job is: Ctrl-C (SIGINT) must still stop it.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    finally:
        signal.signal(signal.SIGINT, previous)


def _connect(port: int, server: subprocess.Popen, timeout: float = 300.0) -> websocket.WebSocket:
    deadline = time.monotonic() + timeout
    while True:
        try:
            return websocket.create_connection(f"ws://127.0.0.1:{port}/ws?token={TOKEN}", timeout=10)
        except OSError:
            assert server.poll() is None, server.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.2)


def _wait_for_state(port: int, state: str, timeout: float = 120.0) -> None:
    """Poll the server's /status until its session is in `state` (the deadline guards against a hang only)."""
    deadline = time.monotonic() + timeout
    while True:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/status?token={TOKEN}", timeout=30) as response:
            if json.loads(response.read())["state"] == state:
                return
        assert time.monotonic() < deadline, f"the session never reached {state!r}"
        time.sleep(0.05)


def _until(ws: websocket.WebSocket, state: str) -> tuple[dict, list[float]]:
    """Frames until one in `state`; their arrival times."""
    times = []
    while True:
        header, jpeg = decode_frame(ws.recv())
        times.append(time.monotonic())
        assert jpeg[:2] == b"\xff\xd8"  # a JPEG
        if header["state"] == state:
            return header, times


def test_usage_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    port = free_port()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", port))
        taken.listen()
        assert main(["--task", "jaco/lift", "--out", str(tmp_path), "--port", str(port)]) == 2
    assert main(["--task", "jaco/lfit", "--out", str(tmp_path)]) == 2
    assert main(["--task", "jaco/lift", "--out", str(tmp_path), "--episodes", "0"]) == 2
    assert main(["--task", "jaco/lift"]) == 2
    (tmp_path / "trail/jaco-lift/teleop-v0").mkdir(parents=True)
    assert main(["--task", "jaco/lift", "--out", str(tmp_path), "--port", str(free_port())]) == 2
    assert main(["--task", "jaco/lift", "--out", str(tmp_path), "--force", "--token", "short"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 6 and all(line.startswith("trail-teleop: error: ") for line in lines), lines
    assert "--token 'short': expected at least 16" in lines[5]
    assert f"127.0.0.1:{port} is in use" in lines[0] and "jaco/lfit" in lines[1] and "--episodes 0" in lines[2]
    assert "--out" in lines[3] and "already exists; pass --force" in lines[4]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["jaco-lift", "teleop-v0", "trail"]  # nothing written


def test_a_session_runs_in_real_time_pauses_when_the_page_goes_and_resumes_after_an_interrupt(tmp_path):
    port = free_port()
    server = _start(tmp_path, port)
    try:
        ws = _connect(port, server)
        assert listening_addresses(port) == {"127.0.0.1"}
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/?token={TOKEN}", timeout=10).read().decode()
        assert '"KeyW": ["y", 1.0]' in page and "/*KEYS*/" not in page
        header, _ = decode_frame(ws.recv())
        assert (header["state"], header["step"], header["seed"], header["period_ms"]) == ("ready", 0, 0, 50.0)

        for bad in ("not json", '{"type": "command", "x": "fast"}', '{"no": "type"}', '{"type": "format"}'):
            ws.send(bad)  # ignored
        ws.send(json.dumps({"type": "command", "seq": 1, "x": 1.0}))
        header, _ = _until(ws, "running")
        ws.close()  # the tab closes mid-episode: the episode waits
        _wait_for_state(port, "paused")
        ws = _connect(port, server)
        paused, _ = decode_frame(ws.recv())
        assert paused["state"] == "paused" and paused["pause_reason"] == "the page was closed"
        assert 1 <= paused["step"] < LENGTH
        ws.send(json.dumps({"type": "resume"}))
        header, times = _until(ws, "ended")
        assert header["step"] == LENGTH and header["seq"] == 0  # the new page's command (none yet) drives it
        # Paced at 20 Hz, never faster (a late step is not caught up in a burst): step k starts no earlier than
        # k periods after the first. How much slower a loaded machine is, benchmarks/teleop_latency.py reports.
        stepped = times[1:]  # after the resume's own frame, one frame per step
        assert len(stepped) == LENGTH - paused["step"], times
        assert stepped[-1] - stepped[0] >= (len(stepped) - 2) * 0.05, times
        ws.send(json.dumps({"type": "keep"}))
        header, _ = decode_frame(ws.recv())
        assert header["kept"] == {"train": 1} and header["seed"] == 1
        ws.close()
        server.send_signal(signal.SIGINT)
        _, err = server.communicate(timeout=120)
        assert server.returncode == 130 and "1 kept episodes staged in" in err
        assert not (tmp_path / TRAIN).exists() and len(list((tmp_path / ".trail-teleop").rglob("*.npz"))) == 1

        server = _start(tmp_path, port)  # the same command again goes on from there
        ws = _connect(port, server)
        header, _ = decode_frame(ws.recv())
        assert header["kept"] == {"train": 1} and header["seed"] == 1
        ws.send(json.dumps({"type": "discard"}))
        header, _ = decode_frame(ws.recv())
        assert header["seed"] == 2 and header["discarded"] == 1
        ws.send(json.dumps({"type": "command", "seq": 7, "z": 1.0}))
        _until(ws, "ended")
        ws.send(json.dumps({"type": "latency", "ms": 42.0}))
        ws.send(json.dumps({"type": "keep"}))
        assert _until(ws, "done")[0]["kept"] == {"train": 2}
        out, err = server.communicate(timeout=120)
        assert server.returncode == 0, err
        assert "resuming: 1 episodes kept earlier" in out and "latency median 42.0 ms" in out
    finally:
        if server.poll() is None:
            os.kill(server.pid, signal.SIGKILL)
            server.wait()
    episodes = load_episodes(TRAIN, tmp_path)
    assert [e.seed for e in episodes] == [0, 2] and not (tmp_path / ".trail-teleop").exists()
    assert episodes[1].commands[:, 2].tolist() == [1.0] * LENGTH and episodes[0].commands[0, 0] == 1.0


def _status_code(port: int, path: str, headers: dict[str, str] | None = None) -> int:
    request = urllib.request.Request(f"http://127.0.0.1:{port}{path}", headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.status
    except urllib.error.HTTPError as error:
        return error.code


def _ws_status(port: int, query: str, **options) -> int:
    try:
        websocket.create_connection(f"ws://127.0.0.1:{port}/ws{query}", timeout=10, **options).close()
    except websocket.WebSocketBadStatusException as error:
        return error.status_code
    return 101


def test_only_the_servers_own_page_with_its_token_gets_in(tmp_path):
    """Cross-site websocket hijacking and DNS rebinding: a foreign Origin or Host, or no token, gets 403."""
    port = free_port()
    server = _start(tmp_path, port)
    try:
        _connect(port, server).close()
        token = f"?token={TOKEN}"
        assert _ws_status(port, token) == 101
        assert _ws_status(port, token, origin="http://evil.example.com") == 403
        assert _ws_status(port, token, host=f"evil.example.com:{port}") == 403
        assert _ws_status(port, "") == 403 and _ws_status(port, "?token=wrong") == 403
        assert _status_code(port, f"/status{token}") == 200
        assert _status_code(port, f"/status{token}", {"Host": f"evil.example.com:{port}"}) == 403
        assert _status_code(port, "/status") == 403 and _status_code(port, "/") == 403
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/{token}", timeout=10) as response:
            cookie = response.headers["Set-Cookie"]
        assert f"trail_teleop_token={TOKEN}" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert _status_code(port, "/status", {"Cookie": f"trail_teleop_token={TOKEN}"}) == 200  # the page, reloaded
        assert _ws_status(port, "", cookie=f"trail_teleop_token={TOKEN}") == 101
    finally:
        os.kill(server.pid, signal.SIGKILL)
        server.wait()
