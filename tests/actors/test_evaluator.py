"""The evaluator against the real env, parameter source and demos: episodes, D means, the period rule, the process."""

from __future__ import annotations

import multiprocessing
import re
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from trail.actors.actor import ActingNetworks
from trail.actors.evaluator import (
    Evaluator,
    colour_effect,
    demo_frames,
    evaluator_process,
    late_demo_figures,
    mean_score,
    run_episode,
    score_frames,
)
from trail.config import validate_config
from trail.demos.episodes import Episode
from trail.demos.record import record
from trail.demos.replays import LateFrames
from trail.demos.store import dataset_ids, write_dataset
from trail.envs import env_from_config
from trail.launch.rundir import RunDir, demo_variant
from trail.learner.learner import Learner
from trail.params import SharedParameters
from trail.sections import RerunConfig
from trail.telemetry.media import EVAL_EPISODE, load_media, save_media
from trail.telemetry.metrics import read_metrics

LENGTH = 20
ROW_KEYS = {"time", "role", "learner_step", "param_version", "eval_episodes", "eval_return", "eval_success",
            "eval_success_stderr", "d_train_demos", "d_holdout_demos", "d_agent"}  # fmt: skip


def make_config(method: str = "gail", observation: str = "features", **eval_):
    return validate_config(
        {
            "env": {"task": "jaco/reach", "observation": observation, "image_size": 32, "episode_length": LENGTH},
            "learner": {"method": method, "device": "cpu", "encoder_channels": [8, 8, 8],
                        "policy_hidden_sizes": [32], "critic_hidden_sizes": [32]},
            "discriminator": {"encoder_channels": [8, 8, 8], "input_size": 32, "hidden_sizes": [16]},
            "replay": {"constraint_batch_size": 0},
            "eval": {"episodes": 2, "period": 100, "seed": 7, "demo_frames": 30, **eval_},
        }
    )  # fmt: skip


def setup(method: str = "gail", observation: str = "features", **eval_):
    config = make_config(method, observation, **eval_)
    env = env_from_config(config.env, seed=0)
    learner = Learner(config, env.observation_space, env.action_space)
    return config, env, learner


def acting(config, env, learner) -> ActingNetworks:
    networks = ActingNetworks(config, env.observation_space, env.action_space)
    networks.load(learner.export_params())
    return networks


