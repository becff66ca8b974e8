"""metrics.jsonl rows from several processes, torn lines, and the live status folded from them."""

from __future__ import annotations

import json
import multiprocessing

import numpy as np

from trail.telemetry.metrics import MetricsFollower, MetricsWriter, read_metrics, rewind, superseded_file
from trail.telemetry.status import RunStatus


def _append(path: str, writer_id: int, rows: int) -> None:
    with MetricsWriter(path) as writer:
        for i in range(rows):  # rows past PIPE_BUF
            writer.write({"role": "actor", "actor_id": writer_id, "i": i, "stop_steps": [7] * 250})


def test_concurrent_writers_never_interleave_rows(tmp_path):
    path = tmp_path / "metrics.jsonl"
    context = multiprocessing.get_context("spawn")
    writers = [context.Process(target=_append, args=(str(path), k, 300)) for k in range(3)]
    for process in writers:
        process.start()
    for process in writers:
        process.join(120)
    lines = path.read_text().splitlines()
    assert len(lines) == 900 and all(json.loads(line)["stop_steps"] == [7] * 250 for line in lines)
    for k in range(3):
        assert [r["i"] for r in read_metrics(path) if r["actor_id"] == k] == list(range(300))


def test_values_become_plain_json_and_torn_lines_are_skipped(tmp_path):
    path = tmp_path / "metrics.jsonl"
    with MetricsWriter(path) as writer:
        writer.write({"role": "learner", "loss": np.float32(0.5), "step": np.int64(3), "bad": float("nan")})
    with open(path, "a") as file:
        file.write('{"role": "learner", "loss": 0.')  # a process killed mid-write
    assert read_metrics(path) == [{"role": "learner", "loss": 0.5, "step": 3, "bad": None}]
    assert read_metrics(path, role="actor") == [] and read_metrics(tmp_path / "missing.jsonl") == []


def test_the_follower_returns_each_whole_row_once(tmp_path):
    path = tmp_path / "metrics.jsonl"
    follower = MetricsFollower(path)
    assert follower.new_rows() == []
    with open(path, "w") as file:
        file.write('{"a": 1}\n{"a": 2')
    assert follower.new_rows() == [{"a": 1}]
    with open(path, "a") as file:
        file.write('}\n{"a": 3}\n')
    assert follower.new_rows() == [{"a": 2}, {"a": 3}] and follower.new_rows() == []


def test_status_counts_a_restarted_actor_s_steps_and_the_version_lag():
    status = RunStatus(max_steps=100, max_seconds=60.0)
    status.update([
        {"role": "actor", "actor_id": 0, "actor_steps": 50, "episodes": 1, "param_version": 2},
        {"role": "actor", "actor_id": 1, "actor_steps": 30, "episodes": 1, "param_version": 3},
        {"role": "actor", "actor_id": 0, "actor_steps": 10, "episodes": 0, "param_version": 4},  # restarted
        {"role": "learner", "learner_step": 40, "param_version": 5},
        {"role": "evaluator", "eval_success": 0.25},
    ])  # fmt: skip
    assert (status.env_steps, status.episodes) == (90, 2)
    line = status.line()
    assert "learner 40/100" in line and "env 90 steps" in line and "eval success 0.25" in line
    assert "version lag 2" in line  # learner at 5, slowest actor at 3


def test_a_writer_ends_a_torn_last_line_so_its_first_row_survives(tmp_path):
    path = tmp_path / "metrics.jsonl"
    with MetricsWriter(path) as writer:
        writer.write({"role": "learner", "learner_step": 1})
    with open(path, "a") as file:
        file.write('{"role": "learner", "learner_st')  # the previous run killed mid-row
    with MetricsWriter(path) as writer:
        writer.write({"role": "learner", "learner_step": 2})
    with MetricsWriter(path):  # a whole last line is left as it is
        pass
    assert [row["learner_step"] for row in read_metrics(path)] == [1, 2]
    assert path.read_bytes().count(b"\n") == 3 and path.read_bytes().endswith(b"}\n")


def test_rewind_moves_the_rows_after_a_time_and_keeps_them_beside(tmp_path):
    path = tmp_path / "metrics.jsonl"
    with MetricsWriter(path) as writer:
        for step in range(1, 7):
            writer.write({"time": 100.0 + step, "role": "learner", "learner_step": step})
    with open(path, "a") as file:
        file.write('{"time": 107, "role"')
    assert rewind(path, 103.5) == 4  # steps 4-6 and the torn line
    assert [row["learner_step"] for row in read_metrics(path)] == [1, 2, 3]
    assert [row["learner_step"] for row in read_metrics(superseded_file(path))] == [4, 5, 6]
    assert rewind(path, 103.5) == 0 and rewind(tmp_path / "missing.jsonl", 0.0) == 0
    assert rewind(path, 0.0) == 3 and read_metrics(path) == [] and len(read_metrics(superseded_file(path))) == 6
