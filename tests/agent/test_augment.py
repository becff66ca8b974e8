"""Tests for trail.agent.augment: each op alone, its invariants, determinism, and camera drop-out."""

from __future__ import annotations

import math
from typing import Any

import pytest
import torch

from trail.agent.augment import augment_cameras
from trail.sections import AugmentConfig

_OFF: dict[str, Any] = dict(
    brightness=0.0,
    contrast=0.0,
    saturation=0.0,
    crop_pad=0,
    rotation_degrees=0.0,
    noise_std=0.0,
    camera_dropout=0.0,
)


def only(**strengths: Any) -> AugmentConfig:
    """A config with every op off except the ones given."""
    return AugmentConfig(**{**_OFF, **strengths})


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def rand_images(
    names: tuple[str, ...] = ("front", "side"),
    b: int = 8,
    h: int = 16,
    w: int = 20,
    low: float = 0.0,
    high: float = 1.0,
) -> dict[str, torch.Tensor]:
    g = gen(1234)
    return {n: low + (high - low) * torch.rand(b, 3, h, w, generator=g) for n in names}


def test_disabled_is_identity() -> None:
    images = rand_images()
    before = {k: v.clone() for k, v in images.items()}
    out = augment_cameras(images, AugmentConfig(enabled=False), gen())
    assert out is not images and out.keys() == images.keys()
    for k in images:
        assert torch.equal(out[k], before[k])
        assert torch.equal(images[k], before[k])


def test_all_strengths_zero_is_identity() -> None:
    images = rand_images()
    before = {k: v.clone() for k, v in images.items()}
    out = augment_cameras(images, only(), gen())
    for k in images:
        assert torch.equal(out[k], before[k])
        assert torch.equal(images[k], before[k])
        # New tensors, so a caller writing into the output cannot corrupt its source (e.g. replay).
        assert out[k].data_ptr() != images[k].data_ptr()


@pytest.mark.parametrize(
    "config",
    [
        AugmentConfig(),
        AugmentConfig(camera_dropout=1.0),
        only(camera_dropout=1.0),
        only(brightness=0.3),
        only(crop_pad=2),
        only(noise_std=0.1),
    ],
)
def test_inputs_not_modified_in_place(config: AugmentConfig) -> None:
    images = rand_images()
    before = {k: v.clone() for k, v in images.items()}
    out = augment_cameras(images, config, gen())
    for k in images:
        assert torch.equal(images[k], before[k])
        assert out[k].data_ptr() != images[k].data_ptr()


def test_seeded_shapes_dtype_and_range() -> None:
    images = rand_images(b=16, h=12, w=18)
    config = AugmentConfig(brightness=0.5, contrast=0.5, saturation=0.5, noise_std=0.1)
    first = augment_cameras(images, config, gen(7))
    again = augment_cameras(images, config, gen(7))
    other = augment_cameras(images, config, gen(8))
    for k, x in images.items():
        assert first[k].shape == x.shape and first[k].dtype == x.dtype and first[k].device == x.device
        assert torch.equal(first[k], again[k])
        assert not torch.equal(first[k], other[k])
        assert first[k].min() >= 0.0 and first[k].max() <= 1.0
        assert not torch.equal(first[k], x)


def test_brightness_is_a_bounded_per_image_shift() -> None:
    b = 0.3
    x = rand_images(("cam",), b=64, low=0.4, high=0.6)["cam"]
    diff = augment_cameras({"cam": x}, only(brightness=b), gen())["cam"] - x
    flat = diff.flatten(1)
    assert torch.allclose(flat.amax(1), flat.amin(1), atol=1e-6)
    shift = flat.mean(1)
    assert shift.abs().max() <= b + 1e-6
    assert shift.abs().max() > 0.8 * b
    assert shift.unique().numel() > 32
    assert shift.std() > b / 4


