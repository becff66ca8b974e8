"""The paper's networks (supplementary H): residual pixel encoder, policy, distributional critic, D(s).

Observations are flat dicts: camera keys start with ``pixels_`` and hold uint8 [B, H, W, 3] frames,
every other key is float proprioception [B, d]. Multiple cameras share one encoder, applied to each
camera separately (stacked along the batch) with the features concatenated: a camera dropped by
augmentation is then just a zero image, and adding a camera adds no parameters.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Mapping, Sequence

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from trail.config import Config
from trail.observations import CAMERA_PREFIX, area_bins, camera_keys, proprio_keys  # noqa: F401  (re-exported)


def mlp(in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> nn.Sequential:
    """ReLU MLP with the given hidden widths and a linear output layer."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


def layer_norm_mlp(in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> nn.Sequential:
    """D4PG's head torso (Acme's LayerNormMLP): Linear -> LayerNorm -> tanh, then ELU layers, linear out."""
    layers: list[nn.Module] = []
    for i, width in enumerate(hidden_sizes):
        layers += [nn.Linear(in_dim, width), *((nn.LayerNorm(width), nn.Tanh()) if i == 0 else (nn.ELU(),))]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


def instance_norm(norm: nn.InstanceNorm2d, x: Tensor) -> Tensor:
    """``norm(x)`` computed as a group norm with one channel per group: the same statistics and affine map,
    ~6x faster on the CPU than instance_norm's batch-norm route (which repeats the parameters per sample)."""
    return F.group_norm(x, norm.num_features, norm.weight, norm.bias, norm.eps)


class _ResidualBlock(nn.Module):
    """Two pre-activation 3x3 convs, the first with stride 2; parameter-free shortcut (pool + zero pad)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.norm1 = nn.InstanceNorm2d(in_channels, affine=True)
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=2, padding=1)
        self.norm2 = nn.InstanceNorm2d(out_channels, affine=True)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1)
        self.extra_channels = out_channels - in_channels

    def forward(self, x: Tensor) -> Tensor:
        h = self.conv1(F.elu(instance_norm(self.norm1, x)))
        h = self.conv2(F.elu(instance_norm(self.norm2, h)))
        shortcut = F.avg_pool2d(x, 2, ceil_mode=True)
        if self.extra_channels > 0:
            shortcut = F.pad(shortcut, (0, 0, 0, 0, 0, self.extra_channels))
        return shortcut + h


class ResidualEncoder(nn.Module):
    """Eight 3x3 conv layers: a stem, three 2-conv residual blocks (e.g. 16, 32, 32 channels), a head.

    Instance normalisation and ELU sit between layers; each block halves the resolution, so a 64x64
    image becomes a 32x8x8 map, flattened.
    """

    def __init__(self, image_size: tuple[int, int], channels: Sequence[int] = (16, 32, 32)) -> None:
        super().__init__()
        if any(later < earlier for earlier, later in itertools.pairwise(channels)):
            raise ValueError(f"encoder channels {list(channels)}: expected non-decreasing widths")
        self.stem = nn.Conv2d(3, channels[0], 3, padding=1)
        widths = [channels[0], *channels]
        self.blocks = nn.Sequential(*(_ResidualBlock(a, b) for a, b in itertools.pairwise(widths)))
        self.head_norm = nn.InstanceNorm2d(channels[-1], affine=True)
        self.head = nn.Conv2d(channels[-1], channels[-1], 3, padding=1)
        height, width = image_size
        for _ in channels:
            height, width = math.ceil(height / 2), math.ceil(width / 2)
        self.output_dim = channels[-1] * height * width

    def forward(self, images: Tensor) -> Tensor:
        h = self.blocks(self.stem(images))
        h = F.elu(self.head(F.elu(instance_norm(self.head_norm, h))))
        return h.flatten(1)


def to_float_images(frames: Tensor, size: int | None = None) -> Tensor:
    """uint8 [B, H, W, 3] frames -> float [B, 3, H, W] in [0, 1], optionally area-resized to size x size."""
    images = frames.permute(0, 3, 1, 2).float().div_(255.0)
    if size is not None and images.shape[-2:] != (size, size):
        height, width = images.shape[-2:]
        rows, columns = area_weights(height, size, images), area_weights(width, size, images)
        images = rows @ images @ columns.T
    return images


def area_weights(length: int, size: int, like: Tensor) -> Tensor:
    """[size, length] averaging matrix of area interpolation (adaptive average pooling) along one axis.

    Area resizing is separable, so ``rows @ image @ columns.T`` is F.interpolate(mode="area"): two small
    matmuls instead of adaptive_avg_pool2d, which took ~5% of a learner step on the CPU.
    """
    return _area_weights(length, size, like.dtype, like.device)


@functools.cache  # per device too: no host-to-device copy on every resize of a CUDA batch
def _area_weights(length: int, size: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    members, counts = area_bins(length, size)
    return torch.from_numpy(members.astype(np.float64) / counts[:, None]).to(device, dtype)


# Standardised features: a dimension that does not vary in the fitting batch (a touch sensor before any
# contact) is scaled by 1/FEATURE_STD_FLOOR, and every value is clipped to +-FEATURE_CLIP, so a reading
# far outside what the batch showed cannot swamp the heads.
FEATURE_STD_FLOOR = 1e-2
FEATURE_CLIP = 10.0


class ObservationEncoder(nn.Module):
    """Encodes an observation dict to one feature vector: shared pixel encoder per camera + proprio."""

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        channels: Sequence[int] = (16, 32, 32),
        image_size: int | None = None,
        use_proprio: bool = True,
        feature_keys: Sequence[str] | None = None,
        cameras: Sequence[str] | None = None,
    ) -> None:
        super().__init__()
        found = camera_keys(observation_space)
        missing = [key for key in cameras or () if key not in found]
        if missing:
            raise ValueError(f"camera key {missing[0]!r} is not in the observation; expected one of {found}")
        self.camera_keys = found if cameras is None else [key for key in found if key in cameras]
        available = proprio_keys(observation_space)
        unknown = [key for key in feature_keys or () if key not in available]
        if unknown:
            raise ValueError(f"feature key {unknown[0]!r} is not in the observation; expected one of {available}")
        self.proprio_keys = [key for key in available if not feature_keys or key in feature_keys] if use_proprio else []
        self.image_size = image_size
        self.pixels: ResidualEncoder | None = None
        self.feature_dim = sum(math.prod(observation_space[key].shape) for key in self.proprio_keys)
        self.output_dim = self.feature_dim
        # Per-dimension standardisation of the features, fixed from the first batch (fit_features):
        # raw proprioception mixes ~40 N force readings with centimetre positions.
        self.register_buffer("feature_mean", torch.zeros(self.feature_dim))
        self.register_buffer("feature_std", torch.ones(self.feature_dim))
        if self.camera_keys:
            height, width = observation_space[self.camera_keys[0]].shape[:2]
            if image_size is not None:
                height = width = image_size
            self.pixels = ResidualEncoder((height, width), channels)
            self.output_dim += self.pixels.output_dim * len(self.camera_keys)
        if self.output_dim == 0:
            raise ValueError("observation space has no cameras and no proprioception to encode")

    def cameras(self, observation: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """The observation's camera frames as float [B, 3, S, S] images, ready for augmentation."""
        return {key: to_float_images(observation[key], self.image_size) for key in self.camera_keys}

    def raw_features(self, observation: Mapping[str, Tensor]) -> Tensor | None:
        """The non-camera keys concatenated [B, feature_dim], before standardisation (None without any)."""
        if not self.proprio_keys:
            return None
        return torch.cat([observation[key].flatten(1).float() for key in self.proprio_keys], dim=1)

    @torch.no_grad()
    def fit_features(self, observation: Mapping[str, Tensor]) -> None:
        """Fix the standardisation from a batch: its per-dimension mean, and std floored at FEATURE_STD_FLOOR."""
        features = self.raw_features(observation)
        if features is None:
            return
        self.feature_mean.copy_(features.mean(0))
        self.feature_std.copy_(features.std(0, correction=0).clamp_min(FEATURE_STD_FLOOR))

    def forward(self, observation: Mapping[str, Tensor], cameras: Mapping[str, Tensor] | None = None) -> Tensor:
        """Features of ``observation``; ``cameras`` (from :meth:`cameras`, maybe augmented) replace its frames."""
        parts: list[Tensor] = []
        if self.pixels is not None:
            images = cameras if cameras is not None else self.cameras(observation)
            stacked = torch.cat([images[key] for key in self.camera_keys])
            features = self.pixels(stacked).chunk(len(self.camera_keys))
            parts.extend(features)
        features = self.raw_features(observation)
        if features is not None:
            standard = (features - self.feature_mean) / self.feature_std
            parts.append(standard.clamp(-FEATURE_CLIP, FEATURE_CLIP))
        return torch.cat(parts, dim=1) if len(parts) > 1 else parts[0]


class Policy(nn.Module):
    """Deterministic policy head: MLP (300, 200) on encoder features, tanh-bounded actions in [-1, 1]."""

    def __init__(self, feature_dim: int, action_dim: int, hidden_sizes: Sequence[int] = (300, 200)) -> None:
        super().__init__()
        self.net = layer_norm_mlp(feature_dim, hidden_sizes, action_dim)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.uniform_(last.weight, -1e-4, 1e-4)  # near-zero first actions, as in D4PG
        nn.init.zeros_(last.bias)

    def forward(self, features: Tensor) -> Tensor:
        return torch.tanh(self.net(features))


class DistributionalCritic(nn.Module):
    """Critic head: MLP (400, 300) on [features, action] -> logits over fixed atoms (D4PG)."""

    def __init__(
        self,
        feature_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int] = (400, 300),
        v_min: float = -50.0,
        v_max: float = 150.0,
        num_atoms: int = 21,
    ) -> None:
        super().__init__()
        self.net = layer_norm_mlp(feature_dim + action_dim, hidden_sizes, num_atoms)
        self.register_buffer("atoms", torch.linspace(v_min, v_max, num_atoms))

    def forward(self, features: Tensor, action: Tensor) -> Tensor:
        return self.net(torch.cat([features, action], dim=1))

    def expected_value(self, logits: Tensor) -> Tensor:
        """Q = E[Z] under the categorical distribution given by ``logits``."""
        return (logits.softmax(-1) * self.atoms).sum(-1)


