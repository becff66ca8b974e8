"""The single-process learner update: discriminator, imitation reward, D4PG critic and policy, targets."""

from __future__ import annotations

import copy
import dataclasses
import logging
import shutil
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from trail.agent import losses
from trail.agent.networks import Discriminator, actor_critic_from_config, discriminator_from_config
from trail.batch import Batch, flatten_steps, take
from trail.config import Config, reward_range, uses_discriminator
from trail.device import autocast, precision_dtype, resolve_device
from trail.learner.discriminator import discriminator_step
from trail.telemetry.media import CONSTRAINT_SETS

ParamsBundle = dict[str, Any]
log = logging.getLogger(__name__)
_OPTIMIZERS = ("critic_optimizer", "policy_optimizer", "discriminator_optimizer")


@dataclasses.dataclass(frozen=True)
class StepResult:
    """What one learner step reports: scalar metrics and new replay priorities (None for BC)."""

    metrics: dict[str, float]
    priorities: np.ndarray | None


@dataclasses.dataclass(frozen=True)
class PendingStep:
    """A step whose work is queued on the device: `Learner.finish` waits for it (the only sync point)."""

    metrics: dict[str, Tensor]
    priorities: Tensor | None


class Learner:
    """Trains policy, distributional critic and (for GAIL/TRAIL) the discriminator from batches.

    ``learner.method`` picks the reward: ``trail`` / ``gail`` the current discriminator's
    R(s') = -log(1 - D(s')), ``d4pgfd`` the environment's sparse reward, ``oracle`` 1 on expert frames and
    0 on agent frames; ``bc`` regresses the policy onto demonstration actions and trains no critic.
    """

    def __init__(self, config: Config, observation_space: gym.spaces.Dict, action_space: gym.spaces.Box) -> None:
        self.config = config
        cfg, dcfg = config.learner, config.discriminator
        self.device = resolve_device(cfg.device)
        self.method = cfg.method
        torch.manual_seed(cfg.seed)
        self.networks = actor_critic_from_config(config, observation_space, action_space).to(self.device)
        self.target = copy.deepcopy(self.networks).requires_grad_(False)
        encoder, policy, critic = self.networks.encoder, self.networks.policy, self.networks.critic
        if self.method == "bc":
            # BC trains the encoder through the policy; there is no critic to share it with.
            self.policy_optimizer = torch.optim.Adam([*encoder.parameters(), *policy.parameters()], cfg.learning_rate)
        else:
            self.critic_optimizer = torch.optim.Adam([*encoder.parameters(), *critic.parameters()], cfg.learning_rate)
            self.policy_optimizer = torch.optim.Adam(policy.parameters(), cfg.learning_rate)
        self.discriminator: Discriminator | None = None
        if uses_discriminator(config):
            self.discriminator = discriminator_from_config(config, observation_space).to(self.device)
            self.discriminator_optimizer = torch.optim.Adam(self.discriminator.parameters(), dcfg.learning_rate)
        self.generator = torch.Generator(self.device).manual_seed(cfg.seed)
        self.reward_range = reward_range(config) if cfg.reward_clip == "support" else None
        self.precision = precision_dtype(cfg.precision, self.device)
        self.compiled = cfg.compile and self._compile()
        self.steps = 0
        self.param_version = 0

    def _compile(self) -> bool:
        """torch.compile every pixel encoder (shapes static: each batch layout compiles once); False when
        inductor cannot build kernels here (no C++ compiler for the CPU) or torch.compile is disabled."""
        if self.device.type == "cpu" and not any(shutil.which(cc) for cc in ("g++", "c++", "clang++")):
            log.warning("learner.compile = true: no C++ compiler (g++, c++, clang++) for inductor; running eager")
            return False
        encoders = [self.networks.encoder, self.target.encoder]
        if self.discriminator is not None:
            encoders.append(self.discriminator.encoder)
        with warnings.catch_warnings():  # importing dynamo warns of torch's own use of torch.jit.script_method
            warnings.filterwarnings("ignore", "`torch.jit.script_method` is deprecated", DeprecationWarning)
            import torch._dynamo.config

            if torch._dynamo.config.disable:  # TORCH_COMPILE_DISABLE=1: torch.compile would be a no-op
                return False
            for encoder in encoders:
                if encoder.pixels is not None:
                    encoder.pixels.compile(dynamic=False)
        return True

    def autocast(self) -> torch.autocast:
        """The context of every network pass: `learner.precision`'s autocast (a no-op for float32)."""
        return autocast(self.device, self.precision)

    def step(self, batch: Batch) -> StepResult:
        """One update on ``batch``: discriminator, reward, critic, policy, and the periodic target copy."""
        return self.finish(self.launch(batch))

    def finish(self, pending: PendingStep) -> StepResult:
        """Wait for a launched step and bring its metrics and priorities to the host."""
        metrics = pending.metrics
        values = torch.stack([value.float() for value in metrics.values()]).tolist()
        scalars = dict(zip(metrics, values, strict=True)) | {"learner_step": float(self.steps)}
        priorities = pending.priorities
        return StepResult(scalars, None if priorities is None else priorities.cpu().numpy())

    def launch(self, batch: Batch) -> PendingStep:
        """Queue one update's work on the device without waiting for it (on the CPU it runs here)."""
        batch = batch.to(self.device, non_blocking=True)
        if self.steps == 0 and self.config.learner.standardize_features:
            self._fit_features(batch)
        metrics: dict[str, Tensor] = {}
        priorities: Tensor | None = None
        if self.discriminator is not None:
            metrics |= self._update_discriminator(batch)
        if self.method == "bc":
            metrics |= self._update_bc(batch)
        else:
            rewards, reward_metrics = self._rewards(batch)
            metrics |= reward_metrics
            with self.autocast():
                features = self.networks.encoder(batch.observation)
            weight = batch.weight
            if not self.config.learner.demos_in_rl:  # demonstrations train D only: drop them from the RL update
                agent = (~batch.is_demo).to(weight.dtype)
                weight = weight * agent / agent.mean().clamp_min(1e-8)
            critic_metrics, priorities = self._update_critic(batch, features, rewards, weight)
            policy_features = features if self.config.learner.demos_in_rl else features[~batch.is_demo]
            metrics |= critic_metrics | self._update_policy(policy_features.detach())
        self.steps += 1
        if self.steps % self.config.learner.target_update_period == 0:
            self.target.load_state_dict(self.networks.state_dict())
        return PendingStep(metrics, priorities)

    def _fit_features(self, batch: Batch) -> None:
        """Fix every encoder's feature standardisation from the first batch (agent and demo rows alike)."""
        encoders = [self.networks.encoder, self.target.encoder]
        if self.discriminator is not None:
            encoders.append(self.discriminator.encoder)
        for encoder in encoders:
            encoder.fit_features(batch.observation)

    def _update_discriminator(self, batch: Batch) -> dict[str, Tensor]:
        assert self.discriminator is not None
        agent = batch.discriminator_agent  # uniform agent rows, when the replay draws them
        if agent is None:
            agent = take(batch.observation, ~batch.is_demo)
        expert = batch.discriminator_expert  # demo rows past the early frames, when those are constraining
        if expert is None:
            expert = take(batch.observation, batch.is_demo)
        sets = [dict(expert), dict(agent)]
        if self.method == "trail":
            if batch.constraint_expert is None or batch.constraint_agent is None:
                raise ValueError("method 'trail' needs a batch with constraint_expert and constraint_agent sets")
            sets += [dict(batch.constraint_expert), dict(batch.constraint_agent)]
        return discriminator_step(
            self.discriminator, self.discriminator_optimizer, self.config.discriminator, sets, self.generator,
            # an extra backward pass through D: only for rows that are written
            constraint_grad_norm=self.reports(self.steps + 1), precision=self.precision,
        )  # fmt: skip

    def reports(self, step: int) -> bool:
        """Whether learner step `step` writes its row to metrics.jsonl: the first, every log period, the last."""
        launch = self.config.launch
        return step == 1 or step % launch.learner_log_period == 0 or step == launch.max_learner_steps

    @torch.no_grad()
    def constraint_media(self, batch: Batch, count: int = 8) -> dict[str, np.ndarray] | None:
        """The first camera's frames of up to `count` rows of each constraining set with their D(s) (for the
        dashboard); None when the batch has no constraining sets or they have no camera."""
        sets = {"expert": batch.constraint_expert, "agent": batch.constraint_agent}
        if self.discriminator is None or any(s is None for s in sets.values()):
            return None
        keys = self.discriminator.encoder.camera_keys
        if not keys:
            return None
        arrays: dict[str, np.ndarray] = {"kind": np.asarray(CONSTRAINT_SETS)}
        for side, observation in sets.items():
            assert observation is not None
            head = {key: value[:count] for key, value in observation.items()}
            arrays[f"{side}_frames"] = head[keys[0]].cpu().numpy()
            arrays[f"{side}_scores"] = torch.sigmoid(self.discriminator(head)).float().cpu().numpy()
        return arrays

    def _rewards(self, batch: Batch) -> tuple[Tensor, dict[str, Tensor]]:
        """The n-step reward sum_k gamma^k r_{t+k} [B] for the method's reward source, and its metrics.

        With `learner.reward_clip: support` every method's per-step reward is clipped into
        [v_min, v_max] * (1 - discount), the range whose discounted sums the critic's support holds."""
        if self.method == "d4pgfd":
            per_step = batch.env_reward
        elif self.method == "oracle":
            per_step = batch.is_demo.float()[:, None].expand_as(batch.reward_discount)
        else:
            assert self.discriminator is not None
            frames = batch.reward_observation
            with torch.no_grad():
                with self.autocast():
                    logits = self.discriminator(batch.next_observation if frames is None else flatten_steps(frames))
                per_step = losses.imitation_reward(logits.float()).view(batch.size, -1)
        inside = batch.reward_discount > 0  # steps within the episode
        metrics = {"reward_step_max": per_step.where(inside, 0.0).max()}
        if self.reward_range is not None:
            low, high = self.reward_range
            metrics["reward_clipped"] = ((per_step < low) | (per_step > high))[inside].float().mean()
            per_step = per_step.clamp(low, high)
        rewards = (batch.reward_discount * per_step).sum(1)
        return rewards, metrics | {"reward_mean": rewards.mean(), "reward_max": rewards.max()}

    def _update_critic(
        self, batch: Batch, features: Tensor, rewards: Tensor, weight: Tensor
    ) -> tuple[dict[str, Tensor], Tensor]:
        critic = self.networks.critic
        with torch.no_grad(), self.autocast():
            next_features = self.target.encoder(batch.next_observation)
            next_action = self.target.policy(next_features)
            next_logits = self.target.critic(next_features, next_action)
        next_probs = next_logits.float().softmax(-1)
        with self.autocast():
            logits = critic(features, batch.action)
        logits = logits.float()  # the categorical projection and cross-entropy in float32
        loss, per_example = losses.d4pg_critic_loss(logits, next_probs, rewards, batch.discount, critic.atoms, weight)
        clipped = losses.clipped_target_share(next_probs, rewards, batch.discount, critic.atoms)
        self.critic_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_optimizer.step()
        q = critic.expected_value(logits.detach())
        return {"critic_loss": loss.detach(), "q_mean": q.mean(), "critic_target_clipped": clipped}, per_example

    def _update_policy(self, features: Tensor) -> dict[str, Tensor]:
        critic = self.networks.critic
        critic.requires_grad_(False)  # the DPG gradient flows through the critic, not into it
        try:
            with self.autocast():
                logits = critic(features, self.networks.policy(features))
            loss, metrics = losses.dpg_policy_loss(logits.float(), critic.atoms)
            self.policy_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.policy_optimizer.step()
        finally:
            critic.requires_grad_(True)
        return metrics

    def _update_bc(self, batch: Batch) -> dict[str, Tensor]:
        demos = take(batch.observation, batch.is_demo)
        with self.autocast():
            actions = self.networks.act(demos)
        loss, metrics = losses.bc_loss(actions.float(), batch.action[batch.is_demo])
        self.policy_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.policy_optimizer.step()
        return metrics

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (tensors and plain data only, for `torch.load(weights_only=True)`)."""

        def optimizer(name: str) -> dict[str, Any] | None:
            return getattr(self, name).state_dict() if hasattr(self, name) else None

        return {
            "method": self.method,
            "steps": self.steps,
            "param_version": self.param_version,
            "networks": self.networks.state_dict(),
            "target": self.target.state_dict(),
            "discriminator": None if self.discriminator is None else self.discriminator.state_dict(),
            "optimizers": {name: optimizer(name) for name in _OPTIMIZERS},
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore `state_dict()` output of a learner built from the same config."""
        if state["method"] != self.method:
            raise ValueError(f"checkpoint was trained with method {state['method']!r}, this learner is {self.method!r}")
        self.networks.load_state_dict(state["networks"])
        self.target.load_state_dict(state["target"])
        if self.discriminator is not None:
            self.discriminator.load_state_dict(state["discriminator"])
        for name, saved in state["optimizers"].items():
            if saved is not None and hasattr(self, name):
                getattr(self, name).load_state_dict(saved)
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.steps, self.param_version = int(state["steps"]), int(state["param_version"])

    def export_params(self) -> ParamsBundle:
        """A new versioned bundle of what actors need: encoder, policy, discriminator (CPU tensors)."""
        self.param_version += 1

        def cpu(module: torch.nn.Module | None) -> dict[str, Tensor] | None:
            if module is None:
                return None
            return {key: value.detach().to("cpu", copy=True) for key, value in module.state_dict().items()}

        return {
            "version": self.param_version,
            "learner_step": self.steps,
            "encoder": cpu(self.networks.encoder),
            "policy": cpu(self.networks.policy),
            "discriminator": cpu(self.discriminator),
        }