def test_contrast_keeps_mean_and_scales_std() -> None:
    c = 0.5
    x = rand_images(("cam",), b=64, low=0.4, high=0.6)["cam"]
    # Channels with different means: contrast is about the mean over C, H, W, not per channel.
    x = x + torch.tensor([-0.1, 0.0, 0.1]).view(1, 3, 1, 1)
    y = augment_cameras({"cam": x}, only(contrast=c), gen())["cam"]
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    assert torch.allclose(y.mean(dim=(1, 2, 3), keepdim=True), mean, atol=1e-5)
    ratio = y.std(dim=(1, 2, 3)) / x.std(dim=(1, 2, 3))
    assert torch.allclose(y - mean, ratio.view(-1, 1, 1, 1) * (x - mean), atol=1e-5)
    assert ratio.min() >= 1 - c - 1e-4 and ratio.max() <= 1 + c + 1e-4
    assert (ratio - 1).abs().max() > 0.8 * c
    assert ratio.std() > c / 4


def grey_of(x: torch.Tensor) -> torch.Tensor:
    return 0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3]


def test_saturation_keeps_grey_and_scales_colour_spread() -> None:
    s = 0.5
    grey = rand_images(("cam",), b=16)["cam"][:, :1].expand(-1, 3, -1, -1).contiguous()
    assert torch.allclose(augment_cameras({"cam": grey}, only(saturation=s), gen())["cam"], grey, atol=1e-6)

    x = rand_images(("cam",), b=64, low=0.4, high=0.6)["cam"]
    y = augment_cameras({"cam": x}, only(saturation=s), gen())["cam"]
    spread_in, spread_out = x - grey_of(x), y - grey_of(x)
    factor = (spread_out * spread_in).sum(dim=(1, 2, 3)) / (spread_in**2).sum(dim=(1, 2, 3))
    # The whole colour spread of an image is scaled by one factor in [1 - s, 1 + s].
    assert torch.allclose(spread_out, factor.view(-1, 1, 1, 1) * spread_in, atol=1e-5)
    assert factor.min() >= 1 - s - 1e-4 and factor.max() <= 1 + s + 1e-4
    assert (factor - 1).abs().max() > 0.8 * s
    assert factor.std() > s / 4


