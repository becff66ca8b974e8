"""A user's gymnasium env as a TRAIL task: task specs, the observation map, the wrapper, and what is refused."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tests.tasks.toys import TOY, Toy
from trail.config import ConfigError, load_config
from trail.envs import env_from_config
from trail.observations import camera_keys, proprio_keys
from trail.tasks.gym_env import TrailEnv, UserTaskError, checker_warnings, make_user_env, registered_length
from trail.tasks.observation_map import ObservationError, ObservationMap


def test_a_dict_keeps_its_keys_and_images_become_resized_uint8_cameras():
    space = Toy().observation_space
    mapped = ObservationMap.build(space, camera_keys=("camera",), image_size=16)
    assert set(mapped.space.spaces) == {"position", "grid", "pixels_camera"}
    assert mapped.space["pixels_camera"].shape == (16, 16, 3) and mapped.space["pixels_camera"].dtype == np.uint8
    assert mapped.space["grid"].shape == (4,) and mapped.space["grid"].dtype == np.float32
    one = mapped(Toy()._observation())
    assert one["pixels_camera"].shape == (16, 16, 3) and int(one["pixels_camera"][0, 0, 0]) == 128  # 0.5 * 255
    stacked = mapped.stacked({k: np.stack([v] * 3) for k, v in Toy()._observation().items()})
    assert stacked["pixels_camera"].shape == (3, 16, 16, 3) and stacked["position"].shape == (3, 2)
    np.testing.assert_array_equal(stacked["pixels_camera"][1], one["pixels_camera"])


def test_a_box_becomes_one_state_key_and_a_uint8_image_box_one_camera():
    state = ObservationMap.build(gym.spaces.Box(-1, 1, (3, 2), np.float64))
    assert list(state.space.spaces) == ["state"] and state.space["state"].shape == (6,)
    image = ObservationMap.build(gym.spaces.Box(0, 255, (64, 64, 3), np.uint8), image_size=64)
    assert list(image.space.spaces) == ["pixels_image"]


@pytest.mark.parametrize(
    ("space", "camera_keys", "message"),
    [
        (gym.spaces.Discrete(3), (), "expected a Dict of Boxes or a Box"),
        (gym.spaces.Dict({"a": gym.spaces.Discrete(3)}), (), "observation key 'a' is Discrete(3)"),
        (gym.spaces.Dict({"a": gym.spaces.Dict({"b": gym.spaces.Box(0, 1, (2,))})}), (), "'a' is a nested Dict"),
        (gym.spaces.Dict({"a": gym.spaces.Box(0, 1, (4, 4))}), ("a",), "'a' has shape (4, 4): expected H x W x 3"),
        (gym.spaces.Dict({"a": gym.spaces.Box(0, 1, (2,))}), ("b",), "env.camera_keys names 'b'"),
        (gym.spaces.Dict({"x/y": gym.spaces.Box(0, 1, (2,))}), (), "'/' is HDF5's group separator"),
    ],
)  # fmt: skip
def test_a_space_trail_cannot_use_is_refused_naming_the_key_and_why(space, camera_keys, message):
    with pytest.raises(ObservationError) as caught:
        ObservationMap.build(space, camera_keys)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_the_wrapper_rescales_actions_to_the_envs_bounds_and_reports_success_and_the_step_limit():
    env = make_user_env(TOY, {}, camera_keys=("camera",), image_size=16, episode_length=3)
    assert isinstance(env, TrailEnv) and env.action_space.low.tolist() == [-1.0, -1.0]
    observation, info = env.reset(seed=4)
    assert info["success"] is None and set(observation) == set(env.observation_space.spaces)
    assert env.observation_space.contains(observation)
    *_, truncated, info = env.step(np.array([1.0, -0.5], np.float32))
    np.testing.assert_allclose(env.unwrapped.actions[-1], [2.0, -1.0])  # [-1, 1] onto [-2, 2]
    assert info["success"] is False and not truncated
    env.step(np.zeros(2, np.float32))
    assert env.step(np.zeros(2, np.float32))[3]  # the third step: env.episode_length
    plain = make_user_env(TOY, {"success_key": None}, camera_keys=("camera",))
    assert plain.reset(seed=0)[1]["success"] is None and plain.step(np.zeros(2, np.float32))[4]["success"] is None


def test_render_as_camera_adds_the_render_and_the_config_maps_a_gym_id(monkeypatch):
    env = make_user_env(TOY, {}, camera_keys=("camera",), image_size=16,
                        render_as_camera=True)  # fmt: skip
    assert camera_keys(env.observation_space) == ["pixels_camera", "pixels_render"]
    assert proprio_keys(env.observation_space) == ["grid", "position"]
    config = load_config(None, ["env.task=gym:Pendulum-v1", "replay.demos=/nowhere"])
    assert config.env.episode_length == registered_length("gym:Pendulum-v1") == 200
    pendulum = env_from_config(config.env, seed=0)
    assert list(pendulum.observation_space.spaces) == ["state"] and pendulum.observation_space["state"].shape == (3,)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["env.task=gym:NoSuchEnv-v9"], "env.task 'gym:NoSuchEnv-v9': 'NoSuchEnv-v9' is not a registered gymnasium id"),
        (["env.task=entry:no.such.module:make"], "module 'no.such.module' does not import"),
        (["env.task=entry:json:no_such_callable"], "module 'json' has no 'no_such_callable'"),
        (["env.task=entry:json"], "expected entry:<module>:<callable>"),
        (["env.task=gym:Pendulum-v1"], "replay.demos = null with env.task 'gym:Pendulum-v1'"),
        (["env.task=gym:Pendulum-v1", "replay.demos=/d", "env.variant.distractors=2"], "env.variant"),
        (["env.task=gym:Pendulum-v1", "replay.demos=/d", "replay.constraint_source=random"], "expected env.expert"),
        (["env.task=gym:Pendulum-v1", "replay.demos=/d", "env.expert=gym:Nope-v0"], "env.expert 'gym:Nope-v0'"),
        (["env.kwargs.g=9.81"], "env.kwargs: for a user's env"),
    ],
)  # fmt: skip
def test_bad_task_specs_are_one_line_config_errors(overrides, message):
    with pytest.raises(ConfigError) as caught:
        load_config(None, overrides)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_an_env_trail_cannot_act_in_or_one_that_raises_is_one_line():
    with pytest.raises(UserTaskError, match="action space Discrete"):
        make_user_env("gym:CartPole-v1", {})
    with pytest.raises(UserTaskError, match=r"TypeError: .*unexpected keyword argument 'nope'"):
        make_user_env(TOY, {"nope": 1})
    with pytest.raises(UserTaskError, match="render_mode 'rgb_array'"):
        make_user_env(TOY, {"render_mode": None}, render_as_camera=True)


def test_the_env_checker_warnings_are_collected_once_each():
    warnings = checker_warnings(Toy(bound=2.0))
    assert warnings and len(warnings) == len(set(warnings))
    assert any("symmetric and normalized" in w or "action space" in w for w in warnings), warnings
