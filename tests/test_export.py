"""The exported policy's input: a user env's own observations mapped inside, byte for byte as TRAIL maps them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from trail.export import EnvInput, example_observation, sidecar
from trail.tasks.observation_map import ObservationMap, area_resize

SPACE = gym.spaces.Dict({
    "wrist": gym.spaces.Box(0.0, 1.0, (45, 61, 3), np.float64),  # a float camera: scaled by 255, resized
    "overhead": gym.spaces.Box(0, 255, (30, 30, 3), np.uint8),  # a uint8 camera: resized
    "pixels_side": gym.spaces.Box(0, 255, (16, 16, 3), np.uint8),  # already TRAIL's name and size
    "joints": gym.spaces.Box(-np.inf, np.inf, (2, 3), np.float64),  # flattened to float32
})  # fmt: skip


def _batch(space: gym.Space, count: int, seed: int):
    space.seed(seed)
    samples = [space.sample() for _ in range(count)]
    if isinstance(space, gym.spaces.Dict):
        return {key: np.stack([s[key] for s in samples]) for key in space.spaces}
    return np.stack(samples)


def test_the_env_input_maps_a_users_observations_byte_for_byte_as_trail_does():
    observations = ObservationMap.build(SPACE, camera_keys=("wrist",), image_size=16)
    raw = _batch(SPACE, 5, seed=0)
    expected = observations.stacked(raw)
    with torch.no_grad():
        mapped = EnvInput(observations)({key: torch.from_numpy(value) for key, value in raw.items()})
    assert set(mapped) == set(expected) == {"pixels_wrist", "pixels_overhead", "pixels_side", "joints"}
    for key, value in expected.items():
        got = mapped[key].numpy()
        assert got.dtype == value.dtype and got.shape == value.shape, key
        np.testing.assert_array_equal(got, value, err_msg=key)
    assert expected["pixels_wrist"].std() > 10  # real pictures, not a constant that would match anyway


def test_the_env_input_takes_a_box_envs_array_as_one_tensor():
    space = gym.spaces.Box(-1.0, 1.0, (3, 2), np.float64)
    observations = ObservationMap.build(space)
    raw = _batch(space, 4, seed=1)
    mapped = EnvInput(observations)(torch.from_numpy(raw))
    np.testing.assert_array_equal(mapped["state"].numpy(), observations.stacked(raw)["state"])
    assert isinstance(example_observation(space), torch.Tensor)
    info = sidecar(space, np.zeros(2, np.float32), np.ones(2, np.float32))
    assert info["input"] == "array" and info["observations"] == {"shape": [3, 2], "dtype": "float64"}


@pytest.mark.parametrize(("height", "width", "size"), [(48, 48, 32), (45, 61, 16), (20, 20, 32), (64, 64, 16)])
def test_area_resize_is_the_networks_area_interpolation_rounded(height, width, size):
    frames = np.random.default_rng(2).integers(0, 256, (3, height, width, 3), dtype=np.uint8)
    reference = torch.nn.functional.interpolate(torch.from_numpy(frames).permute(0, 3, 1, 2).double(),
                                                size=(size, size), mode="area")  # fmt: skip
    rounded = torch.round(reference).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    np.testing.assert_array_equal(area_resize(frames, size), rounded)
