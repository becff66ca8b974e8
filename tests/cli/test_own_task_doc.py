"""docs/own-task.md's commands, run as written: its recording script, its shell blocks (all but the dashboard,
which opens a viewer window) and its loading script, in one shell in a fresh directory whose home is its own and
with none of the variables the doc sets, the last in a process where `import trail` fails."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.extras import reason

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "own-task.md"
VIEWER = "trail-dashboard runs/reacher "  # a window: not for a machine without a display


def blocks(text: str, language: str) -> list[str]:
    """The doc's fenced blocks of `language`, in order."""
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.S | re.M)


def test_the_doc_has_the_blocks_this_test_runs():
    text = DOC.read_text()
    python, shell = blocks(text, "python"), blocks(text, "bash")
    assert len(python) == 2 and "create_dataset_from_buffers" in python[0] and "onnxruntime" in python[1]
    assert len(shell) == 3 and "python record_reacher.py" in shell[0]
    assert "trail-launch --config configs/ci.yaml" in shell[1] and "trail-export" in shell[2]
    assert sum(line.startswith(VIEWER) for line in shell[1].splitlines()) == 1


@pytest.mark.slow
def test_the_own_task_doc_runs_as_written(tmp_path):
    pytest.importorskip("onnxruntime", reason=reason("onnx"))
    python, shell = blocks(DOC.read_text(), "python"), blocks(DOC.read_text(), "bash")
    (tmp_path / "record_reacher.py").write_text(python[0])
    (tmp_path / "configs").symlink_to(ROOT / "configs")  # the commands run from a checkout's root
    bin_dir = Path(sys.executable).parent  # the install's console scripts
    env = {**os.environ, "HOME": str(tmp_path), "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}
    for name in ("MINARI_DATASETS_PATH", "MUJOCO_GL", "PYOPENGL_PLATFORM"):  # the doc's commands set what they need
        env.pop(name, None)
    (tmp_path / "load_policy.py").write_text(python[1])
    blocked = "import sys, runpy; sys.modules['trail'] = None; runpy.run_path('load_policy.py')"  # no trail
    steps = [shell[0], "\n".join(line for line in shell[1].splitlines() if not line.startswith(VIEWER)), shell[2],
             f'python -c "{blocked}" > loaded.txt']  # fmt: skip
    script = "set -euo pipefail\n" + "\n".join(steps)
    done = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=1800)  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert (tmp_path / "datasets" / "reacher" / "scripted-v0").is_dir()  # where section 3 reads it
    assert "stopping: reached launch.max_learner_steps = 4000" in done.stdout + done.stderr
    assert (tmp_path / "reacher.mp4").stat().st_size > 1000
    for name in ("policy.pt", "policy.onnx"):
        assert (tmp_path / name).is_file() and (tmp_path / f"{name}.json").is_file()
    loaded = (tmp_path / "loaded.txt").read_text()
    numbers = [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", loaded)]
    assert len(numbers) == 4 and all(-1.0 <= x <= 1.0 for x in numbers), loaded  # 2 actions, each runtime
    assert numbers[:2] == pytest.approx(numbers[2:], abs=1e-5), loaded
