"""Any Minari dataset as demonstrations: mapped as the env's observations are, refused in one line if it differs."""

from __future__ import annotations

import gymnasium as gym
import minari
import numpy as np
import pytest
from minari.data_collector import EpisodeBuffer

from tests.tasks.toys import TOY, Toy
from trail.config import load_config
from trail.demos.datasets import check_dataset, load_demos, written_by_trail
from trail.demos.episodes import DemoError
from trail.envs import env_from_config


def record(env: gym.Env, episodes: int, steps: int) -> list[EpisodeBuffer]:
    """Episodes of a fixed action, as Minari episode buffers (stacked observations, T + 1 of them)."""
    buffers = []
    for seed in range(episodes):
        observation, _ = env.reset(seed=seed)
        frames, actions = [observation], []
        for _ in range(steps):
            action = np.full(env.action_space.shape, 0.5, np.float32)
            observation, *_ = env.step(action)
            frames.append(observation)
            actions.append(action)
        dict_space = isinstance(frames[0], dict)
        stacked = {key: np.stack([f[key] for f in frames]) for key in frames[0]} if dict_space else np.stack(frames)
        buffers.append(EpisodeBuffer(seed=seed, observations=stacked, actions=np.stack(actions),
                                     rewards=np.zeros(steps), terminations=np.zeros(steps, bool),
                                     truncations=np.eye(1, steps, steps - 1, dtype=bool)[0]))  # fmt: skip
    return buffers


@pytest.fixture
def toy_dataset(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = Toy()
    minari.create_dataset_from_buffers("toy/push-v0", record(env, 3, 5), env=env, jpeg_encoding=False)
    return "toy/push-v0"


def config(**env: object):
    overrides = [f"env.task={TOY}", "replay.demos=toy/push-v0", "env.camera_keys=[camera]", "env.image_size=16",
                 *(f"env.{k}={v}" for k, v in env.items())]  # fmt: skip
    return load_config(None, overrides)


def test_a_minari_dataset_loads_with_the_envs_keys_shapes_and_dtypes(toy_dataset):
    cfg = config()
    env = env_from_config(cfg.env)
    episodes = load_demos(toy_dataset, cfg.env)
    assert not written_by_trail(toy_dataset) and len(episodes) == 3
    first = episodes[0]
    assert first.seed == 0 and first.initial_poses == {} and len(first) == 5
    for key, space in env.observation_space.spaces.items():
        assert first.observations[key].shape == (6, *space.shape) and first.observations[key].dtype == space.dtype
    # Frame for frame what the env gives from the same seed and actions.
    observation, _ = env.reset(seed=0)
    for t in range(3):
        for key in observation:
            np.testing.assert_allclose(first.observations[key][t], observation[key], rtol=1e-6)
        observation, *_ = env.step(np.ones(2, np.float32) * 0.25)  # the wrapper's [-1, 1]: 0.25 -> 0.5
    check_dataset(toy_dataset, cfg.env, env.observation_space)  # the same env: accepted


def test_a_dataset_of_other_observations_is_refused_naming_the_keys(toy_dataset, tmp_path):
    cfg = config(render_as_camera="true")
    env = env_from_config(cfg.env)
    with pytest.raises(DemoError) as caught:
        check_dataset(toy_dataset, cfg.env, env.observation_space)
    message = str(caught.value)
    assert "pixels_render: dataset missing, env (16, 16, 3)" in message and "\n" not in message


def test_a_dataset_of_another_gym_env_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = gym.make("Pendulum-v1")
    minari.create_dataset_from_buffers("pend/swing-v0", record(env, 1, 3), env=env)
    cfg = load_config(None, ["env.task=gym:MountainCarContinuous-v0", "replay.demos=pend/swing-v0"])
    mapped = env_from_config(cfg.env)
    with pytest.raises(DemoError, match="was recorded in 'Pendulum-v1': expected 'MountainCarContinuous-v0'"):
        check_dataset("pend/swing-v0", cfg.env, mapped.observation_space)
