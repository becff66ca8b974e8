"""The learning math as pure functions of tensors: D4PG critic and policy, GAIL and TRAIL, reward, BC.

Every loss is minimised. Discriminator logits are D's pre-sigmoid outputs, D(s) = sigmoid(logit), with
expert = 1 and agent = 0. No function here holds state, reads a clock or touches a file.
"""

from __future__ import annotations

import math
from typing import Literal, get_args

import torch
import torch.nn.functional as F
from torch import Tensor

from trail.sections import ConstraintLoss, ConstraintRule

Metrics = dict[str, Tensor]


def _one_of(names: tuple[str, ...]) -> str:
    """`'a', 'b' or 'c'`: the names a value may take (from the Literal types of trail.sections, named once)."""
    quoted = [f"'{name}'" for name in names]
    return f"{', '.join(quoted[:-1])} or {quoted[-1]}" if len(quoted) > 1 else quoted[0]


def categorical_projection(next_probs: Tensor, rewards: Tensor, discounts: Tensor, atoms: Tensor) -> Tensor:
    """Project the distribution on support ``rewards + discounts * atoms`` back onto ``atoms`` (C51's Phi).

    ``next_probs`` [B, A] are the probabilities of the shifted atoms; ``rewards`` and ``discounts`` [B]
    (the discount already holds gamma^n and 1 - terminal). Target points are clipped to
    [atoms[0], atoms[-1]] and each one's mass is split linearly between its two neighbouring atoms, so an
    exact hit puts all of it on one atom. ``atoms`` must be increasing, not necessarily evenly spaced.
    """
    targets = (rewards[:, None] + discounts[:, None] * atoms[None, :]).clamp(atoms[0], atoms[-1])  # [B, A]
    # Spacing to each atom's left and right neighbour (outer atoms mirror their one neighbour).
    gaps = atoms[1:] - atoms[:-1]
    left = torch.cat([gaps[:1], gaps])  # [A]
    right = torch.cat([gaps, gaps[-1:]])
    # offset[b, i, j] = target_i - atom_j; atom j gets the hat function of the offset, in its own spacing.
    offset = targets[:, :, None] - atoms[None, None, :]  # [B, A(i), A(j)]
    spacing = torch.where(offset >= 0, right, left)
    weights = (1.0 - offset.abs() / spacing).clamp(min=0.0)
    return torch.einsum("bi,bij->bj", next_probs, weights)


def clipped_target_share(next_probs: Tensor, rewards: Tensor, discounts: Tensor, atoms: Tensor) -> Tensor:
    """The share of the target distribution's mass that :func:`categorical_projection` clips onto the support's
    ends: the next-state probability on atoms whose shifted value ``r + discount * z`` lies below ``atoms[0]`` or
    above ``atoms[-1]``, averaged over the batch. Above 0, the critic cannot represent those returns. A target
    within float rounding of an end (1e-5 of the support's span) counts as inside."""
    with torch.no_grad():
        targets = rewards[:, None] + discounts[:, None] * atoms[None, :]
        slack = 1e-5 * (atoms[-1] - atoms[0])
        outside = (targets < atoms[0] - slack) | (targets > atoms[-1] + slack)
        return (next_probs * outside).sum(-1).mean()