class ActorCritic(nn.Module):
    """Policy and critic over one shared observation encoder (trained by the critic loss)."""

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        action_dim: int,
        channels: Sequence[int] = (16, 32, 32),
        policy_hidden_sizes: Sequence[int] = (300, 200),
        critic_hidden_sizes: Sequence[int] = (400, 300),
        v_min: float = -50.0,
        v_max: float = 150.0,
        num_atoms: int = 21,
        feature_keys: Sequence[str] | None = None,
        camera_keys: Sequence[str] | None = None,
    ) -> None:
        super().__init__()
        self.encoder = ObservationEncoder(observation_space, channels, feature_keys=feature_keys, cameras=camera_keys)
        dim = self.encoder.output_dim
        self.policy = Policy(dim, action_dim, policy_hidden_sizes)
        self.critic = DistributionalCritic(dim, action_dim, critic_hidden_sizes, v_min, v_max, num_atoms)

    def act(self, observation: Mapping[str, Tensor]) -> Tensor:
        """The deterministic action for a batch of observations."""
        return self.policy(self.encoder(observation))


class Discriminator(nn.Module):
    """D(s): the pixel encoder on (48x48) frames + MLP (32, 32) -> one logit; D = sigmoid(logit)."""

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        channels: Sequence[int] = (16, 32, 32),
        hidden_sizes: Sequence[int] = (32, 32),
        image_size: int | None = 48,
        use_proprio: bool = False,
        logit_bound: float | None = None,
        spectral_norm: bool = False,
        feature_keys: Sequence[str] | None = None,
        additive: bool = False,
    ) -> None:
        super().__init__()
        has_cameras = bool(camera_keys(observation_space))
        # Without cameras (features mode) the discriminator has to see the features.
        self.encoder = ObservationEncoder(
            observation_space, channels, image_size, use_proprio or not has_cameras, feature_keys
        )
        self.key_dims: list[int] = []  # additive: each feature key's width in the encoder's output
        if additive:
            if self.encoder.camera_keys:
                raise ValueError("an additive discriminator sums one MLP per feature key: it takes no camera")
            self.key_dims = [math.prod(observation_space[key].shape) for key in self.encoder.proprio_keys]
            self.heads = nn.ModuleList(mlp(dim, hidden_sizes, 1) for dim in self.key_dims)
        else:
            self.head = mlp(self.encoder.output_dim, hidden_sizes, 1)
        self.logit_bound = logit_bound
        if spectral_norm:
            for module in self.modules():
                if isinstance(module, nn.Conv2d | nn.Linear):
                    nn.utils.parametrizations.spectral_norm(module)

    def cameras(self, observation: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Preprocessed (resized, float) camera images, the input that augmentation works on."""
        return self.encoder.cameras(observation)

    def forward(self, observation: Mapping[str, Tensor], cameras: Mapping[str, Tensor] | None = None,
                feature_noise: Tensor | None = None) -> Tensor:  # fmt: skip
        """Logits [B]; with ``logit_bound`` b they are softly bounded as b * tanh(logit / b). ``feature_noise``
        [B, feature_dim] is added to the standardised features (D's training-time augmentation of them)."""
        encoded = self.encoder(observation, cameras)
        if feature_noise is not None:
            encoded = encoded + F.pad(feature_noise, (encoded.shape[1] - feature_noise.shape[1], 0))
        if self.key_dims:
            parts = encoded.split(self.key_dims, dim=1)
            logits = torch.stack([head(part) for head, part in zip(self.heads, parts, strict=True)]).sum(0).squeeze(-1)
        else:
            logits = self.head(encoded).squeeze(-1)
        if self.logit_bound is not None:
            logits = self.logit_bound * torch.tanh(logits / self.logit_bound)
        return logits


def actor_critic_from_config(
    config: Config, observation_space: gym.spaces.Dict, action_space: gym.spaces.Box
) -> ActorCritic:
    """The learner's (and actors') policy and critic as `config.learner` sizes them."""
    cfg = config.learner
    return ActorCritic(
        observation_space, int(math.prod(action_space.shape)), cfg.encoder_channels, cfg.policy_hidden_sizes,
        cfg.critic_hidden_sizes, cfg.v_min, cfg.v_max, cfg.num_atoms, cfg.feature_keys, cfg.camera_keys,
    )  # fmt: skip


def discriminator_from_config(config: Config, observation_space: gym.spaces.Dict) -> Discriminator:
    """D(s) as `config.discriminator` sizes it."""
    d = config.discriminator
    return Discriminator(
        observation_space, d.encoder_channels, d.hidden_sizes, d.input_size, d.use_proprio, d.logit_bound,
        d.spectral_norm, d.feature_keys, d.additive,
    )  # fmt: skip


def parameter_count(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