def argmax_yx(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    w = x.shape[-1]
    idx = x.sum(dim=1).flatten(1).argmax(dim=1)
    return idx // w, idx % w


def test_crop_translates_by_at_most_pad() -> None:
    pad, h, w = 3, 17, 23
    x = torch.zeros(128, 3, h, w)
    x[:, :, h // 2, w // 2] = 1.0
    y = augment_cameras({"cam": x}, only(crop_pad=pad), gen())["cam"]
    rows, cols = argmax_yx(y)
    dy, dx = rows - h // 2, cols - w // 2
    assert dy.abs().max() == pad and dx.abs().max() == pad
    assert dy.unique().numel() == 2 * pad + 1 and dx.unique().numel() == 2 * pad + 1
    # A whole-pixel translation carries the bright pixel over intact.
    assert torch.allclose(y.amax(dim=(1, 2, 3)), torch.ones(128), atol=1e-4)
    assert torch.allclose(y.sum(dim=(1, 2, 3)), torch.full((128,), 3.0), atol=1e-3)

    const = torch.full((16, 3, h, w), 0.37)
    assert torch.allclose(augment_cameras({"cam": const}, only(crop_pad=pad), gen())["cam"], const, atol=1e-6)


def blob(b: int, h: int, w: int, cy: float, cx: float, sigma: float = 1.5) -> torch.Tensor:
    ys = torch.arange(h, dtype=torch.float32).view(h, 1)
    xs = torch.arange(w, dtype=torch.float32).view(1, w)
    img = torch.exp(-((ys - cy) ** 2 + (xs - cx) ** 2) / (2 * sigma**2))
    return img.expand(b, 3, h, w).contiguous()


def centroid(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    m = x.sum(dim=1)
    h, w = m.shape[-2:]
    ys = torch.arange(h, dtype=x.dtype).view(1, h, 1)
    xs = torch.arange(w, dtype=x.dtype).view(1, 1, w)
    total = m.sum(dim=(1, 2))
    return (m * ys).sum(dim=(1, 2)) / total, (m * xs).sum(dim=(1, 2)) / total


def test_rotation_keeps_constant_and_centre() -> None:
    config = only(rotation_degrees=45.0)
    const = torch.full((16, 3, 20, 30), 0.6)
    assert torch.allclose(augment_cameras({"cam": const}, config, gen())["cam"], const, atol=1e-6)

    h = w = 33
    sym = blob(32, h, w, h // 2, w // 2, sigma=4.0)
    y = augment_cameras({"cam": sym}, config, gen())["cam"]
    assert torch.allclose(y[:, :, h // 2, w // 2], sym[:, :, h // 2, w // 2], atol=1e-5)
    assert not torch.allclose(y, sym, atol=1e-4)


@pytest.mark.parametrize(("h", "w"), [(41, 41), (41, 61)])
def test_rotation_keeps_distance_from_centre(h: int, w: int) -> None:
    radius = 14.0
    cy, cx = (h - 1) / 2, (w - 1) / 2
    x = blob(128, h, w, cy, cx + radius)
    y = augment_cameras({"cam": x}, only(rotation_degrees=90.0), gen())["cam"]
    ry, rx = centroid(y)
    distance = torch.hypot(ry - cy, rx - cx)
    assert (distance - radius).abs().max() < 1.0
    angle = torch.atan2(ry - cy, rx - cx)
    assert angle.abs().max() <= math.pi / 2 + 0.1
    assert angle.abs().max() > 0.8 * math.pi / 2
    assert angle.std() > 0.3


def test_noise_has_the_configured_std() -> None:
    std = 0.05
    x = torch.full((32, 3, 32, 32), 0.5)
    residual = augment_cameras({"cam": x}, only(noise_std=std), gen())["cam"] - x
    assert abs(residual.std().item() - std) < 0.1 * std
    assert abs(residual.mean().item()) < 0.002


def test_full_dropout_keeps_exactly_one_camera() -> None:
    names = ("a", "b", "c")
    images = rand_images(names, b=300, h=4, w=4, low=0.1, high=0.9)
    out = augment_cameras(images, only(camera_dropout=1.0), gen())
    alive = torch.stack([out[n].flatten(1).abs().amax(1) > 0 for n in names], dim=1)
    assert torch.equal(alive.sum(1), torch.ones(300, dtype=torch.long))
    survivor = alive.int().argmax(1)
    assert survivor.bincount(minlength=3).min() > 50
    for i, n in enumerate(names):
        kept = survivor == i
        assert torch.equal(out[n][kept], images[n][kept])
        assert torch.equal(out[n][~kept], torch.zeros_like(out[n][~kept]))


def test_partial_dropout_rate_accounts_for_keep_one() -> None:
    p, names, b = 0.5, ("a", "b", "c"), 20000
    images = rand_images(names, b=b, h=2, w=2, low=0.1, high=0.9)
    out = augment_cameras(images, only(camera_dropout=p), gen())
    dropped = torch.stack([out[n].flatten(1).amax(1) == 0 for n in names], dim=1)
    k = len(names)
    expected = p - p**k / k
    rate = dropped.float().mean(0)
    assert (rate - expected).abs().max() < 0.015
    assert not dropped.all(1).any()


def test_single_camera_is_never_dropped() -> None:
    images = rand_images(("only",), b=32)
    out = augment_cameras(images, only(camera_dropout=1.0), gen())
    assert torch.equal(out["only"], images["only"])


def test_defaults_run_on_a_full_batch() -> None:
    images = rand_images(("front", "wrist"), b=256, h=64, w=64)
    out = augment_cameras(images, AugmentConfig(), gen())
    for k, x in images.items():
        assert out[k].shape == (256, 3, 64, 64) and out[k].dtype == x.dtype
        assert out[k].min() >= 0.0 and out[k].max() <= 1.0
        assert not torch.equal(out[k], x)


def test_dropped_camera_is_exactly_zero_after_every_other_op() -> None:
    images = rand_images(("front", "wrist"), b=64)
    out = augment_cameras(images, AugmentConfig(camera_dropout=1.0), gen())
    zero = torch.stack([out[n].flatten(1).amax(1) == 0 for n in images], dim=1)
    assert torch.equal(zero.sum(1), torch.ones(64, dtype=torch.long))
