"""The reduced spurious-feature diagnostic (slow): one seed of TRAIL and GAIL, TRAIL must clearly win.

It runs `configs/experiments/diagnostic_features.yaml` (issue 18's redesign: TRAIL-Random with AES, few
demonstrations in the RL replay) through `trail-experiment` with one seed and a shorter budget. The paper's
claim is that TRAIL solves what GAIL cannot; on this machine it is not reproduced yet (docs/results.md: the
redesign's matrix has not been run), so the test is a strict xfail: it fails loudly once it passes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from trail.experiments.analysis import summarize_run

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "configs" / "experiments" / "diagnostic_features.yaml"


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="not reproduced on 2 CPU cores yet: see docs/results.md, the diagnostic")
def test_trail_solves_the_reduced_diagnostic_where_gail_fails(tmp_path):
    spec = yaml.safe_load(SPEC.read_text())
    methods = {name: spec["methods"][name] for name in ("trail_random", "gail")}
    for name, entry in methods.items():  # absolute config paths, so the copied spec finds them
        entry = {"config": entry} if isinstance(entry, str) else dict(entry)
        methods[name] = entry | {"config": str(ROOT / "configs" / entry["config"])}
    file, out = tmp_path / "reduced.yaml", tmp_path / "exp"
    file.write_text(yaml.safe_dump(spec | {"methods": methods, "seeds": 1, "budget": "15000steps,10m"}))
    command = ["--spec", str(file), "--out", str(out), "--archive", str(tmp_path / "archive")]
    done = subprocess.run([sys.executable, "-m", "trail.cli.experiment", *command], cwd=ROOT, capture_output=True,
                          text=True, timeout=1800)  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:]
    trail, gail = (summarize_run(out / "jaco" / "reach" / method / "seed0") for method in ("trail_random", "gail"))
    assert len(trail.evaluations) >= 10 and len(gail.evaluations) >= 10
    assert trail.final_success >= gail.final_success + 0.3, (trail.final_success, gail.final_success)
