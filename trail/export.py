"""A trained policy out of the framework: the env's own observation -> action, as one module.

`ExportedPolicy` is what an actor runs (`ActorCritic.act`, actions in [-1, 1]) followed by the affine map onto
the env's own action bounds (the one `TrailEnv` applies; the identity on TRAIL's tasks). For a user's env it
starts with `EnvInput`, TRAIL's observation map (renaming, flattening, float scaling, resizing) in torch, so it
acts on what the env's `reset` and `step` return. `write_export` saves it as TorchScript (`.pt`, torch.jit.trace)
or ONNX (`.onnx`, with the `onnx` extra) and writes the sidecar JSON (`<file>.json`): the observation's keys,
shapes and dtypes, the action space, the config digest and the checkpoint. Neither file needs trail to load:
TorchScript's and onnxruntime's own loaders run them.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from trail.agent.networks import ActorCritic
from trail.observations import area_bins

if TYPE_CHECKING:
    from trail.tasks.gym_env import TrailEnv
    from trail.tasks.observation_map import ObservationMap

FORMATS = {".pt": "torchscript", ".onnx": "onnx"}
SIDECAR_FORMAT = 2  # 2: the env's own observation (a user env's keys, or one array)


class ExportError(ValueError):
    """An export that cannot be made; the message is one line."""


class EnvInput(nn.Module):
    """A user env's own observations (batched: its keys, dtypes and image sizes; a plain tensor for a Box env) ->
    TRAIL's observation dict, as `ObservationMap` makes it: renamed keys, flat float32 features, uint8 cameras
    scaled from [0, 1] where the env's are floats and area-resized to `env.image_size`, byte for byte."""

    def __init__(self, observations: ObservationMap):
        super().__init__()
        self.entries = observations.entries
        self.size = observations.image_size
        for index, entry in enumerate(self.entries):
            if entry.camera and entry.shape[:2] != (self.size, self.size):
                rows, row_counts = area_bins(entry.shape[0], self.size)
                columns, column_counts = area_bins(entry.shape[1], self.size)
                self.register_buffer(f"rows{index}", torch.from_numpy(rows))
                self.register_buffer(f"columns{index}", torch.from_numpy(columns.T.copy()))
                self.register_buffer(f"counts{index}", torch.from_numpy(np.outer(row_counts, column_counts)))

    def forward(self, observation: dict[str, Tensor] | Tensor) -> dict[str, Tensor]:
        mapped = {}
        for index, entry in enumerate(self.entries):
            value = observation[entry.source] if entry.source else observation
            if not entry.camera:
                mapped[entry.target] = value.reshape(value.shape[0], -1).float()
                continue
            if value.dtype != torch.uint8:  # as ObservationMap: scaled, rounded and clipped into uint8 first
                value = torch.round(value.float() * entry.scale).clamp(0.0, 255.0).to(torch.uint8)
            if hasattr(self, f"rows{index}"):
                rows, columns = getattr(self, f"rows{index}"), getattr(self, f"columns{index}")
                sums = rows @ value.permute(0, 3, 1, 2).float() @ columns  # whole numbers: exact in float32
                value = torch.round(sums / getattr(self, f"counts{index}")).to(torch.uint8).permute(0, 2, 3, 1)
            mapped[entry.target] = value
        return mapped


class ExportedPolicy(nn.Module):
    """Observation (batched) -> action [B, A] in the env's units. The observation is the env's own: TRAIL's dict
    (uint8 [B, H, W, 3] cameras, float32 [B, D] features) for TRAIL's tasks, and for a user env what its
    `reset` and `step` return, mapped inside by `EnvInput`."""

    def __init__(self, networks: ActorCritic, low: np.ndarray, high: np.ndarray, inputs: EnvInput | None = None):
        super().__init__()
        self.encoder, self.policy, self.inputs = networks.encoder, networks.policy, inputs
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))

    def forward(self, observation: dict[str, Tensor] | Tensor) -> Tensor:
        mapped = self.inputs(observation) if self.inputs is not None else observation
        action = self.policy(self.encoder(mapped)).clamp(-1.0, 1.0)
        return self.low + (action + 1.0) * 0.5 * (self.high - self.low)


def user_env(env: gym.Env) -> TrailEnv | None:
    """The `TrailEnv` a user's env is wrapped in (None for TRAIL's own tasks)."""
    from trail.tasks.gym_env import TrailEnv

    found: Any = env
    while found is not None:
        if isinstance(found, TrailEnv):
            return found
        found = getattr(found, "env", None)
    return None


