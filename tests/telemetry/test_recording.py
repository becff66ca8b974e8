"""The run recorder: metrics rows and media into a verified .rrd with the dashboard's entity paths."""

from __future__ import annotations

import socket
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from trail.synthetic import SYNTHETIC_FRAMES as FRAMES
from trail.synthetic import synthetic_run
from trail.telemetry.metrics import read_metrics
from trail.telemetry.recording import (
    ACTOR_SCALARS,
    EVALUATOR_SCALARS,
    LEARNER_SCALARS,
    RECORDING_FILE,
    Recording,
    RunRecorder,
    entity_paths,
    montage,
    parse_stream,
    recording_stream,
    rerun_executable,
    saliency_overlay,
    spawn_command,
    spawn_viewer,
    write_comparison,
)


def test_recorder_writes_a_verified_rrd_with_every_scalar_and_image(tmp_path):
    synthetic_run(tmp_path)
    recorder = RunRecorder(tmp_path, poll_seconds=0.05).start()
    recorder.close()
    recorder.close()  # a second close is a no-op
    recording = tmp_path / RECORDING_FILE
    verify = subprocess.run([rerun_executable(), "rrd", "verify", str(recording)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    expected = {f"/{entity}" for entity in [*LEARNER_SCALARS.values(), *EVALUATOR_SCALARS.values(),
                                            *ACTOR_SCALARS.values()]}  # fmt: skip
    expected |= {"/eval/episode/frames", "/eval/episode/d_score", "/eval/episode/reward", "/constraint/expert",
                 "/constraint/agent"}  # fmt: skip
    paths = entity_paths(recording)
    assert expected <= paths, expected - paths


def test_a_bad_media_file_skips_its_row_only(tmp_path, caplog):
    synthetic_run(tmp_path)
    (tmp_path / "media" / "evaluator-40.npz").write_bytes(b"not a zip")
    stream = recording_stream()
    stream.set_sinks(rr.FileSink(str(tmp_path / "x.rrd")))
    recording = Recording(stream, tmp_path)
    recording.log_rows(read_metrics(tmp_path / "metrics.jsonl"))
    stream.flush()
    stream.disconnect()
    assert "recording skipped a evaluator row" in caplog.text
    paths = entity_paths(tmp_path / "x.rrd")
    assert "/constraint/expert" in paths and "/loss/critic" in paths  # rows after the bad one were logged


def test_actor_rows_become_total_throughput_and_the_actor_steps_timeline():
    stream = recording_stream()
    recording = Recording(stream, Path("."))
    for t, steps in ((0.0, 0), (10.0, 500)):
        for actor_id in (0, 1):
            recording.log_row({"time": t, "role": "actor", "actor_id": actor_id, "actor_steps": steps,
                               "version_lag": actor_id * 3})  # fmt: skip
    assert recording.actor_steps == 1000  # the sum over actors
    scalars = recording._actor_scalars({"actor_id": 0, "actor_steps": 600}, 12.0)
    assert scalars["env_steps_per_s"] == pytest.approx((1100 - 0) / 12.0)
    assert scalars["version_lag"] == 3.0  # the worst actor


def test_comparison_recording_has_one_series_per_run(tmp_path):
    synthetic_run(tmp_path / "gail", with_media=False)
    synthetic_run(tmp_path / "trail", with_media=False)
    out = tmp_path / "compare.rrd"
    write_comparison({"gail": tmp_path / "gail", "trail": tmp_path / "trail"}, out)
    paths = entity_paths(out)
    assert {"/eval/success/gail", "/eval/success/trail", "/discriminator/scores/holdout_demos/trail"} <= paths
    assert "/eval/success" not in paths


def test_parse_stream():
    assert parse_stream("off") is None and parse_stream("spawn") == "spawn"
    assert parse_stream("connect=10.0.0.2:9876") == "rerun+http://10.0.0.2:9876/proxy"
    assert parse_stream("connect=rerun+http://h:1/proxy") == "rerun+http://h:1/proxy"
    with pytest.raises(ValueError, match="'connect=': expected off, spawn or connect=HOST:PORT"):
        parse_stream("connect=")


def test_the_spawned_viewer_listens_on_loopback_only_and_one_already_listening_is_reused(monkeypatch):
    assert spawn_command(9999)[1:] == ["--port", "9999", "--bind", "127.0.0.1", "--memory-limit", "75%"]
    started: list[object] = []
    monkeypatch.setattr(subprocess, "Popen", lambda *args, **kwargs: started.append(args))
    with socket.socket() as viewer:
        viewer.bind(("127.0.0.1", 0))
        viewer.listen()
        port = viewer.getsockname()[1]
        assert spawn_viewer(port) == f"rerun+http://127.0.0.1:{port}/proxy"
    assert started == []  # the viewer already there gets the stream; no second one is started


def test_montage_tiles_rows_and_saliency_marks_where_d_looks():
    image = montage([FRAMES[:3], FRAMES[3:6]], ["a", "b", "c"])
    assert image.shape == (256, 384, 3) and image.dtype == np.uint8
    saliency = np.zeros((1, 16, 16), np.float32)
    saliency[0, 2, 12] = 1.0  # one hot pixel, top right
    overlay = saliency_overlay(np.zeros((1, 32, 32, 3), np.uint8), saliency)
    red = overlay[0, :, :, 0].astype(float)
    row, col = np.unravel_index(red.argmax(), red.shape)
    assert row < 10 and col > 20 and overlay[0, 28, 4, 0] == 0


def test_rows_are_rate_limited_per_process_but_evaluations_and_media_always_kept():
    recording = Recording(recording_stream(), Path("."), max_rows_per_second=2.0)
    for i in range(10):  # 10 learner rows in one second: 2 a second are kept
        recording.log_row({"time": 100.0 + i / 10, "role": "learner", "learner_step": i, "critic_loss": 1.0})
    assert recording.dropped == 8 and recording.learner_step == 5  # kept: t = 100.0 and 100.5
    recording.log_row({"time": 100.95, "role": "evaluator", "learner_step": 9, "eval_success": 0.5})
    recording.log_row({"time": 100.96, "role": "actor", "actor_id": 1, "actor_steps": 5})  # another process
    assert recording.dropped == 8 and recording.learner_step == 9


def test_force_removes_the_previous_runs_recording_and_media_but_keeps_demos(tmp_path):
    from trail.launch.rundir import RunDir

    synthetic_run(tmp_path)
    RunRecorder(tmp_path).start().close()
    (tmp_path / "demos").mkdir()
    RunDir(tmp_path).prepare(force=True)
    assert not (tmp_path / RECORDING_FILE).exists() and not (tmp_path / "media").exists()
    assert (tmp_path / "demos").is_dir()
