"""Network shapes and the encoder architecture of supplementary H."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from trail.agent.networks import (
    ActorCritic,
    Discriminator,
    ResidualEncoder,
    instance_norm,
    parameter_count,
    to_float_images,
)
from trail.synthetic import features_spaces, pixel_spaces

CAMERAS = {1: ("pixels_front",), 2: ("pixels_front_left", "pixels_front_right")}


def observation(space, batch=4):
    return {key: torch.as_tensor(sub.sample()[None].repeat(batch, 0)) for key, sub in space.spaces.items()}


def test_encoder_has_eight_3x3_convs_in_three_blocks_of_16_32_32():
    encoder = ResidualEncoder((64, 64), (16, 32, 32))
    convs = [m for m in encoder.modules() if isinstance(m, nn.Conv2d)]
    assert len(convs) == 8
    assert all(conv.kernel_size == (3, 3) for conv in convs)
    assert [conv.out_channels for conv in convs] == [16, 16, 16, 32, 32, 32, 32, 32]
    assert sum(isinstance(m, nn.InstanceNorm2d) for m in encoder.modules()) == 7
    assert encoder(torch.rand(2, 3, 64, 64)).shape == (2, 32 * 8 * 8)


@pytest.mark.parametrize("cameras", [1, 2])
def test_actor_critic_and_discriminator_shapes(cameras, record_property):
    space, action = pixel_spaces(64, CAMERAS[cameras])
    nets = ActorCritic(space, action.shape[0])
    disc = Discriminator(space)
    obs = observation(space)
    actions = nets.act(obs)
    assert actions.shape == (4, 9)
    assert actions.abs().max() <= 1.0
    features = nets.encoder(obs)
    assert features.shape == (4, 32 * 8 * 8 * cameras + 12)
    assert nets.critic(features, actions).shape == (4, 21)
    torch.testing.assert_close(nets.critic.atoms, torch.linspace(-50, 150, 21))
    # The discriminator resizes to 48x48 (-> 32 x 6 x 6 per camera) and sees pixels only.
    assert disc.encoder.output_dim == 32 * 6 * 6 * cameras
    assert disc(obs).shape == (4,)
    counts = {
        "encoder": parameter_count(nets.encoder),
        "policy": parameter_count(nets.policy),
        "critic": parameter_count(nets.critic),
        "discriminator": parameter_count(disc),
    }
    print(f"parameter counts, {cameras} camera(s): {counts}")
    record_property("parameter_counts", counts)
    assert counts["encoder"] == parameter_count(ResidualEncoder((64, 64)))  # cameras share one encoder


def test_discriminator_logit_bound_and_spectral_norm():
    space, _ = pixel_spaces(32)
    bounded = Discriminator(space, image_size=32, logit_bound=2.0)
    with torch.no_grad():
        bounded.head[-1].bias.fill_(100.0)
    assert bounded(observation(space)).abs().max() <= 2.0
    normed = Discriminator(space, image_size=32, spectral_norm=True)
    normed(observation(space))
    linear = normed.head[0]
    assert torch.linalg.matrix_norm(linear.weight, ord=2).item() == pytest.approx(1.0, rel=0.1)


def test_features_mode_needs_no_camera():
    space, _ = features_spaces(dim=8, action_dim=2)
    nets = ActorCritic(space, 2)
    obs = {"features": torch.randn(5, 8)}
    assert nets.encoder.output_dim == 8
    assert nets.act(obs).shape == (5, 2)
    assert Discriminator(space)(obs).shape == (5,)  # D falls back to the features without cameras


def test_discriminator_feature_keys_pick_what_it_sees():
    space = gym.spaces.Dict(
        {key: gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32) for key, dim in (("pos", 3), ("vel", 4))}
    )
    d = Discriminator(space, feature_keys=["pos"])
    assert d.encoder.proprio_keys == ["pos"] and d.encoder.output_dim == 3
    obs = {"pos": torch.zeros(2, 3), "vel": torch.randn(2, 4)}
    # Velocities are not an input, so changing them cannot change the score.
    torch.testing.assert_close(d(obs), d({**obs, "vel": torch.randn(2, 4) * 100}))
    with pytest.raises(ValueError, match="'force' is not in the observation"):
        Discriminator(space, feature_keys=["force"])


def test_an_additive_discriminator_adds_each_keys_effect_whatever_the_others_are():
    space = gym.spaces.Dict(
        {key: gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32) for key, dim in (("offsets", 3), ("colour", 1))}
    )
    torch.manual_seed(0)
    additive, joint = Discriminator(space, additive=True), Discriminator(space)
    assert len(additive.heads) == 2 and not hasattr(additive, "head")
    near, far = torch.zeros(5, 3), torch.randn(5, 3) * 3
    expert, agent = torch.ones(5, 1), torch.zeros(5, 1)

    def effect(d, offsets):  # the colour's effect on the logit at these arm positions
        return d({"offsets": offsets, "colour": expert}) - d({"offsets": offsets, "colour": agent})

    torch.testing.assert_close(effect(additive, near), effect(additive, far))  # the same wherever the arm is
    assert not torch.allclose(effect(joint, near), effect(joint, far))  # one MLP on both can make it depend
    with pytest.raises(ValueError, match="takes no camera"):
        Discriminator(pixel_spaces(16)[0], additive=True)


def test_feature_noise_shifts_the_standardised_features_only():
    space, _ = features_spaces(dim=3, action_dim=1)
    d = Discriminator(space)
    d.encoder.fit_features({"features": torch.tensor([[0.0, 2.0, 4.0], [2.0, 4.0, 8.0]])})
    obs, noise = {"features": torch.tensor([[1.0, 3.0, 6.0]])}, torch.tensor([[0.5, -1.0, 2.0]])
    standard = d.encoder(obs)
    torch.testing.assert_close(d(obs, feature_noise=noise), d.head(standard + noise).squeeze(-1))
    torch.testing.assert_close(d(obs, feature_noise=torch.zeros(1, 3)), d(obs))


def test_standardised_features_are_clipped():
    space, _ = features_spaces(dim=2, action_dim=1)
    nets = ActorCritic(space, 1)
    nets.encoder.fit_features({"features": torch.tensor([[0.0, 1.0], [2.0, 1.0]])})
    torch.testing.assert_close(nets.encoder.feature_std, torch.tensor([1.0, 1e-2]))
    out = nets.encoder({"features": torch.tensor([[3.0, 5.0]])})
    torch.testing.assert_close(out, torch.tensor([[2.0, 10.0]]))  # (5 - 1) / 0.01 clipped to 10


def test_instance_norm_matches_torch_instance_norm_in_value_and_gradient():
    torch.manual_seed(0)
    norm = torch.nn.InstanceNorm2d(6, affine=True)
    with torch.no_grad():
        norm.weight.uniform_(0.5, 1.5)
        norm.bias.uniform_(-0.5, 0.5)
    x = (torch.randn(4, 6, 9, 7) * 3 + 1).requires_grad_(True)
    for fn in (norm, lambda t: instance_norm(norm, t)):
        out = fn(x)
        grads = torch.autograd.grad((out * torch.linspace(-1, 1, out.numel()).view_as(out)).sum(),
                                    [x, norm.weight, norm.bias])  # fmt: skip
        if fn is norm:
            expected, expected_grads = out, grads
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    for grad, want in zip(grads, expected_grads, strict=True):
        torch.testing.assert_close(grad, want, rtol=1e-4, atol=1e-5)
    # each (sample, channel) plane is standardised before the affine map
    plain = instance_norm(torch.nn.InstanceNorm2d(6, affine=True), x.detach())
    torch.testing.assert_close(plain.mean((2, 3)), torch.zeros(4, 6), atol=1e-5, rtol=0)


@pytest.mark.parametrize(("height", "width", "size"), [(64, 64, 48), (32, 40, 24), (20, 20, 32), (45, 64, 16)])
def test_area_resize_equals_torch_area_interpolation(height, width, size):
    frames = torch.randint(0, 256, (3, height, width, 3), dtype=torch.uint8)
    images = to_float_images(frames, size)
    reference = F.interpolate(frames.permute(0, 3, 1, 2).float() / 255.0, size=(size, size), mode="area")
    assert images.shape == (3, 3, size, size)
    torch.testing.assert_close(images, reference, rtol=1e-5, atol=1e-6)
