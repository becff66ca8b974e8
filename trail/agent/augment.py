"""Discriminator image augmentations (paper supplementary B), batched with per-example parameters.

Every random draw comes from the caller's ``torch.Generator``, so a seed reproduces a batch exactly,
on CPU or CUDA alike.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from trail.sections import AugmentConfig

_GREY_WEIGHTS = (0.299, 0.587, 0.114)


def _uniform(x: torch.Tensor, low: float, high: float, gen: torch.Generator) -> torch.Tensor:
    """One U(low, high) draw per example of ``x``, shaped [B, 1, 1, 1] to broadcast over an image."""
    u = torch.rand((x.shape[0], 1, 1, 1), generator=gen, device=gen.device, dtype=x.dtype)
    return low + (high - low) * u


def _geometric(x: torch.Tensor, config: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Random integer translation (pad-and-crop with edge replication) and rotation, in one resample."""
    b, _, h, w = x.shape
    theta = torch.zeros(b, 2, 3, device=x.device, dtype=x.dtype)
    if config.rotation_degrees > 0:
        limit = math.radians(config.rotation_degrees)
        angle = _uniform(x, -limit, limit, gen).flatten()
    else:
        angle = torch.zeros(b, device=x.device, dtype=x.dtype)
    cos, sin = torch.cos(angle), torch.sin(angle)
    # Normalized grid units are 2/W in x and 2/H in y, so a rotation in pixel space becomes
    # S R S^-1 with S = diag(2/W, 2/H); that keeps circles circular when H != W.
    theta[:, 0, 0] = cos
    theta[:, 0, 1] = -sin * (h / w)
    theta[:, 1, 0] = sin * (w / h)
    theta[:, 1, 1] = cos
    if config.crop_pad > 0:
        pad = config.crop_pad
        shift = torch.randint(-pad, pad + 1, (b, 2), generator=gen, device=gen.device).to(x.dtype)
        theta[:, 0, 2] = 2 * shift[:, 0] / w
        theta[:, 1, 2] = 2 * shift[:, 1] / h
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)


def _colour(x: torch.Tensor, config: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Per-example brightness shift, contrast about the image mean, and saturation against grey."""
    if config.brightness > 0:
        x = x + _uniform(x, -config.brightness, config.brightness, gen)
    if config.contrast > 0:
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        x = (x - mean) * _uniform(x, 1 - config.contrast, 1 + config.contrast, gen) + mean
    if config.saturation > 0:
        weights = torch.tensor(_GREY_WEIGHTS, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
        grey = (x * weights).sum(dim=1, keepdim=True)
        x = (x - grey) * _uniform(x, 1 - config.saturation, 1 + config.saturation, gen) + grey
    return x


def _dropout_masks(k: int, batch: int, p: float, gen: torch.Generator) -> torch.Tensor:
    """Boolean [B, K] mask of dropped cameras; an example that would lose all keeps one at random."""
    dropped = torch.rand((batch, k), generator=gen, device=gen.device) < p
    keep = torch.randint(0, k, (batch,), generator=gen, device=gen.device)
    rescue = F.one_hot(keep, k).bool() & dropped.all(dim=1, keepdim=True)
    return dropped & ~rescue


def augment_cameras(
    images: dict[str, torch.Tensor], config: AugmentConfig, generator: torch.Generator
) -> dict[str, torch.Tensor]:
    """Augment each camera's [B, C, H, W] batch in [0, 1] with per-example random parameters.

    Returns a new dict (inputs untouched): geometry, colour, noise, clamp, then camera drop-out.
    """
    geometric = config.crop_pad > 0 or config.rotation_degrees > 0
    colour = config.brightness > 0 or config.contrast > 0 or config.saturation > 0
    pixel_ops = geometric or colour or config.noise_std > 0
    names = list(images)
    dropout = len(names) > 1 and config.camera_dropout > 0
    if not config.enabled or not (pixel_ops or dropout):
        return {name: x.clone() for name, x in images.items()}

    out: dict[str, torch.Tensor] = {}
    for name, x in images.items():
        if pixel_ops:
            if geometric:
                x = _geometric(x, config, generator)
            if colour:
                x = _colour(x, config, generator)
            if config.noise_std > 0:
                noise = torch.randn(x.shape, generator=generator, device=generator.device, dtype=x.dtype)
                x = x + config.noise_std * noise
            x = x.clamp(0.0, 1.0)
        out[name] = x  # without pixel ops, dropout below still makes a new tensor

    if dropout:
        batch = images[names[0]].shape[0]
        dropped = _dropout_masks(len(names), batch, config.camera_dropout, generator)
        for i, name in enumerate(names):
            out[name] = torch.where(dropped[:, i].view(-1, 1, 1, 1), torch.zeros_like(out[name]), out[name])
    return out