@pytest.fixture(autouse=True)
def one_thread():
    """As in the evaluator process: batch-1 forward passes on one thread (more only contend on a busy machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def episodes() -> list[Episode]:
    """Three successful expert episodes of the features config (two for training, one held out)."""
    return record("jaco/reach", 3, seed=0, variant=demo_variant(make_config())).episodes


def wait_for(condition, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.01)


def test_run_episode_is_deterministic_for_a_seed_and_runs_to_the_time_limit():
    config, env, learner = setup("gail")
    networks = acting(config, env, learner)
    first, again, other = (run_episode(networks, env, seed) for seed in (3, 3, 4))
    assert first.length == LENGTH and len(first.rewards) == LENGTH and len(first.scores) == LENGTH + 1
    assert first.scores == again.scores and first.return_ == again.return_ and first.success == again.success
    assert other.scores != first.scores
    assert isinstance(first.success, bool) and first.return_ == sum(first.rewards) and first.frames is None
    assert all(0.0 < score < 1.0 for score in first.scores)
    with pytest.raises(ValueError, match="no camera"):
        run_episode(networks, env, 3, record=True)
    env.close()


def test_recorded_pixel_episode_keeps_every_camera_frame_and_no_scores_without_a_discriminator():
    config, env, learner = setup("d4pgfd", "pixels")
    result = run_episode(acting(config, env, learner), env, 5, record=True)
    assert result.scores == [] and result.length == LENGTH
    assert len(result.frames) == LENGTH + 1 and result.frames[0].shape == (32, 32, 3)
    observation, _ = env.reset(seed=5)
    np.testing.assert_array_equal(result.frames[0], observation["pixels_front"])  # the reset's frame first
    env.close()


def test_mean_score_scores_an_evenly_spaced_subsample(episodes):
    config, env, learner = setup("gail")
    networks = acting(config, env, learner)
    frames = demo_frames(episodes[:2])
    assert set(frames) == set(episodes[0].observations) and len(frames["task_state"]) == 2 * (LENGTH + 1)
    np.testing.assert_array_equal(frames["task_state"][LENGTH + 1], episodes[1].observations["task_state"][0])
    scores = score_frames(networks, frames)
    assert mean_score(networks, frames, 1000) == pytest.approx(scores.mean(), rel=1e-6)
    assert mean_score(networks, frames, 2) == pytest.approx(scores[[0, -1]].mean(), rel=1e-6)  # both ends
    limited = demo_frames(episodes[:2], limit=5)
    np.testing.assert_array_equal(limited["task_state"][[0, -1]], frames["task_state"][[0, -1]])
    assert len(limited["task_state"]) == 5 and mean_score(networks, {}, 10) is None
    config, env, learner = setup("d4pgfd")
    assert mean_score(acting(config, env, learner), frames, 10) is None
    env.close()


def test_the_colour_effect_is_the_mean_logit_as_recorded_minus_on_the_twins(episodes):
    config, env, learner = setup("gail")
    networks = acting(config, env, learner)
    recorded, twins = demo_frames(episodes[:1]), demo_frames(episodes[1:2])  # any two frame sets of one length
    pairs = LateFrames(recorded, twins, 1)
    with torch.no_grad():  # D on each set in one pass, apart from the evaluator's batched scoring
        logits = [networks.discriminator({k: torch.as_tensor(v) for k, v in f.items()}).float().numpy()
                  for f in (recorded, twins)]  # fmt: skip
    expected = float(np.mean(logits[0] - logits[1]))
    figures = late_demo_figures(networks, pairs, "holdout_")
    assert figures["holdout_late_demos_colour_effect"] == pytest.approx(expected, rel=1e-5)
    assert figures["holdout_late_demos_logit"] - figures["holdout_late_demos_agent_body_logit"] == pytest.approx(
        expected, rel=1e-4, abs=1e-6)  # fmt: skip
    assert set(figures) == {f"holdout_{k}" for k in ("d_late_demos", "d_late_demos_agent_body", "late_demos_logit",
                            "late_demos_agent_body_logit", "late_demos_colour_effect", "reliance_ratio")}  # fmt: skip
    assert colour_effect(networks, pairs) == {"constraint_colour_effect": pytest.approx(expected, rel=1e-5)}
    assert colour_effect(networks, None) == {} and late_demo_figures(networks, None) == {}
    env.close()


@pytest.mark.parametrize("method", ["gail", "trail", "d4pgfd"])
def test_evaluate_reports_one_row_with_success_return_and_d_means(method, episodes):
    config, env, learner = setup(method)
    params = SharedParameters.create(learner.export_params())
    try:
        evaluator = Evaluator(config, params, env, demo_frames(episodes[:2]), demo_frames(episodes[2:]))
        bundle = learner.export_params()
        row = evaluator.evaluate(bundle)
        assert set(row) == ROW_KEYS and row["role"] == "evaluator" and row["eval_episodes"] == 2
        assert (row["learner_step"], row["param_version"]) == (0, bundle["version"])
        assert 0.0 <= row["eval_success"] <= 1.0 and row["eval_success_stderr"] >= 0.0
        expected = [run_episode(evaluator.networks, env, seed) for seed in (7, 8)]  # eval.seed + i
        assert row["eval_return"] == pytest.approx(np.mean([r.return_ for r in expected]))
        assert row["eval_success"] == np.mean([r.success for r in expected])
        again = evaluator.evaluate(bundle)
        assert {k: v for k, v in again.items() if k != "time"} == {k: v for k, v in row.items() if k != "time"}
        d_keys = ("d_train_demos", "d_holdout_demos", "d_agent")
        if method == "d4pgfd":
            assert all(row[key] is None for key in d_keys)
        else:
            assert all(0.0 < row[key] < 1.0 for key in d_keys)
        assert all(row[key] is not None for key in ROW_KEYS - set(d_keys))
        assert (
            Evaluator(config, params, env, demo_frames(episodes[:2]), None).evaluate(bundle)["d_holdout_demos"] is None
        )
    finally:
        params.close()
        env.close()


def test_run_evaluates_the_first_version_then_once_per_period_at_the_newest_step():
    config, env, learner = setup("d4pgfd", episodes=1)
    params = SharedParameters.create(learner.export_params())
    evaluator = Evaluator(config, params, env)
    rows, stop = [], threading.Event()

    def publish(step: int) -> int:
        bundle = learner.export_params()
        bundle["learner_step"] = step
        params.publish(bundle)
        return bundle["version"]

    polls = []

    def should_stop() -> bool:  # asked once per turn of the evaluator's loop
        polls.append(len(rows))
        return stop.is_set()

    thread = threading.Thread(target=evaluator.run, args=(should_stop, rows.append, 0.01))
    try:
        thread.start()
        wait_for(lambda: len(polls) >= 3)  # it looked for parameters twice and came round again
        assert rows == [] and set(polls) == {0}  # nothing published yet: the evaluator waits
        for step, evaluated in [(0, True), (50, False), (99, False), (250, True), (260, False), (299, False),
                                (300, True)]:  # fmt: skip
            count, version = len(rows), publish(step)
            wait_for(lambda version=version: evaluator.handled_version == version)
            assert len(rows) == count + evaluated, f"step {step}"
        assert [row["learner_step"] for row in rows] == [0, 250, 300]
        assert all(row["eval_episodes"] == 1 for row in rows)
        stop.set()
        thread.join(30)
        assert not thread.is_alive()
    finally:
        stop.set()
        thread.join(30)
        params.close()
        env.close()


class CountingResets(gym.Wrapper):
    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.resets = 0

    def reset(self, **kwargs):
        self.resets += 1
        return self.env.reset(**kwargs)


def test_run_stops_between_episodes_without_writing_a_partial_row():
    config, env, learner = setup("d4pgfd", episodes=3)
    env = CountingResets(env)
    params = SharedParameters.create(learner.export_params())
    try:
        params.publish(learner.export_params())
        calls = iter(range(100))
        rows = []
        Evaluator(config, params, env).run(lambda: next(calls) >= 2, rows.append, poll=0.01)
        assert rows == [] and env.resets == 1  # asked to stop after the first episode: no second one
    finally:
        params.close()
        env.close()


def test_evaluator_process_writes_rows_and_logs_until_stopped(tmp_path: Path, episodes):
    config, env, learner = setup("gail")
    env.close()
    run = RunDir(tmp_path / "run")
    run.prepare()
    run.write_config(config)
    variant = demo_variant(config)
    train_id, holdout_id = dataset_ids(config.env.task, variant)
    paths = {
        split: str(write_dataset(dataset_id, part, run.demos, task=config.env.task, variant=variant))
        for split, dataset_id, part in (("train", train_id, episodes[:2]), ("holdout", holdout_id, episodes[2:]))
    }
    run.write_state({"demos": paths})
    params = SharedParameters.create(learner.export_params())
    context = multiprocessing.get_context("spawn")
    stop = context.Event()
    process = context.Process(target=evaluator_process, args=(config, str(run.path), params.handle, stop))
    try:
        params.publish(learner.export_params())
        process.start()
        wait_for(lambda: read_metrics(run.metrics_file, role="evaluator"), timeout=120)
        stop.set()
        process.join(60)
        assert process.exitcode == 0
        rows = read_metrics(run.metrics_file, role="evaluator")
        assert len(rows) == 1 and set(rows[0]) == ROW_KEYS and rows[0]["learner_step"] == 0
        assert 0.0 < rows[0]["d_train_demos"] < 1.0 and 0.0 < rows[0]["d_holdout_demos"] < 1.0
        log = (run.logs / "evaluator.log").read_text()
        assert re.search(
            r"^evaluator \S+ \S+ INFO step 0 \(version 2\): success 0\.\d{3} ± .*holdout demos 0\.\d{3}$", log, re.M
        )
        assert "stopped after 1 evaluations" in log
    finally:
        stop.set()
        if process.is_alive():
            process.kill()
        process.join(10)
        params.close()


def test_evaluate_saves_one_episode_with_scores_and_saliency_once_per_image_period(tmp_path):
    config = make_config("gail", "pixels").model_copy(update={"rerun": RerunConfig(image_period=100)})
    env = env_from_config(config.env, seed=0)
    learner = Learner(config, env.observation_space, env.action_space)
    params = SharedParameters.create(learner.export_params())
    saved: list[str] = []

    def save(name, arrays):
        saved.append(name)
        return save_media(tmp_path, name, arrays)

    try:
        evaluator = Evaluator(config, params, env, save_media=save)
        bundle = learner.export_params()
        row = evaluator.evaluate(bundle)
        arrays = load_media(tmp_path, row["media"])
        assert str(arrays["kind"]) == EVAL_EPISODE and arrays["frames"].shape == (8, 32, 32, 3)
        assert arrays["frame_index"][0] == 0 and arrays["frame_index"][-1] == LENGTH  # first to last frame
        first = run_episode(evaluator.networks, env, config.eval.seed, record=True)
        np.testing.assert_array_equal(arrays["frames"], np.stack(first.frames)[arrays["frame_index"]])
        assert arrays["rewards"].shape == (LENGTH,) and arrays["scores"].shape == (LENGTH + 1,)
        np.testing.assert_allclose(arrays["scores"], first.scores, rtol=1e-5)
        assert arrays["saliency"].shape == (8, 32, 32) and (arrays["saliency"] >= 0).all()
        assert arrays["saliency"].max() > 0
        assert "video" not in arrays  # kept only for a tracker
        assert "media" not in evaluator.evaluate(bundle)  # the period has not come round again
        bundle["learner_step"] = 100
        assert "media" in evaluator.evaluate(bundle) and len(saved) == 2
    finally:
        params.close()
        env.close()


def test_a_run_with_a_tracker_keeps_each_recorded_episode_whole_for_its_video(tmp_path):
    config = make_config("gail", "pixels").model_copy(update={"rerun": RerunConfig(image_period=100)})
    config = config.model_copy(update={"tracking": config.tracking.model_copy(update={"tensorboard": True})})
    env = env_from_config(config.env, seed=0)
    learner = Learner(config, env.observation_space, env.action_space)
    params = SharedParameters.create(learner.export_params())
    try:
        evaluator = Evaluator(config, params, env, save_media=lambda name, arrays: save_media(tmp_path, name, arrays))
        arrays = load_media(tmp_path, evaluator.evaluate(learner.export_params())["media"])
        first = run_episode(evaluator.networks, env, config.eval.seed, record=True)
        np.testing.assert_array_equal(arrays["video"], np.stack(first.frames))  # every frame, T + 1 of them
        assert arrays["video"].shape == (LENGTH + 1, 32, 32, 3) and float(arrays["fps"]) == env.metadata["render_fps"]
        np.testing.assert_array_equal(arrays["frames"], arrays["video"][arrays["frame_index"]])
    finally:
        params.close()
        env.close()
