"""One update of the discriminator D on its sets: GAIL's loss, or TRAIL's with the constraining sets.

A function of D, its optimiser and the sets, so the learner and the mechanism benchmark
(benchmarks/discriminator_mechanism.py) train D by the same code.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import torch
from torch import Tensor

from trail.agent import losses
from trail.agent.augment import augment_cameras
from trail.agent.networks import Discriminator
from trail.device import autocast
from trail.sections import DiscriminatorConfig

Observation = Mapping[str, Tensor]


def discriminator_step(
    discriminator: Discriminator,
    optimizer: torch.optim.Optimizer,
    config: DiscriminatorConfig,
    sets: Sequence[Observation],
    generator: torch.Generator,
    *,
    constraint_grad_norm: bool = False,
    precision: torch.dtype | None = None,
) -> dict[str, Tensor]:
    """One optimiser step on ``[expert, agent]`` (GAIL) or ``[expert, agent, constraint expert, constraint
    agent]`` (TRAIL); returns the loss's metrics. ``constraint_grad_norm`` adds the norm of the constraint
    term's own gradient on D's parameters (one extra backward pass). ``precision``: D's forward pass under
    that autocast dtype (not with a gradient penalty, whose double backward stays float32)."""
    if len(sets) not in (2, 4):
        raise ValueError(f"{len(sets)} sets: expected 2 (expert, agent) or 4 (and both constraining sets)")
    # One forward pass over all sets: D normalises per example, so rows do not interact.
    sizes = [next(iter(observation.values())).shape[0] for observation in sets]
    joined = {key: torch.cat([observation[key] for observation in sets]) for key in sets[0]}
    cameras = discriminator.cameras(joined)
    if config.augment.enabled and cameras:
        cameras = augment_cameras(cameras, config.augment, generator)
    penalised = _penalty_inputs(discriminator, joined, cameras) if config.gradient_penalty > 0 else []
    dtype = None if penalised else precision
    device = next(discriminator.parameters()).device
    noise = None
    if config.feature_noise > 0 and discriminator.encoder.feature_dim:  # the features' augmentation
        shape = (sum(sizes), discriminator.encoder.feature_dim)
        noise = config.feature_noise * torch.randn(shape, generator=generator, device=generator.device).to(device)
    with autocast(device, dtype):
        logits = discriminator(joined, cameras, noise)
    logits = logits.float().split(sizes)
    if len(sets) == 4:
        loss, metrics = losses.trail_discriminator_loss(
            *logits, constraint_loss=config.constraint_loss, constraint_rule=config.constraint_rule,
            reduction=config.set_reduction,
        )  # fmt: skip
        if constraint_grad_norm:
            weights = losses.set_weights(sizes, config.set_reduction)[2:]
            term = losses.trail_constraint_term(
                *logits[2:], config.constraint_loss, config.constraint_rule, (weights[0], weights[1])
            )
            metrics["constraint_grad_norm"] = gradient_norm(term, discriminator.parameters())
    else:
        loss, metrics = losses.gail_discriminator_loss(*logits)
    if config.logit_penalty > 0:
        penalty = losses.logit_penalty(list(logits), main_rows=sizes[0] + sizes[1])
        loss = loss + config.logit_penalty * penalty
        metrics["logit_penalty"] = penalty.detach()
    if penalised:
        # Rows are independent, so the gradient of the expert logits' sum is per-row expert gradients.
        penalty = losses.gradient_penalty(logits[0], penalised) * (sum(sizes) / sizes[0])
        loss = loss + config.gradient_penalty * penalty
        metrics["gradient_penalty"] = penalty.detach()
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    metrics["logit_abs_max"] = torch.cat(logits).detach().abs().max()
    return metrics


def gradient_norm(term: Tensor, parameters: Iterable[torch.nn.Parameter]) -> Tensor:
    """The L2 norm over all `parameters` of the gradient of `term` alone (the graph is kept for the update)."""
    parameters = [p for p in parameters if p.requires_grad]
    grads = torch.autograd.grad(term, parameters, retain_graph=True, allow_unused=True)
    norms = [g.norm() for g in grads if g is not None]
    return torch.linalg.vector_norm(torch.stack(norms)) if norms else torch.zeros(())


def _penalty_inputs(
    discriminator: Discriminator, joined: dict[str, Tensor], cameras: dict[str, Tensor]
) -> list[Tensor]:
    """Make the discriminator's inputs (camera images, else features) require grad, in place."""
    if cameras:
        for key, image in cameras.items():
            cameras[key] = image.detach().requires_grad_(True)
        return list(cameras.values())
    for key in discriminator.encoder.proprio_keys:
        joined[key] = joined[key].float().requires_grad_(True)
    return [joined[key] for key in discriminator.encoder.proprio_keys]