def env_bounds(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The action bounds the env itself takes: a user's env behind `TrailEnv`, or TRAIL's [-1, 1]."""
    inner = user_env(env)
    space = env.action_space if inner is None else inner.env.action_space
    return space.low.astype(np.float32), space.high.astype(np.float32)


def env_input(env: gym.Env) -> tuple[gym.Space, EnvInput | None]:
    """The observation space the exported policy takes (the env's own) and the map onto TRAIL's (None: the same)."""
    inner = user_env(env)
    if inner is None:
        return env.observation_space, None
    return inner.env.observation_space, EnvInput(inner.map)


def example_observation(space: gym.Space, batch: int = 2, seed: int = 0) -> dict[str, Tensor] | Tensor:
    """A batch drawn from `space` (a Dict of Boxes, or a Box; finite bounds where the space has none), to trace or
    export with."""
    rng = np.random.default_rng(seed)

    def draw(sub: gym.spaces.Box) -> Tensor:
        if sub.dtype == np.uint8:
            return torch.from_numpy(rng.integers(0, 256, (batch, *sub.shape), dtype=np.uint8))
        if np.all(np.isfinite(sub.low)) and np.all(np.isfinite(sub.high)):
            return torch.from_numpy(rng.uniform(sub.low, sub.high, (batch, *sub.shape)).astype(sub.dtype))
        return torch.from_numpy(rng.standard_normal((batch, *sub.shape)).astype(sub.dtype))

    if isinstance(space, gym.spaces.Dict):
        return {key: draw(sub) for key, sub in space.spaces.items()}
    return draw(space)


def describe(space: gym.Space) -> dict[str, Any]:
    """Shapes (one observation) and dtypes of a Dict space's keys, or of a Box."""
    if isinstance(space, gym.spaces.Dict):
        return {key: {"shape": list(sub.shape), "dtype": str(sub.dtype)} for key, sub in space.spaces.items()}
    return {"shape": list(space.shape), "dtype": str(space.dtype)}


def sidecar(space: gym.Space, low: np.ndarray, high: np.ndarray, **extra: Any) -> dict[str, Any]:
    """What the exported file takes and gives: the env's own observation (a dict's keys, or one array: shapes of
    one observation, dtypes), the action space in the env's units, and `extra` (config digest, checkpoint,
    format, and for a user env the image size and TRAIL's keys it maps onto)."""
    form = "dict" if isinstance(space, gym.spaces.Dict) else "array"
    action = {"shape": list(low.shape), "dtype": "float32", "low": low.tolist(), "high": high.tolist()}
    return {"format": SIDECAR_FORMAT, "input": form, "observations": describe(space), "action": action,
            "batched": True, **extra}  # fmt: skip


def write_export(module: ExportedPolicy, space: gym.Space, out: Path, extra: dict[str, Any]) -> Path:
    """Write `module` to `out` (its suffix picks the format) and the sidecar `<out>.json`; returns the sidecar.
    `space` is what the module takes: the env's own observation space."""
    kind = FORMATS.get(out.suffix)
    if kind is None:
        raise ExportError(f"--out {out}: expected a file ending in .pt (TorchScript) or .onnx (ONNX)")
    module = module.eval()
    example = example_observation(space)
    staging = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    try:
        # torch 2.13 marks torch.jit.trace and the TorchScript-based ONNX exporter deprecated (from inside torch, and
        # the exporter once on its caller's line); the files they write are what the sidecar promises and load as
        # before, so the warnings would only alarm the user. Anyone else's deprecation still shows.
        with torch.no_grad(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.")
            warnings.filterwarnings("ignore", "You are using the legacy TorchScript", DeprecationWarning)
            warnings.filterwarnings("ignore", message="Constant folding - Only steps=1")  # the exporter's own note
            if kind == "torchscript":
                traced = torch.jit.trace(module, (example,), strict=False, check_trace=False)
                traced.save(str(staging))
            else:
                _export_onnx(module, example, staging)
        os.replace(staging, out)
    finally:
        staging.unlink(missing_ok=True)
    low, high = module.low.numpy(), module.high.numpy()
    path = out.with_name(f"{out.name}.json")
    info = sidecar(space, low, high, file=out.name, kind=kind, **extra)
    path.write_text(json.dumps(info, indent=1) + "\n")
    return path


def _export_onnx(module: nn.Module, example: dict[str, Tensor] | Tensor, path: Path) -> None:
    try:
        import onnx  # noqa: F401  (the exporter writes through it)
    except ImportError:
        raise ExportError(
            "ONNX export needs the onnx extra: pip install -c requirements/constraints.txt -e '.[onnx]'"
        ) from None
    if isinstance(example, Tensor):  # a Box env: one input
        torch.onnx.export(
            module, (example,), str(path), input_names=["observation"], output_names=["action"], dynamo=False,
            dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}}, opset_version=17,
        )  # fmt: skip
        return
    keys = list(example)
    # The legacy exporter reads a dict last in `args` as keyword arguments: an empty one after it keeps ours whole.
    torch.onnx.export(
        module, (example, {}), str(path), input_names=keys, output_names=["action"], dynamo=False,
        dynamic_axes={**{key: {0: "batch"} for key in keys}, "action": {0: "batch"}}, opset_version=17,
    )  # fmt: skip
