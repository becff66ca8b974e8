"""Rows sent to TensorBoard, MLflow and W&B read back with each tracker's own reader, against metrics.jsonl; a
resume continues the same tracker run; a tracker that is missing or down is one line and the others go on."""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

import pytest

from tests.extras import reason
from trail.config import load_config
from trail.synthetic import synthetic_run
from trail.telemetry.metrics import MetricsWriter, read_metrics, rewind
from trail.tracking.forwarder import STATE_FILE, Sender, TrackingForwarder, read_state

ROOT = Path(__file__).resolve().parents[2]
CONFIG = load_config(ROOT / "configs" / "ci.yaml").model_dump(mode="json")


def _expected(run: Path, role: str, key: str, step: str) -> list[tuple[int, float]]:
    return [(row[step], row[key]) for row in read_metrics(run / "metrics.jsonl", role) if key in row]


def _send(run: Path, targets: dict[str, str], complete: bool = True) -> tuple[Sender, list[str]]:
    said: list[str] = []
    rows = read_metrics(run / "metrics.jsonl")
    sender = Sender(run, CONFIG, targets, "trail-tests", said.append, rows)
    sender.send(rows)
    sender.finish(complete)
    return sender, said


def _started(run: Path, name: str, target: str) -> dict:
    """A synthetic run sent to one tracker and left incomplete, as a run stopped before its end; its tracking.json
    entry (the tracker run's id)."""
    synthetic_run(run)
    _, said = _send(run, {name: target}, complete=False)
    assert said == []
    return read_state(run)[name]