def d4pg_critic_loss(
    logits: Tensor,
    next_probs: Tensor,
    rewards: Tensor,
    discounts: Tensor,
    atoms: Tensor,
    weights: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Cross-entropy H(Phi(Z'), Z(s, a)) of paper Eq. 5: returns (weighted mean loss, per-example loss [B]).

    ``logits`` [B, A] are the online critic's at (s_t, a_t); ``next_probs`` [B, A] the target critic's
    probabilities at (s_{t+n}, pi'(s_{t+n})). The per-example values serve as replay priorities;
    ``weights`` are importance-sampling weights (None = uniform).
    """
    target = categorical_projection(next_probs, rewards, discounts, atoms).detach()
    per_example = -(target * logits.log_softmax(-1)).sum(-1)
    weighted = per_example if weights is None else per_example * weights
    return weighted.mean(), per_example.detach()


def dpg_policy_loss(critic_logits: Tensor, atoms: Tensor) -> tuple[Tensor, Metrics]:
    """Deterministic policy gradient loss -E[Q(s, pi(s))] with Q the distributional critic's mean (Eq. 4).

    ``critic_logits`` [B, A] must be the critic evaluated at the policy's own actions, so gradients
    flow from Q into the policy.
    """
    q = (critic_logits.softmax(-1) * atoms).sum(-1)
    loss = -q.mean()
    return loss, {"policy_loss": loss.detach(), "q_policy": q.mean().detach()}


def _gail_terms(expert_logits: Tensor, agent_logits: Tensor) -> Tensor:
    # -log sigmoid(e) = softplus(-e) and -log(1 - sigmoid(a)) = softplus(a): stable for any logit.
    return F.softplus(-expert_logits).mean() + F.softplus(agent_logits).mean()


def _discriminator_metrics(prefix: str, expert_logits: Tensor, agent_logits: Tensor, accuracy: Tensor) -> Metrics:
    with torch.no_grad():
        return {
            f"{prefix}expert_score": torch.sigmoid(expert_logits).mean(),
            f"{prefix}agent_score": torch.sigmoid(agent_logits).mean(),
            f"{prefix}accuracy": accuracy,
        }


def gail_discriminator_loss(expert_logits: Tensor, agent_logits: Tensor) -> tuple[Tensor, Metrics]:
    """GAIL's discriminator loss -(mean log D(s_E) + mean log(1 - D(s_A))), paper Eq. 1 negated.

    The sum of two per-set means, so each set weighs the same whatever its size.
    """
    loss = _gail_terms(expert_logits, agent_logits)
    accuracy = discriminator_accuracy(expert_logits, agent_logits)
    return loss, {
        "discriminator_loss": loss.detach(),
        **_discriminator_metrics("", expert_logits, agent_logits, accuracy),
    }


def discriminator_accuracy(expert_logits: Tensor, agent_logits: Tensor) -> Tensor:
    """Balanced accuracy of paper Eq. 2: 1/2 P(D(s_E) >= 1/2) + 1/2 P(D(s_A) < 1/2); logit 0 counts as expert."""
    return 0.5 * (expert_logits >= 0).float().mean() + 0.5 * (agent_logits < 0).float().mean()


def ranking_auc(expert_logits: Tensor, agent_logits: Tensor) -> Tensor:
    """The share of (expert, agent) pairs in which the expert frame scores higher, ties counting 1/2: the area
    under the ROC curve. 1/2 means D cannot tell the sets apart by ranking, whatever side of 0 it puts them on
    (balanced accuracy is exactly 1/2 for any D that scores both sets on one side)."""
    with torch.no_grad():
        difference = expert_logits.flatten()[:, None] - agent_logits.flatten()[None, :]
        return (difference > 0).float().mean() + 0.5 * (difference == 0).float().mean()


AUC_MARGIN = 0.1  # the auc rule: on while |AUC - 1/2| > this, about 2 standard errors at 64 x 64 pairs


def trail_discriminator_loss(
    expert_logits: Tensor,
    agent_logits: Tensor,
    constraint_expert_logits: Tensor,
    constraint_agent_logits: Tensor,
    *,
    constraint_loss: ConstraintLoss = "reversed",
    constraint_rule: ConstraintRule = "accuracy",
    reduction: Literal["mean", "sum"] = "mean",
) -> tuple[Tensor, Metrics]:
    """TRAIL's loss gail(e, a) - 1[acc >= 1/2] * gail(ce, ca) (paper section 4, negated for minimisation).

    ``acc`` is :func:`discriminator_accuracy` on the constraining sets; exactly 1/2 counts as violated and the
    indicator carries no gradient. :func:`trail_constraint_term` has the other terms and rules. ``reduction``:
    :func:`set_weights` (``"mean"`` weighs every set alike; ``"sum"`` is Eq. 3's sums over N pairs).
    """
    weights = set_weights([x.numel() for x in (expert_logits, agent_logits, constraint_expert_logits,
                                               constraint_agent_logits)], reduction)  # fmt: skip
    gail = weights[0] * F.softplus(-expert_logits).mean() + weights[1] * F.softplus(agent_logits).mean()
    constraint = trail_constraint_term(
        constraint_expert_logits, constraint_agent_logits, constraint_loss, constraint_rule, (weights[2], weights[3])
    )
    loss = gail + constraint
    return loss, {
        "discriminator_loss": loss.detach(),
        "gail_loss": gail.detach(),
        **_discriminator_metrics("", expert_logits, agent_logits, discriminator_accuracy(expert_logits, agent_logits)),
        **constraint_metrics(constraint_expert_logits, constraint_agent_logits, constraint_rule),
    }


def set_weights(sizes: list[int], reduction: Literal["mean", "sum"] = "mean") -> list[float]:
    """Each set's weight on its mean loss (``sizes``: expert, agent, then any constraining sets' row counts).

    ``mean``: 1 for every set. ``sum``: paper Eq. 3 as written, in which each G sums N expert and N agent terms,
    N pairs of one expert and one agent example: a pair of sets counts min(sizes) pairs, both its sets weigh N
    (N times their means), and the loss is divided by the main pair's N so the learning rate keeps its scale.
    With constraining sets as large as the batch's expert rows (the default, 64 and 64) it equals ``mean``.
    """
    if reduction == "mean":
        return [1.0] * len(sizes)
    pairs = [min(sizes[i], sizes[i + 1]) for i in range(0, len(sizes), 2)]
    return [pairs[i // 2] / pairs[0] for i in range(len(sizes))]


def logit_penalty(logits: list[Tensor], main_rows: int) -> Tensor:
    """sum(logit^2) over every row of every set, divided by the main batch's rows (expert + agent).

    Every row weighs the same, 1 / main_rows, whatever other sets a method adds: GAIL's batch rows and TRAIL's
    are penalised alike, and TRAIL's constraining rows at the same per-row weight.
    """
    return torch.cat([x.flatten() for x in logits]).pow(2).sum() / main_rows


def constraint_violated(
    constraint_expert_logits: Tensor, constraint_agent_logits: Tensor, rule: ConstraintRule = "accuracy"
) -> Tensor:
    """1.0 when the constraint is violated, else 0.0 (no gradient): ``accuracy``, the paper's rule, when the
    sets' balanced accuracy is >= 1/2; ``score_gap`` when the expert set's mean D(s) is >= the agent set's;
    ``auc`` when D ranks one set above the other, |ranking_auc - 1/2| > AUC_MARGIN, whichever way."""
    with torch.no_grad():
        if rule == "accuracy":
            return (discriminator_accuracy(constraint_expert_logits, constraint_agent_logits) >= 0.5).float()
        if rule == "score_gap":
            expert, agent = torch.sigmoid(constraint_expert_logits), torch.sigmoid(constraint_agent_logits)
            return (expert.mean() >= agent.mean()).float()
        if rule == "auc":
            return ((ranking_auc(constraint_expert_logits, constraint_agent_logits) - 0.5).abs() > AUC_MARGIN).float()
    raise ValueError(f"constraint_rule {rule!r}: expected {_one_of(get_args(ConstraintRule))}")


def trail_constraint_term(
    constraint_expert_logits: Tensor,
    constraint_agent_logits: Tensor,
    constraint_loss: ConstraintLoss = "reversed",
    rule: ConstraintRule = "accuracy",
    weights: tuple[float, float] = (1.0, 1.0),
) -> Tensor:
    """TRAIL's constraint as it enters the loss, ``violated * term`` with the two sets' parts weighted:

    - ``reversed``: -gail(ce, ca), the paper's reversed cross-entropy (no lower bound);
    - ``flipped_labels``: gail(ca, ce), the cross-entropy with the sets' labels swapped (bounded below);
    - ``symmetric``: the cross-entropy of both sets to the target 1/2, less its minimum log 2 (zero when D
      scores every constraining frame 1/2, "unable to distinguish" them);
    - ``pairwise``: the mean over (expert, agent) pairs of 2 log cosh((ce_i - ca_j) / 2), weighted by the two
      sets' mean weight: zero when the sets score alike, its gradient tanh((ce_i - ca_j) / 2) within [-1, 1]
      however far apart they are. It pulls the sets together and pushes neither away.
    """
    ce, ca, (we, wa) = constraint_expert_logits, constraint_agent_logits, weights
    violated = constraint_violated(ce, ca, rule)
    if constraint_loss == "reversed":
        term = -(we * F.softplus(-ce).mean() + wa * F.softplus(ca).mean())
    elif constraint_loss == "flipped_labels":
        term = we * F.softplus(ce).mean() + wa * F.softplus(-ca).mean()
    elif constraint_loss == "symmetric":
        term = we * _half_target(ce) + wa * _half_target(ca)
    elif constraint_loss == "pairwise":
        term = 0.5 * (we + wa) * pairwise_log_cosh(ce, ca)
    else:
        raise ValueError(f"constraint_loss {constraint_loss!r}: expected {_one_of(get_args(ConstraintLoss))}")
    return violated * term


def pairwise_log_cosh(expert_logits: Tensor, agent_logits: Tensor) -> Tensor:
    """mean_ij 2 log cosh((e_i - a_j) / 2), computed stably as |d| + 2 log(1 + exp(-|d|)) - 2 log 2."""
    d = (expert_logits.flatten()[:, None] - agent_logits.flatten()[None, :]).abs()
    return (d + 2.0 * torch.log1p(torch.exp(-d)) - 2.0 * math.log(2.0)).mean()


def _half_target(logits: Tensor) -> Tensor:
    # Cross-entropy to the label 1/2 is (softplus(-l) + softplus(l)) / 2, minimal (log 2) at l = 0.
    return (0.5 * (F.softplus(-logits) + F.softplus(logits))).mean() - math.log(2.0)


def constraint_metrics(
    constraint_expert_logits: Tensor, constraint_agent_logits: Tensor, rule: ConstraintRule = "accuracy"
) -> Metrics:
    """The constraint's state, beyond its accuracy: whether it is active, both sets' mean logits and their gap.

    An accuracy of exactly 1/2 can be the trivial state in which both sets sit at the same bound (gap ~0,
    active, no gradient), so the logits are reported beside it.
    """
    accuracy = discriminator_accuracy(constraint_expert_logits, constraint_agent_logits)
    with torch.no_grad():
        expert, agent = constraint_expert_logits.mean(), constraint_agent_logits.mean()
        return {
            "constraint_active": constraint_violated(constraint_expert_logits, constraint_agent_logits, rule),
            "constraint_expert_logit": expert,
            "constraint_agent_logit": agent,
            "constraint_logit_gap": expert - agent,
            "constraint_auc": ranking_auc(constraint_expert_logits, constraint_agent_logits),
            **_discriminator_metrics("constraint_", constraint_expert_logits, constraint_agent_logits, accuracy),
        }


def imitation_reward(logits: Tensor) -> Tensor:
    """R(s) = -log(1 - D(s)) = softplus(logit): in [0, inf), finite for any finite logit."""
    return F.softplus(logits)


def bc_loss(predicted_actions: Tensor, expert_actions: Tensor) -> tuple[Tensor, Metrics]:
    """Behaviour cloning for a deterministic policy: mean squared error to the expert's actions."""
    loss = (predicted_actions - expert_actions).pow(2).sum(-1).mean()
    return loss, {"bc_loss": loss.detach()}


def gradient_penalty(logits: Tensor, inputs: list[Tensor]) -> Tensor:
    """E ||d logit / d inputs||^2 over the batch (R1-style): keeps D smooth and its logits bounded in practice.

    ``inputs`` must require grad and ``logits`` be computed from them; the penalty is differentiable.
    """
    grads = torch.autograd.grad(logits.sum(), inputs, create_graph=True)
    return sum(grad.pow(2).flatten(1).sum(1) for grad in grads).mean()
