"""Saliency of the discriminator: |d logit / d pixel|, the pixels D(s) is most sensitive to."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import Tensor

from trail.agent.networks import Discriminator


def discriminator_saliency(discriminator: Discriminator, observation: Mapping[str, Tensor]) -> np.ndarray:
    """Per-pixel saliency [B, S, S] of D's first camera (max |gradient| over colour channels), float32.

    S is D's input side (its cameras are resized before the encoder), so the map is what D saw. The gradient
    of the summed logits is each row's own gradient: D scores rows independently.
    """
    cameras = discriminator.cameras(observation)
    if not cameras:
        raise ValueError("the discriminator sees no camera: saliency needs pixels")
    cameras = {key: image.detach().requires_grad_(True) for key, image in cameras.items()}
    with torch.enable_grad():
        discriminator(observation, cameras).sum().backward(inputs=list(cameras.values()))
    first = cameras[next(iter(cameras))]
    assert first.grad is not None
    return first.grad.abs().amax(1).float().numpy()
