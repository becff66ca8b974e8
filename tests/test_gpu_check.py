"""benchmarks/gpu_check.sh runs, on the CPU too, and reports what a GPU run would (tiny sizes here)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_check_runs_on_the_cpu_and_writes_its_figures(tmp_path: Path) -> None:
    out = tmp_path / "figures.json"
    done = subprocess.run(
        ["bash", str(ROOT / "benchmarks" / "gpu_check.sh"), "--device", "cpu", "--json", str(out), "--batch-size",
         "8", "--image-size", "24", "--rounds", "1", "--steps", "1", "--no-compile"],
        cwd=tmp_path, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    lines = done.stdout.splitlines()
    for start in ("Learner.step new", "Learner.step old", "bare fwd+bwd", "ratio new / bare", "GPU memory: none"):
        assert any(line.startswith(start) for line in lines), (start, done.stdout)
    figures = json.loads(out.read_text())
    assert figures["device"] == "cpu" and figures["batch_size"] == 8 and figures["compiled"] is False
    for key in ("updates_per_s", "baseline_updates_per_s", "bare_updates_per_s", "matmul_gflops_per_s"):
        assert figures[key] > 0, key
    assert figures["speedup"] == pytest.approx(figures["updates_per_s"] / figures["baseline_updates_per_s"])
    assert figures["gflops_per_s"] == pytest.approx(figures["gflop_per_step"] * figures["updates_per_s"])


def test_gpu_check_refuses_a_cuda_device_that_is_not_there(tmp_path: Path) -> None:
    import torch

    if torch.cuda.is_available():
        return
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu_check.sh"), "--device", "cuda"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode != 0 and "CUDA is not available here" in done.stderr
    assert not (tmp_path / "gpu_check.json").exists()
