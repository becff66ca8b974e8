"""The learner's batch: mixed agent + demonstration transitions and the TRAIL constraining sets."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import torch
from torch import Tensor

Observation = Mapping[str, Tensor]


@dataclasses.dataclass(frozen=True)
class Batch:
    """N-step transitions (s_t, a_t, s_{t+1..t+n}) with everything the learner's losses need.

    Rewards are not stored: the learner computes them from the current discriminator on the
    ``reward_observation`` frames s_{t+1}, ..., s_{t+n} (or from ``env_reward`` for D4PGfD).
    """

    observation: Observation  # s_t, [B, ...]
    action: Tensor  # [B, action_dim]
    next_observation: Observation  # s_{t+n}, the bootstrap state, [B, ...]
    discount: Tensor  # [B] gamma^n * (1 - terminal), applied to the bootstrap distribution
    reward_discount: Tensor  # [B, N] gamma^k for the steps inside the episode, 0 past its end
    env_reward: Tensor  # [B, N] the environment's sparse reward for those steps
    is_demo: Tensor  # [B] bool, True for transitions of the demonstration table
    weight: Tensor  # [B] importance-sampling weights
    # s_{t+1..t+n} as [B, N, ...]; None means N = 1 and the frames are ``next_observation``.
    reward_observation: Observation | None = None
    # Constraining sets for TRAIL: early (or random-policy) frames of expert and agent episodes.
    constraint_expert: Observation | None = None
    constraint_agent: Observation | None = None
    # With replay.discriminator_rows = uniform: agent frames drawn uniformly, for D instead of the agent rows.
    discriminator_agent: Observation | None = None
    # With early-frame constraining sets: demonstration frames past the first K, for D instead of the demo rows.
    discriminator_expert: Observation | None = None

    @property
    def size(self) -> int:
        return self.action.shape[0]

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        """A copy with every tensor moved to ``device`` (a no-op for tensors already there)."""

        def move(value: object) -> object:
            if isinstance(value, Tensor):
                return value.to(device, non_blocking=non_blocking)
            if isinstance(value, Mapping):
                return {key: item.to(device, non_blocking=non_blocking) for key, item in value.items()}
            return value

        return dataclasses.replace(
            self, **{field.name: move(getattr(self, field.name)) for field in dataclasses.fields(self)}
        )


def take(observation: Observation, index: Tensor) -> dict[str, Tensor]:
    """Rows ``index`` (bool mask or integer indices) of every entry of an observation dict."""
    return {key: value[index] for key, value in observation.items()}


def flatten_steps(observation: Observation) -> dict[str, Tensor]:
    """[B, N, ...] entries -> [B * N, ...], so per-step frames go through a network in one call."""
    return {key: value.flatten(0, 1) for key, value in observation.items()}
