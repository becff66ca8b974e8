"""`trail-launch --backend ray` joining a simulated two-node cluster (two raylets on loopback, token auth):
actors on the node without the learner send their chunks through the replay owner; when that node's raylet
is killed mid-run the launcher reports each within DETECT_SECONDS, they come back on the surviving node and step
there, and the run stops cleanly. Slow: the test docs/cluster.md rests on."""

from __future__ import annotations

import datetime
import json
import os
import re
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.extras import reason
from tests.launch.runs import CI, LOOPBACK, ROOT, left_in_shm, listening, shm_entries, wait_for
from trail.telemetry.metrics import read_metrics

pytest.importorskip("ray", reason=reason("ray"))
pytestmark = pytest.mark.slow
HELPER = Path(__file__).with_name("two_node_cluster.py")
DETECT_SECONDS = 10.0  # from the kill to the launcher's line on each lost actor (docs/cluster.md)


def _back_on_head(run: Path, actor_id: int, head: str) -> bool:
    """Whether actor `actor_id`'s log shows it writing to the head's shared memory after it wrote remotely."""
    log = (run / "logs" / f"actor-{actor_id}.log").read_text()
    remote = log.find(f"chunks go to the replay owner on node {head}")
    return remote >= 0 and log.find("replay: the shared memory of this node", remote) > remote


def _ended_at(log: Path) -> dict[str, float]:
    """When the launcher first reported each role as ended (its log's local timestamps, as epoch seconds)."""
    found: dict[str, float] = {}
    for line in log.read_text().splitlines():
        match = re.match(r"launcher (\S+ \S+) INFO (actor-\d+|evaluator) ended", line)
        if match and match[2] not in found:
            found[match[2]] = datetime.datetime.strptime(match[1], "%Y-%m-%d %H:%M:%S,%f").timestamp()
    return found


def _under(pid: int, root: int) -> bool:
    try:
        return any(parent.pid == root for parent in psutil.Process(pid).parents())
    except psutil.NoSuchProcess:
        return False


def test_actors_on_a_second_node_come_back_on_the_first_when_its_raylet_is_killed(tmp_path):
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
           "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # fmt: skip
    run, before = tmp_path / "run", shm_entries()
    # The learner's 3 CPUs fit only the head, which also has room for both actors (0.5 each) once the worker
    # node is gone.
    cluster = subprocess.Popen([sys.executable, str(HELPER), "6", "2"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               text=True, env=env)  # fmt: skip
    try:
        info = json.loads(cluster.stdout.readline())
        # Without the cluster's token a driver is refused.
        stranger = {k: v for k, v in env.items() if k != "RAY_AUTH_TOKEN"} | {"RAY_AUTH_TOKEN": "0" * 32}
        refused = subprocess.run([sys.executable, "-c", f"import ray; ray.init(address={info['address']!r})"],
                                 env=stranger, capture_output=True, text=True, timeout=120)  # fmt: skip
        assert refused.returncode != 0
        process = subprocess.Popen(
            [sys.executable, "-m", "trail.cli.launch", "--backend", "ray", "--address", info["address"], "--config",
             CI, "--actors", "2", "--run-dir", str(run), "--set", "launch.actor_placement=apart", "--set",
             "launch.max_learner_steps=1000000", "--set", "launch.max_wall_seconds=900", "--set",
             "launch.learner_cpus=3", "--set", "launch.actor_cpus=0.5"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            stepping = lambda: {r["actor_id"] for r in read_metrics(run / "metrics.jsonl", "actor") if r["actor_steps"]}  # noqa: E731
            wait_for(lambda: stepping() == {0, 1}, process, "both actors stepping", timeout=300)
            pids = json.loads((run / "processes.json").read_text())
            assert _under(pids["actor-0"], info["worker_raylet"]) and _under(pids["actor-1"], info["worker_raylet"])
            assert not _under(pids["learner"], info["worker_raylet"])
            sockets = listening(cluster.pid)
            assert "raylet" in {name for _, _, name in sockets}
            assert {ip for ip, _, _ in sockets} <= LOOPBACK, sorted(sockets)
            killed_at = time.time()
            os.kill(info["worker_raylet"], signal.SIGKILL)
            # Decided by events, not by how fast the learner is: both actors back on the head and stepping there.
            wait_for(lambda: all(_back_on_head(run, a, info["head_node"]) for a in (0, 1)), process,
                     "both actors back on the head", timeout=300)  # fmt: skip
            stepped = lambda: {r["actor_id"] for r in read_metrics(run / "metrics.jsonl", "actor")  # noqa: E731
                               if r["time"] > killed_at + 1.0 and r["actor_steps"] > 0}  # fmt: skip
            wait_for(lambda: stepped() == {0, 1}, process, "both actors stepping after the kill", timeout=300)
            process.send_signal(signal.SIGINT)
            output, _ = process.communicate(timeout=300)
        finally:
            process.kill()
        assert process.returncode == 0, output
        end = json.loads((run / "run.json").read_text())["end"]
        assert end["reason"] == "SIGINT received" and end["code"] == 0, end
        reported = _ended_at(run / "logs" / "launcher.log")
        for actor_id in (0, 1):  # each lost role reported within the bound docs/cluster.md states
            assert reported[f"actor-{actor_id}"] - killed_at <= DETECT_SECONDS, (reported, killed_at, output)
    finally:
        cluster.stdin.close()
        cluster.wait(120)
    assert left_in_shm(before) == set()
