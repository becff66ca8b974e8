"""A configs/ci.yaml run with every tracker on (slow): TensorBoard's event accumulator, MLflow's client and the
offline W&B run hold the learner's loss and the evaluator's success at the same steps and values as metrics.jsonl."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.extras import reason
from trail.telemetry.metrics import read_metrics
from trail.tracking.forwarder import read_state

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
CI = str(ROOT / "configs" / "ci.yaml")


def test_a_ci_run_sends_its_metrics_to_tensorboard_mlflow_and_wandb(tmp_path):
    for package in ("tensorboard", "mlflow", "wandb"):
        pytest.importorskip(package, reason=reason(package))
    from mlflow.tracking import MlflowClient
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from tests.tracking.wandb_records import history

    run = tmp_path / "run"
    command = [sys.executable, "-m", "trail.cli.launch", "--config", CI, "--set", "tracking.tensorboard=true",
               "--set", "tracking.mlflow=local", "--set", "tracking.wandb=offline", "--run-dir", str(run)]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "tracking:" not in result.stdout + result.stderr  # no tracker was refused or failed
    rows = read_metrics(run / "metrics.jsonl")
    loss = [(r["learner_step"], r["critic_loss"]) for r in rows if r["role"] == "learner" and "critic_loss" in r]
    success = [(r["learner_step"], r["eval_success"]) for r in rows if r["role"] == "evaluator"]
    assert len(loss) >= 10 and len(success) >= 3

    def scalars(series: str, tag: str) -> list[tuple[int, float]]:
        events = EventAccumulator(str(run / "tensorboard" / series), size_guidance={"scalars": 0})
        events.Reload()
        return [(event.step, event.value) for event in events.Scalars(tag)]

    assert scalars("learner", "learner/critic_loss") == [(s, pytest.approx(v, rel=1e-6)) for s, v in loss]
    assert scalars("evaluator", "evaluator/eval_success") == success

    state = read_state(run)
    client = MlflowClient(tracking_uri=f"sqlite:///{run / 'mlflow' / 'mlflow.db'}")
    run_id = state["mlflow"]["run_id"]
    assert sorted((m.step, m.value) for m in client.get_metric_history(run_id, "learner/critic_loss")) == loss
    assert sorted((m.step, m.value) for m in client.get_metric_history(run_id, "evaluator/eval_success")) == success
    assert client.get_run(run_id).info.status == "FINISHED"
    assert {artifact.path for artifact in client.list_artifacts(run_id)} >= {"config.yaml", "curves.png"}
    # each recorded evaluation episode whole, as a video: the evaluator's media rows name them
    recorded = [r["learner_step"] for r in rows if r["role"] == "evaluator" and "media" in r]
    assert recorded, "the evaluator recorded no episode"
    videos = client.list_artifacts(run_id, "eval_episode_video/evaluator")
    assert sorted(v.path.rsplit("-", 1)[1] for v in videos) == [f"{step:09d}.gif" for step in sorted(recorded)]

    [records] = list((run / "wandb").glob(f"offline-run-*-{state['wandb']['id']}/run-*.wandb"))
    logged = history(records)
    assert [(r["learner/learner_step"], r["learner/critic_loss"]) for r in logged if "learner/critic_loss" in r] == loss
    assert [(r["evaluator/learner_step"], r["evaluator/eval_success"]) for r in logged
            if "evaluator/eval_success" in r] == success  # fmt: skip