def _scalars(run: Path, series: str, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tensorboard" / series), size_guidance={"scalars": 0, "images": 0})
    events.Reload()
    return [(event.step, event.value) for event in events.Scalars(tag)]


def _close(pairs: list[tuple[int, float]]) -> list[tuple[int, float]]:
    return [(step, pytest.approx(value, rel=1e-6, abs=1e-7)) for step, value in pairs]  # TensorBoard keeps float32


def test_tensorboard_reads_back_each_scalar_at_its_series_step_with_the_media_and_config(tmp_path):
    pytest.importorskip("tensorboard", reason=reason("tensorboard"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    synthetic_run(tmp_path)
    _, said = _send(tmp_path, {"tensorboard": "tensorboard"})
    assert said == []
    for key in ("critic_loss", "expert_score", "constraint_auc"):
        expected = _expected(tmp_path, "learner", key, "learner_step")
        assert len(expected) == 4 and _scalars(tmp_path, "learner", f"learner/{key}") == _close(expected)
    for actor in ("0", "1"):  # each actor its own run, at its own env steps
        expected = [(row["actor_steps"], row["episodes"]) for row in read_metrics(tmp_path / "metrics.jsonl", "actor")
                    if str(row["actor_id"]) == actor]  # fmt: skip
        assert _scalars(tmp_path, f"actor-{actor}", "actor/episodes") == _close(expected)
    assert _scalars(tmp_path, "evaluator", "evaluator/eval_success") == [(40, 0.5)]
    learner = EventAccumulator(str(tmp_path / "tensorboard" / "learner"), size_guidance={"images": 0, "tensors": 0})
    learner.Reload()
    assert [image.step for image in learner.Images("learner/constraint_expert")] == [50]
    assert "config/text_summary" in learner.Tags()["tensors"]
    evaluator = EventAccumulator(str(tmp_path / "tensorboard" / "evaluator"), size_guidance={"images": 0})
    evaluator.Reload()
    assert [image.step for image in evaluator.Images("evaluator/eval_episode_frames")] == [40]
    [video] = evaluator.Images("evaluator/eval_episode_video")
    assert video.step == 40 and _gif_frames(video.encoded_image_string) == (11, (128, 128))


def _gif_frames(data: bytes) -> tuple[int, tuple[int, int]]:
    """An animated GIF's frame count and size, as PIL decodes it."""
    import io

    from PIL import Image

    with Image.open(io.BytesIO(data)) as gif:
        assert gif.format == "GIF"
        return gif.n_frames, gif.size


def test_a_resume_that_rewound_rows_tensorboard_was_sent_has_them_purged(tmp_path):
    pytest.importorskip("tensorboard", reason=reason("tensorboard"))
    synthetic_run(tmp_path, with_media=False, start=1000.0)  # learner steps 10-40 at times 1000-1003
    _send(tmp_path, {"tensorboard": "tensorboard"}, complete=False)
    started = int(time.time())
    assert rewind(tmp_path / "metrics.jsonl", since=1001.5) > 0  # the resume redoes steps 30 and 40
    # TensorBoard reads a directory's event files in the order of their names, which begin with the second they
    # were opened in: a resume starts seconds after the run it continues, so its files come after that run's.
    while int(time.time()) == started:
        time.sleep(0.01)
    with MetricsWriter(tmp_path / "metrics.jsonl") as writer:
        # the resumed run's rows come after every row written before the resume
        writer.write({"time": 1010.0, "role": "learner", "learner_step": 30, "actor_steps": 200, "critic_loss": 7.0})
    _send(tmp_path, {"tensorboard": "tensorboard"})
    assert _scalars(tmp_path, "learner", "learner/critic_loss") == _close([(10, 0.0), (20, 0.1), (30, 7.0)])
    assert read_state(tmp_path)["tensorboard"]["sent"]["learner"] == 1010.0
    assert _scalars(tmp_path, "actor-0", "actor/episodes") == [(0, 0.0), (50, 1.0)]  # rewound too: 100, 150 purged


def test_mlflow_finds_each_scalar_at_its_series_step_and_a_resume_continues_the_same_run(tmp_path):
    pytest.importorskip("mlflow", reason=reason("mlflow"))
    from mlflow.tracking import MlflowClient

    run_id = _started(tmp_path, "mlflow", "local")["run_id"]
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow' / 'mlflow.db'}")

    def history(key: str) -> list[tuple[int, float]]:
        return sorted((metric.step, metric.value) for metric in client.get_metric_history(run_id, key))

    assert history("learner/critic_loss") == _expected(tmp_path, "learner", "critic_loss", "learner_step")
    actor = [(r["actor_steps"], r["version_lag"]) for r in read_metrics(tmp_path / "metrics.jsonl", "actor")
             if r["actor_id"] == 1]  # fmt: skip
    assert history("actor-1/version_lag") == actor
    assert history("evaluator/eval_success") == [(40, 0.5)]
    run = client.get_run(run_id)
    assert run.info.status == "KILLED"  # an incomplete run
    assert run.data.params["learner.batch_size"] == str(CONFIG["learner"]["batch_size"])
    assert run.data.params["env.task"] == CONFIG["env"]["task"]
    [video] = client.list_artifacts(run_id, "eval_episode_video/evaluator")
    assert video.path == "eval_episode_video/evaluator/evaluator-000000040.gif"
    gif = Path(client.download_artifacts(run_id, video.path, str(tmp_path / "download")))
    assert _gif_frames(gif.read_bytes()) == (11, (128, 128))

    with MetricsWriter(tmp_path / "metrics.jsonl") as writer:
        writer.write({"time": time.time() + 10, "role": "learner", "learner_step": 60, "actor_steps": 900,
                      "critic_loss": 3.5})  # fmt: skip
    _send(tmp_path, {"mlflow": "local"})
    assert read_state(tmp_path)["mlflow"]["run_id"] == run_id
    assert history("learner/critic_loss")[-1] == (60, 3.5) and len(history("learner/critic_loss")) == 5
    assert client.get_run(run_id).info.status == "FINISHED"
    assert len(client.search_runs([client.get_run(run_id).info.experiment_id])) == 1  # one MLflow run, continued


def test_wandb_offline_holds_each_scalar_at_its_series_step_and_a_resume_continues_the_run(tmp_path):
    pytest.importorskip("wandb", reason=reason("wandb"))
    from tests.tracking.wandb_records import config, history

    run_id = _started(tmp_path, "wandb", "offline")["id"]
    [first] = list((tmp_path / "wandb").glob(f"offline-run-*-{run_id}/run-{run_id}.wandb"))
    rows = history(first)
    learner = [(r["learner/learner_step"], r["learner/critic_loss"]) for r in rows if "learner/critic_loss" in r]
    assert learner == _expected(tmp_path, "learner", "critic_loss", "learner_step")
    actor = [(r["actor-0/actor_steps"], r["actor-0/episodes"]) for r in rows if "actor-0/episodes" in r]
    assert actor == [(r["actor_steps"], r["episodes"]) for r in read_metrics(tmp_path / "metrics.jsonl", "actor")
                     if r["actor_id"] == 0]  # fmt: skip
    assert [(r["evaluator/learner_step"], r["evaluator/eval_success"]) for r in rows if "evaluator/eval_success" in r] \
        == [(40, 0.5)]  # fmt: skip
    assert config(first)["learner"]["batch_size"] == CONFIG["learner"]["batch_size"]
    [video] = [r for r in rows if "evaluator/eval_episode_video/_type" in r]  # a media value's keys, nested
    assert video["evaluator/learner_step"] == 40 and video["evaluator/eval_episode_video/_type"] == "video-file"
    stored = first.parent / "files" / video["evaluator/eval_episode_video/path"]
    assert _gif_frames(stored.read_bytes()) == (11, (128, 128))

    with MetricsWriter(tmp_path / "metrics.jsonl") as writer:
        writer.write({"time": time.time() + 10, "role": "learner", "learner_step": 60, "critic_loss": 3.5})
    _send(tmp_path, {"wandb": "offline"})
    assert read_state(tmp_path)["wandb"]["id"] == run_id  # the same W&B run, resumed
    files = sorted((tmp_path / "wandb").glob(f"offline-run-*-{run_id}*/run-{run_id}.wandb"))  # each start a directory
    resumed = [r for f in files if f != first for r in history(f) if "learner/critic_loss" in r]
    assert [(r["learner/learner_step"], r["learner/critic_loss"]) for r in resumed] == [(60, 3.5)]


def _closed_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]  # closed once the probe is: nothing listens there


def test_a_tracker_that_cannot_be_reached_is_one_line_and_the_others_go_on(tmp_path):
    pytest.importorskip("mlflow", reason=reason("mlflow"))
    pytest.importorskip("tensorboard", reason=reason("tensorboard"))
    synthetic_run(tmp_path, with_media=False)
    uri = f"http://127.0.0.1:{_closed_port()}"
    _, said = _send(tmp_path, {"mlflow": uri, "tensorboard": "tensorboard"})
    assert len(said) == 1 and "\n" not in said[0], said
    assert said[0].startswith("tracking: mlflow is off for this run: it cannot be reached") and "trail-track" in said[0]
    assert len(_scalars(tmp_path, "learner", "learner/critic_loss")) == 4  # TensorBoard had every row
    assert "mlflow" not in read_state(tmp_path)


def test_a_tracker_whose_package_is_missing_is_one_line_naming_its_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb raises ImportError, as when it is not installed
    synthetic_run(tmp_path, with_media=False)
    sender, said = _send(tmp_path, {"wandb": "offline"})
    assert sender.trackers == {} and len(said) == 1
    assert "wandb is off for this run: its package is not installed" in said[0] and "-e '.[wandb]'" in said[0]


def test_the_forwarder_follows_rows_as_they_are_written_and_sends_the_rest_at_close(tmp_path):
    pytest.importorskip("tensorboard", reason=reason("tensorboard"))
    config = load_config(ROOT / "configs" / "ci.yaml", ["tracking.tensorboard=true"])
    forwarder = TrackingForwarder(tmp_path, config, print, poll_seconds=0.05).start()
    with MetricsWriter(tmp_path / "metrics.jsonl") as writer:
        writer.write({"time": time.time(), "role": "learner", "learner_step": 5, "critic_loss": 1.0})
        deadline = time.monotonic() + 120
        while not (tmp_path / STATE_FILE).is_file() or "learner" not in read_state(tmp_path)["tensorboard"]["sent"]:
            assert time.monotonic() < deadline, "the forwarder sent nothing within 120 s"
            time.sleep(0.05)
        writer.write({"time": time.time() + 1, "role": "learner", "learner_step": 10, "critic_loss": 2.0})
    forwarder.close(complete=True)
    forwarder.close()  # a second close is a no-op
    assert _scalars(tmp_path, "learner", "learner/critic_loss") == [(5, 1.0), (10, 2.0)]
    assert json.loads((tmp_path / STATE_FILE).read_text())["tensorboard"]["target"] == "tensorboard"
    # TensorBoard names its event files events.out.tfevents.<time>.<host>.<pid>.<n>: another process wrote them
    (event_file,) = (tmp_path / "tensorboard" / "learner").glob("events.out.tfevents.*")
    assert int(event_file.name.split(".")[-2]) == forwarder.process.pid != os.getpid()


def test_what_the_tracking_process_says_reaches_the_launcher(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no netrc holding a key
    config = load_config(ROOT / "configs" / "ci.yaml", ["tracking.wandb=online"])
    said: list[str] = []
    forwarder = TrackingForwarder(tmp_path, config, said.append, poll_seconds=0.05).start()
    forwarder.close(complete=True)
    assert forwarder.process.exitcode == 0
    assert len(said) == 1 and said[0].startswith("tracking: wandb is off for this run: it cannot be reached")
    assert "no W&B API key" in said[0]


def test_a_tracking_process_that_died_is_one_line_at_close_and_the_launcher_goes_on(tmp_path):
    config = load_config(ROOT / "configs" / "ci.yaml", ["tracking.tensorboard=true"])
    said: list[str] = []
    forwarder = TrackingForwarder(tmp_path, config, said.append, poll_seconds=0.05).start()
    forwarder.process.kill()
    forwarder.close(complete=True)
    assert said == [f"tracking stopped: its process exited with code -9; metrics.jsonl keeps every row "
                    f"(trail-track {tmp_path} --to <tracker> sends the rest)"]  # fmt: skip
