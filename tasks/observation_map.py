"""A user env's observations in TRAIL's form: a flat dict of 1-D float features and uint8 H x W x 3 cameras.

Built once from the env's own observation space and the config (`env.camera_keys`, `env.image_size`), the same
map serves the env's every step and the stacked observations of a Minari dataset recorded in it, so the
demonstrations and the actors' frames have one set of keys, shapes and dtypes:

- a Dict space keeps its keys; a Box at the top becomes the one key `state` (an image Box, `image`);
- image keys (uint8 H x W x 3, or named in `env.camera_keys`) become cameras, `pixels_<key>` (TRAIL finds cameras
  by that prefix), resized to `env.image_size` where they differ;
- every other Box becomes a flat float32 feature vector.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from trail.observations import CAMERA_PREFIX, area_bins

STATE_KEY, IMAGE_KEY = "state", "image"


class ObservationError(ValueError):
    """An observation space TRAIL cannot use; the message is one line naming the key and why."""


@dataclasses.dataclass(frozen=True)
class _Entry:
    source: str  # the env's key ("" for a top-level Box)
    target: str  # TRAIL's key
    camera: bool
    shape: tuple[int, ...]  # the env's shape of one observation
    scale: float = 1.0  # a float camera in [0, 1] is scaled by 255 into uint8


def _is_image(space: gym.spaces.Box) -> bool:
    return space.dtype == np.uint8 and len(space.shape) == 3 and space.shape[-1] == 3


@dataclasses.dataclass(frozen=True)
class ObservationMap:
    """The map from an env's observation space to TRAIL's (`space`); call it on one observation or `stacked`."""

    entries: tuple[_Entry, ...]
    image_size: int
    space: gym.spaces.Dict

    @classmethod
    def build(cls, space: gym.Space, camera_keys: Sequence[str] = (), image_size: int = 64) -> ObservationMap:
        """The map of `space`; ObservationError naming the key TRAIL cannot use."""
        if isinstance(space, gym.spaces.Dict):
            items = list(space.spaces.items())
        elif isinstance(space, gym.spaces.Box):
            items = [("", space)]
        else:
            raise ObservationError(f"observation space {space}: expected a Dict of Boxes or a Box")
        named = set(camera_keys)
        known = {key for key, _ in items} | ({IMAGE_KEY} if items and items[0][0] == "" else set())
        missing = sorted(named - known)
        if missing:
            raise ObservationError(f"env.camera_keys names {missing[0]!r}: the observation has only {sorted(known)}")
        entries, spaces = [], {}
        for key, sub in items:
            shown = key or "the observation"
            if isinstance(sub, gym.spaces.Dict):
                raise ObservationError(f"observation key {shown!r} is a nested Dict: expected a flat Dict of Boxes")
            if not isinstance(sub, gym.spaces.Box):
                raise ObservationError(f"observation key {shown!r} is {sub}: expected a Box (features or an image)")
            camera = _is_image(sub) or (key or IMAGE_KEY) in named
            if camera:
                if len(sub.shape) != 3 or sub.shape[-1] != 3:
                    raise ObservationError(f"observation key {shown!r} has shape {sub.shape}: expected H x W x 3")
                target = key if key.startswith(CAMERA_PREFIX) else f"{CAMERA_PREFIX}{key or IMAGE_KEY}"
                spaces[target] = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
            else:
                if "/" in key:
                    raise ObservationError(f"observation key {key!r}: '/' is HDF5's group separator, expected none")
                target = key or STATE_KEY
                if target.startswith(CAMERA_PREFIX):
                    raise ObservationError(f"observation key {key!r} is not an image but starts with {CAMERA_PREFIX!r},"
                                           " which TRAIL keeps for cameras")  # fmt: skip
                size = int(np.prod(sub.shape))
                spaces[target] = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)
            unit = camera and sub.dtype != np.uint8 and bool(np.all(np.asarray(sub.high) <= 1.0))
            entries.append(_Entry(key, target, camera, tuple(sub.shape), 255.0 if unit else 1.0))
        if len(spaces) != len(entries):
            raise ObservationError(f"observation keys map onto one TRAIL key twice: {[e.target for e in entries]}")
        return cls(tuple(entries), image_size, gym.spaces.Dict(spaces))

    def __call__(self, observation: Any) -> dict[str, np.ndarray]:
        """One of the env's observations in TRAIL's form."""
        return {
            entry.target: self._value(entry, self._get(observation, entry), stacked=False) for entry in self.entries
        }

    def stacked(self, observations: Any) -> dict[str, np.ndarray]:
        """Stacked observations (each value (N, ...), as a Minari dataset gives them) in TRAIL's form."""
        return {
            entry.target: self._value(entry, self._get(observations, entry), stacked=True) for entry in self.entries
        }

    @staticmethod
    def _get(observation: Any, entry: _Entry) -> np.ndarray:
        if not entry.source:
            return np.asarray(observation)
        if not isinstance(observation, Mapping) or entry.source not in observation:
            raise ObservationError(f"observation has no key {entry.source!r}: expected the env's keys")
        return np.asarray(observation[entry.source])

    def _value(self, entry: _Entry, value: np.ndarray, stacked: bool) -> np.ndarray:
        expected = ((value.shape[0],) if stacked else ()) + entry.shape
        if value.shape != expected:
            raise ObservationError(
                f"observation key {entry.source or 'the observation'!r} has shape {value.shape[int(stacked) :]}: "
                f"expected {entry.shape}"
            )
        if not entry.camera:
            return value.reshape((len(value), -1) if stacked else (-1,)).astype(np.float32)
        images = value if stacked else value[None]
        if images.dtype != np.uint8:
            images = np.clip(np.rint(images.astype(np.float32) * entry.scale), 0, 255).astype(np.uint8)
        if images.shape[1:3] != (self.image_size, self.image_size):
            images = area_resize(images, self.image_size)
        return images if stacked else images[0]


def area_resize(images: np.ndarray, size: int) -> np.ndarray:
    """uint8 [N, H, W, 3] -> [N, size, size, 3]: each pixel the mean of its area bin, rounded half to even. The
    bins' sums are whole numbers, exact in float32, so the exported policy's torch resize gives the same bytes."""
    rows, row_counts = area_bins(images.shape[1], size)
    columns, column_counts = area_bins(images.shape[2], size)
    sums = rows @ images.astype(np.float32).transpose(0, 3, 1, 2) @ columns.T  # [N, 3, size, size]
    means = sums / np.outer(row_counts, column_counts)
    return np.rint(means).astype(np.uint8).transpose(0, 2, 3, 1)
