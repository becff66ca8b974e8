"""trail-experiment --backend ray on a Ray head of its own on this machine (slow): two configs/ci.yaml cells run at
once, a cell whose learner is killed is run once more, a killed driver's matrix resumes by running the command
again, every Ray server binds loopback only, and the report equals the local backend's in every field that does
not depend on timing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.extras import reason
from tests.launch.runs import LOOPBACK, listening

pytest.importorskip("ray", reason=reason("ray"))
pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
# Ray CPUs are scheduling tokens: at these a ci.yaml cell reserves 0.81 of them, so this machine's 2 hold two cells.
SMALL = ["--set", "launch.actor_cpus=0.1", "--set", "launch.learner_cpus=0.5"]


def _spec(path: Path) -> Path:
    methods = {"ci": {"config": str(ROOT / "configs" / "ci.yaml")}}
    path.write_text(yaml.safe_dump({"tasks": ["jaco/lift"], "methods": methods, "seeds": 2, "budget": "200steps"}))
    return path


def _driver(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "trail.cli.experiment", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)  # fmt: skip


def _pids(run: Path) -> dict[str, int]:
    try:
        return json.loads((run / "processes.json").read_text())
    except (OSError, ValueError):
        return {}


def _alive(pid: int | None) -> bool:
    if pid is None:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _learner_step(run: Path) -> int:
    from trail.telemetry.metrics import read_metrics

    rows = read_metrics(run / "metrics.jsonl", "learner") if (run / "metrics.jsonl").exists() else []
    return max((int(r["learner_step"]) for r in rows), default=0)


def _wait(condition, driver: subprocess.Popen, what: str, timeout: float = 900.0) -> None:
    deadline = time.monotonic() + timeout  # a hang guard: the events decide
    while not condition():
        assert driver.poll() is None, f"the driver exited (code {driver.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout:.0f} s"
        time.sleep(0.2)


def _timeless(report: Path) -> dict:
    """report.json less what depends on timing (success, rewards, scores): per run, its seed, steps, digest."""
    tasks = json.loads(report.read_text())["tasks"]
    return {task: {method: [(s["seed"], s["learner_step"], s["complete"], s["config_digest"]) for s in seeds["seeds"]]
                   for method, seeds in methods.items()} for task, methods in tasks.items()}  # fmt: skip


def test_a_ray_matrix_runs_its_cells_at_once_retries_a_killed_learner_and_resumes_a_killed_driver(tmp_path):
    spec, out, archive = _spec(tmp_path / "spec.yaml"), tmp_path / "ray", tmp_path / "archive"
    runs = [out / "jaco" / "lift" / "ci" / f"seed{seed}" for seed in (0, 1)]
    command = ["--spec", str(spec), "--out", str(out), "--archive", str(archive), "--backend", "ray", *SMALL]
    driver = _driver(*command)
    try:
        # Both cells at once: each one's learner is alive while the other's is.
        _wait(lambda: all(_alive(_pids(run).get("learner")) for run in runs), driver, "both cells' learners alive")
        sockets = listening(driver.pid)
        assert sockets and {address for address, _, _ in sockets} <= LOOPBACK, sockets
        _wait(lambda: _learner_step(runs[0]) >= 20, driver, "20 learner steps in the first cell")
        os.kill(_pids(runs[0])["learner"], signal.SIGKILL)
        _wait(lambda: (out / "logs").is_dir() and "running it once more" in _driver_output(driver), driver,
              "the killed cell's retry", timeout=600)  # fmt: skip
        _wait(lambda: _learner_step(runs[1]) >= 40, driver, "40 learner steps in the second cell")
        os.killpg(driver.pid, signal.SIGKILL)  # the driver, killed outright
        driver.wait(timeout=60)
        _wait_gone([_pids(run).get("learner") for run in runs])
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    again = _driver(*command)
    output = again.communicate(timeout=1800)[0]
    assert again.returncode == 0, output
    assert output.count("resumed") >= 1 and output.count("archived in") == 2, output
    for run in runs:
        assert json.loads((run / "run.json").read_text())["end"]["complete"] is True
    assert sorted(p.name for p in (archive / "runs" / "jaco" / "lift" / "ci").iterdir()) == ["seed0.json", "seed1.json"]

    local = _driver("--spec", str(spec), "--out", str(tmp_path / "local"), "--archive", str(tmp_path / "local-archive"))
    assert local.communicate(timeout=1800)[0] is not None and local.returncode == 0
    assert _timeless(out / "report.json") == _timeless(tmp_path / "local" / "report.json")


_OUTPUT: dict[int, list[str]] = {}


def _driver_output(driver: subprocess.Popen) -> str:
    """What the driver has printed so far (read without blocking past what is there)."""
    import selectors

    lines = _OUTPUT.setdefault(driver.pid, [])
    selector = selectors.DefaultSelector()
    selector.register(driver.stdout, selectors.EVENT_READ)
    while selector.select(timeout=0):
        line = driver.stdout.readline()
        if not line:
            break
        lines.append(line)
    return "".join(lines)


def _wait_gone(pids: list[int | None], timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while any(_alive(pid) for pid in pids):
        assert time.monotonic() < deadline, f"processes {pids} still alive {timeout:.0f} s after the driver was killed"
        time.sleep(0.2)
