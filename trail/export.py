"""A trained policy out of the framework: encoder and policy as one module, observation dict -> action.

`ExportedPolicy` is what an actor runs (`ActorCritic.act`, actions in [-1, 1]) followed by the affine map onto
the env's own action bounds (the one `TrailEnv` applies; the identity on TRAIL's tasks). `write_export` saves it
as TorchScript (`.pt`, torch.jit.trace) or ONNX (`.onnx`, with the `onnx` extra) and writes the sidecar JSON
(`<file>.json`): observation keys, shapes and dtypes, the action space, the config digest and the checkpoint.
Neither file needs trail to load: TorchScript's and onnxruntime's own loaders run them.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from trail.networks import ActorCritic

FORMATS = {".pt": "torchscript", ".onnx": "onnx"}
SIDECAR_FORMAT = 1


class ExportError(ValueError):
    """An export that cannot be made; the message is one line."""


class ExportedPolicy(nn.Module):
    """Observation dict (batched: uint8 [B, H, W, 3] cameras, float32 [B, D] features) -> action [B, A] in the
    env's units."""

    def __init__(self, networks: ActorCritic, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.encoder, self.policy = networks.encoder, networks.policy
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))

    def forward(self, observation: dict[str, Tensor]) -> Tensor:
        action = self.policy(self.encoder(observation)).clamp(-1.0, 1.0)
        return self.low + (action + 1.0) * 0.5 * (self.high - self.low)


def env_bounds(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The action bounds the env itself takes: a user's env behind `TrailEnv`, or TRAIL's [-1, 1]."""
    from trail.tasks.gym_env import TrailEnv

    found: Any = env
    while found is not None:
        if isinstance(found, TrailEnv):
            return found.env.action_space.low.astype(np.float32), found.env.action_space.high.astype(np.float32)
        found = getattr(found, "env", None)
    return env.action_space.low.astype(np.float32), env.action_space.high.astype(np.float32)


def example_observation(space: gym.spaces.Dict, batch: int = 2, seed: int = 0) -> dict[str, Tensor]:
    """A batch drawn from `space` (finite bounds where the space has none), to trace or export with."""
    rng = np.random.default_rng(seed)
    example = {}
    for key, sub in space.spaces.items():
        if sub.dtype == np.uint8:
            value = rng.integers(0, 256, (batch, *sub.shape), dtype=np.uint8)
        else:
            value = rng.standard_normal((batch, *sub.shape)).astype(sub.dtype)
        example[key] = torch.from_numpy(value)
    return example


def sidecar(space: gym.spaces.Dict, low: np.ndarray, high: np.ndarray, **extra: Any) -> dict[str, Any]:
    """What the exported file takes and gives: observation keys, shapes (one observation) and dtypes, the action
    space in the env's units, and `extra` (config digest, checkpoint, format)."""
    observations = {key: {"shape": list(sub.shape), "dtype": str(sub.dtype)} for key, sub in space.spaces.items()}
    action = {"shape": list(low.shape), "dtype": "float32", "low": low.tolist(), "high": high.tolist()}
    return {"format": SIDECAR_FORMAT, "observations": observations, "action": action, "batched": True, **extra}


def write_export(module: ExportedPolicy, space: gym.spaces.Dict, out: Path, extra: dict[str, Any]) -> Path:
    """Write `module` to `out` (its suffix picks the format) and the sidecar `<out>.json`; returns the sidecar."""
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


def _export_onnx(module: nn.Module, example: dict[str, Tensor], path: Path) -> None:
    try:
        import onnx  # noqa: F401  (the exporter writes through it)
    except ImportError:
        raise ExportError(
            "ONNX export needs the onnx extra: pip install -c requirements/constraints.txt -e '.[onnx]'"
        ) from None
    keys = list(example)
    # The legacy exporter reads a dict last in `args` as keyword arguments: an empty one after it keeps ours whole.
    torch.onnx.export(
        module, (example, {}), str(path), input_names=keys, output_names=["action"], dynamo=False,
        dynamic_axes={**{key: {0: "batch"} for key in keys}, "action": {0: "batch"}}, opset_version=17,
    )  # fmt: skip
