"""The learning math against hand-computed values and slow loop references."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from trail.agent import losses

ATOMS3 = torch.tensor([0.0, 1.0, 2.0])


def reference_projection(next_probs, rewards, discounts, atoms):
    """Obviously-correct C51 projection: for each shifted atom find its bracketing pair and split its mass."""
    out = torch.zeros_like(next_probs, dtype=torch.float64)
    z = atoms.tolist()
    for b in range(next_probs.shape[0]):
        for i, zi in enumerate(z):
            target = min(max(rewards[b].item() + discounts[b].item() * zi, z[0]), z[-1])
            p = next_probs[b, i].item()
            for j in range(len(z) - 1):
                if z[j] <= target <= z[j + 1]:
                    upper = (target - z[j]) / (z[j + 1] - z[j])
                    out[b, j] += p * (1 - upper)
                    out[b, j + 1] += p * upper
                    break
    return out.float()


def test_projection_by_hand_splits_mass_between_neighbours():
    # Targets 0.5 + [0, 1, 2] = [0.5, 1.5, 2.5 -> clipped 2]:
    # 0.2 at 0.5 -> 0.1 on atom 0, 0.1 on atom 1; 0.3 at 1.5 -> 0.15 on atoms 1 and 2; 0.5 at 2 -> atom 2.
    probs = torch.tensor([[0.2, 0.3, 0.5]])
    got = losses.categorical_projection(probs, torch.tensor([0.5]), torch.tensor([1.0]), ATOMS3)
    torch.testing.assert_close(got, torch.tensor([[0.1, 0.25, 0.65]]))


def test_projection_exact_atom_hits_put_all_mass_on_one_atom():
    # Targets 1 + [0, 1, 2] = [1, 2, 3 -> 2]: 0.2 on atom 1, 0.3 + 0.5 on atom 2.
    probs = torch.tensor([[0.2, 0.3, 0.5]])
    got = losses.categorical_projection(probs, torch.tensor([1.0]), torch.tensor([1.0]), ATOMS3)
    torch.testing.assert_close(got, torch.tensor([[0.0, 0.2, 0.8]]))


def test_projection_discount_zero_is_a_point_mass_at_the_reward():
    # Every target is r = 0.25: 0.75 on atom 0 and 0.25 on atom 1, whatever next_probs are.
    probs = torch.tensor([[0.6, 0.1, 0.3]])
    got = losses.categorical_projection(probs, torch.tensor([0.25]), torch.tensor([0.0]), ATOMS3)
    torch.testing.assert_close(got, torch.tensor([[0.75, 0.25, 0.0]]))


@pytest.mark.parametrize(("reward", "expected"), [(-10.0, [1.0, 0.0, 0.0]), (10.0, [0.0, 0.0, 1.0])])
def test_projection_clips_at_both_ends(reward, expected):
    probs = torch.tensor([[0.2, 0.3, 0.5]])
    got = losses.categorical_projection(probs, torch.tensor([reward]), torch.tensor([0.9]), ATOMS3)
    torch.testing.assert_close(got, torch.tensor([expected]))


@pytest.mark.parametrize(
    "atoms", [torch.linspace(-50.0, 150.0, 21), torch.tensor([-3.0, -1.0, 0.0, 0.5, 2.0, 6.0])], ids=["paper", "uneven"]
)
def test_projection_matches_reference_and_conserves_mass(atoms):
    gen = torch.Generator().manual_seed(0)
    batch = 64
    probs = torch.rand(batch, len(atoms), generator=gen).softmax(-1)
    span = float(atoms[-1] - atoms[0])
    rewards = (torch.rand(batch, generator=gen) - 0.5) * span
    discounts = torch.rand(batch, generator=gen)
    discounts[:4] = 0.0
    discounts[4:8] = 1.0
    got = losses.categorical_projection(probs, rewards, discounts, atoms)
    torch.testing.assert_close(got, reference_projection(probs, rewards, discounts, atoms), atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(got.sum(-1), torch.ones(batch))
    assert (got >= 0).all()


def test_critic_loss_is_cross_entropy_to_the_projected_target():
    # Discount 0, reward 1: target is one-hot on atom 1, so the loss is -log softmax(logits)[1].
    logits = torch.tensor([[0.0, math.log(3.0), 0.0], [0.0, 0.0, 0.0]], requires_grad=True)
    next_probs = torch.full((2, 3), 1 / 3)
    loss, per_example = losses.d4pg_critic_loss(
        logits, next_probs, torch.tensor([1.0, 1.0]), torch.tensor([0.0, 0.0]), ATOMS3
    )
    # Row 0: softmax = [1, 3, 1] / 5 -> -log(3/5); row 1 uniform -> log 3.
    torch.testing.assert_close(per_example, torch.tensor([-math.log(0.6), math.log(3.0)]))
    torch.testing.assert_close(loss, per_example.mean())
    assert not per_example.requires_grad
    loss.backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0


def test_critic_loss_applies_importance_weights():
    logits = torch.tensor([[0.0, math.log(3.0), 0.0], [0.0, 0.0, 0.0]])
    args = (torch.full((2, 3), 1 / 3), torch.tensor([1.0, 1.0]), torch.tensor([0.0, 0.0]), ATOMS3)
    loss, per_example = losses.d4pg_critic_loss(logits, *args, weights=torch.tensor([0.5, 2.0]))
    torch.testing.assert_close(loss, (0.5 * per_example[0] + 2.0 * per_example[1]) / 2)


def test_critic_loss_does_not_backpropagate_into_the_target():
    next_probs = torch.full((1, 3), 1 / 3, requires_grad=True)
    loss, _ = losses.d4pg_critic_loss(
        torch.zeros(1, 3, requires_grad=True), next_probs, torch.tensor([0.5]), torch.tensor([0.9]), ATOMS3
    )
    loss.backward()
    assert next_probs.grad is None


def test_dpg_policy_loss_is_minus_the_expected_value():
    # softmax(log [0.2, 0.3, 0.5]) on atoms [0, 1, 2]: Q = 0.3 + 1.0 = 1.3.
    logits = torch.log(torch.tensor([[0.2, 0.3, 0.5], [0.2, 0.3, 0.5]])).requires_grad_(True)
    loss, metrics = losses.dpg_policy_loss(logits, ATOMS3)
    torch.testing.assert_close(loss, torch.tensor(-1.3))
    torch.testing.assert_close(metrics["q_policy"], torch.tensor(1.3))
    loss.backward()
    # dQ/dlogit_j = p_j (z_j - Q): pushing up the top atom raises Q, so the loss gradient there is negative.
    expected = -torch.tensor([0.2 * (0 - 1.3), 0.3 * (1 - 1.3), 0.5 * (2 - 1.3)]) / 2
    torch.testing.assert_close(logits.grad[0], expected)


def test_gail_loss_by_hand_is_a_sum_of_per_set_means():
    # D(e) = 0.75 -> -log 0.75; D(a) = [0.5, 0.75] -> -log 0.5 and -log 0.25, averaged.
    expert, agent = torch.tensor([math.log(3.0)]), torch.tensor([0.0, math.log(3.0)])
    loss, metrics = losses.gail_discriminator_loss(expert, agent)
    by_hand = -math.log(0.75) + (-math.log(0.5) - math.log(0.25)) / 2
    assert loss.item() == pytest.approx(by_hand, rel=1e-6)
    pooled_bce = (-math.log(0.75) - math.log(0.5) - math.log(0.25)) / 3
    assert abs(loss.item() - pooled_bce) > 0.5  # a BCE over the concatenated batch would differ
    assert metrics["expert_score"].item() == pytest.approx(0.75)
    assert metrics["agent_score"].item() == pytest.approx(0.625)
    # Expert 0.75 >= 1/2 right; agent 0.5 and 0.75 both classified expert: accuracy 1/2 * 1 + 1/2 * 0.
    assert metrics["accuracy"].item() == pytest.approx(0.5)


def test_gail_loss_is_stable_for_extreme_logits():
    loss, _ = losses.gail_discriminator_loss(torch.tensor([-100.0, 100.0]), torch.tensor([100.0, -100.0]))
    # Two wrong rows contribute 100 each to their set's mean of 2: 50 + 50.
    assert loss.item() == pytest.approx(100.0, rel=1e-5)


def reference_trail(e, a, ce, ca):
    """Paper section 4 with plain floats, negated for minimisation."""

    def gail(xs, ys):
        sig = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
        return -sum(math.log(sig(x)) for x in xs) / len(xs) - sum(math.log(1 - sig(y)) for y in ys) / len(ys)

    accuracy = 0.5 * sum(x >= 0 for x in ce) / len(ce) + 0.5 * sum(y < 0 for y in ca) / len(ca)
    return gail(e, a) - (1.0 if accuracy >= 0.5 else 0.0) * gail(ce, ca), accuracy


def test_trail_equals_gail_when_constraint_accuracy_is_below_half():
    e, a = torch.tensor([1.0, 2.0]), torch.tensor([-1.0])
    ce, ca = torch.tensor([-1.0, -0.5]), torch.tensor([0.5, 2.0])  # accuracy 0
    loss, metrics = losses.trail_discriminator_loss(e, a, ce, ca)
    gail, _ = losses.gail_discriminator_loss(e, a)
    torch.testing.assert_close(loss, gail)
    assert metrics["constraint_active"].item() == 0.0
    assert metrics["constraint_accuracy"].item() == 0.0


def test_trail_subtracts_the_constraint_term_when_accuracy_is_at_least_half():
    e, a = torch.tensor([1.0, 2.0]), torch.tensor([-1.0])
    ce, ca = torch.tensor([1.0]), torch.tensor([-2.0])  # accuracy 1
    loss, metrics = losses.trail_discriminator_loss(e, a, ce, ca)
    # gail(e, a) = (softplus(-1) + softplus(-2)) / 2 + softplus(-1); gail(ce, ca) = softplus(-1) + softplus(-2).
    sp = lambda x: math.log1p(math.exp(x))  # noqa: E731
    by_hand = (sp(-1) + sp(-2)) / 2 + sp(-1) - (sp(-1) + sp(-2))
    assert loss.item() == pytest.approx(by_hand, rel=1e-6)
    assert metrics["constraint_active"].item() == 1.0


def test_trail_reports_both_sets_mean_logits_and_their_gap():
    _, metrics = losses.trail_discriminator_loss(
        torch.tensor([0.5]), torch.tensor([-0.5]), torch.tensor([1.0, 2.0]), torch.tensor([-1.0, -3.0, 1.0])
    )
    assert metrics["constraint_expert_logit"].item() == pytest.approx(1.5)
    assert metrics["constraint_agent_logit"].item() == pytest.approx(-1.0)
    assert metrics["constraint_logit_gap"].item() == pytest.approx(2.5)
    # The trivial state: both sets at the bound read accuracy 1/2, active, with no gap.
    bound = torch.full((4,), -10.0)
    _, trivial = losses.trail_discriminator_loss(torch.tensor([0.5]), torch.tensor([-0.5]), bound, bound)
    assert trivial["constraint_accuracy"].item() == 0.5 and trivial["constraint_active"].item() == 1.0
    assert trivial["constraint_logit_gap"].item() == 0.0


@pytest.mark.parametrize(
    ("ce", "ca", "accuracy", "active"),
    [
        ([1.0], [1.0], 0.5, 1.0),  # exactly 1/2 counts as violated
        ([0.0], [5.0], 0.5, 1.0),  # D = 1/2 on an expert frame counts as classified expert
        ([-1e-6], [5.0], 0.0, 0.0),
        ([0.0], [0.0], 0.5, 1.0),  # and on an agent frame as (wrongly) expert
        ([-1.0, 1.0], [-1.0, -1.0], 0.75, 1.0),
    ],
)
def test_trail_accuracy_boundaries(ce, ca, accuracy, active):
    _, metrics = losses.trail_discriminator_loss(
        torch.tensor([0.3]), torch.tensor([-0.3]), torch.tensor(ce), torch.tensor(ca)
    )
    assert metrics["constraint_accuracy"].item() == pytest.approx(accuracy)
    assert metrics["constraint_active"].item() == active


def test_trail_matches_reference_on_random_inputs():
    gen = torch.Generator().manual_seed(1)
    active_seen = set()
    for _ in range(50):
        e, a, ce, ca = (torch.randn(int(n), generator=gen) * 3 for n in torch.randint(1, 9, (4,), generator=gen))
        loss, metrics = losses.trail_discriminator_loss(e, a, ce, ca)
        expected, accuracy = reference_trail(e.tolist(), a.tolist(), ce.tolist(), ca.tolist())
        assert loss.item() == pytest.approx(expected, rel=1e-5, abs=1e-5)
        assert metrics["constraint_accuracy"].item() == pytest.approx(accuracy)
        active_seen.add(metrics["constraint_active"].item())
    assert active_seen == {0.0, 1.0}


def test_trail_gradient_on_constraint_logits_flips_sign_when_active():
    e, a = torch.tensor([0.5]), torch.tensor([-0.5])
    ce = torch.tensor([1.0, 2.0], requires_grad=True)
    ca = torch.tensor([-1.0], requires_grad=True)
    loss, _ = losses.trail_discriminator_loss(e, a, ce, ca)
    loss.backward()
    # GAIL on these would descend d/dx softplus(-x) / n = -sigmoid(-x) / n; active TRAIL ascends it.
    torch.testing.assert_close(ce.grad, torch.sigmoid(-ce.detach()) / 2)
    torch.testing.assert_close(ca.grad, -torch.sigmoid(ca.detach()))

    ce2 = torch.tensor([-1.0, -2.0], requires_grad=True)
    ca2 = torch.tensor([1.0], requires_grad=True)
    loss, _ = losses.trail_discriminator_loss(e, a, ce2, ca2)  # accuracy 0: constraint inactive
    loss.backward()
    assert ce2.grad is None or torch.all(ce2.grad == 0)


def test_flipped_labels_constraint_is_bounded_and_pushes_the_same_way():
    e, a = torch.tensor([0.5]), torch.tensor([-0.5])
    ce = torch.tensor([1.0, 2.0], requires_grad=True)
    ca = torch.tensor([-1.0], requires_grad=True)
    loss, _ = losses.trail_discriminator_loss(e, a, ce, ca, constraint_loss="flipped_labels")
    loss.backward()
    # + gail(ca, ce): ce now treated as agent frames, ca as expert frames.
    sp = lambda x: math.log1p(math.exp(x))  # noqa: E731
    gail = sp(-0.5) + sp(-0.5)
    assert loss.item() == pytest.approx(gail + sp(1.0) + (sp(1.0) + sp(2.0)) / 2, rel=1e-6)
    assert (ce.grad > 0).all() and (ca.grad < 0).all()  # same direction as the reversed loss
    # At the degenerate point (every constraining frame labelled expert, accuracy exactly 1/2) the
    # reversed loss runs to -inf with the logits; the flipped one stays bounded below by zero.
    far = torch.tensor([1e4])
    flipped, metrics = losses.trail_discriminator_loss(e, a, far, far, constraint_loss="flipped_labels")
    reversed_, _ = losses.trail_discriminator_loss(e, a, far, far)
    assert metrics["constraint_active"].item() == 1.0
    assert flipped.item() >= 0 and reversed_.item() < -1e3


def test_score_gap_rule_turns_the_constraint_off_once_the_expert_set_scores_below_the_agent_set():
    e, a = torch.tensor([0.5]), torch.tensor([-0.5])
    # Both sets below 1/2: the paper's accuracy reads exactly 1/2 (violated), the score gap says the expert
    # set already scores lower (satisfied), so only the accuracy rule keeps pushing it down.
    ce, ca = torch.tensor([-9.0, -8.0]), torch.tensor([-3.0])
    _, accuracy = losses.trail_discriminator_loss(e, a, ce, ca)
    loss, gap = losses.trail_discriminator_loss(e, a, ce, ca, constraint_rule="score_gap")
    assert accuracy["constraint_active"].item() == 1.0 and gap["constraint_active"].item() == 0.0
    torch.testing.assert_close(loss, losses.gail_discriminator_loss(e, a)[0])
    _, swapped = losses.trail_discriminator_loss(e, a, ca, ce, constraint_rule="score_gap")
    assert swapped["constraint_active"].item() == 1.0
    with pytest.raises(ValueError, match="constraint_rule 'gap'"):
        losses.constraint_violated(ce, ca, "gap")  # type: ignore[arg-type]


def test_symmetric_constraint_pulls_both_sets_to_one_half_and_is_zero_there():
    e, a = torch.tensor([0.5]), torch.tensor([-0.5])
    ce = torch.tensor([-10.0, 3.0], requires_grad=True)
    ca = torch.tensor([-10.0], requires_grad=True)
    loss, _ = losses.trail_discriminator_loss(e, a, ce, ca, constraint_loss="symmetric")
    loss.backward()
    # d/dl of (softplus(-l) + softplus(l)) / 2 is sigmoid(l) - 1/2: towards l = 0 from either side, even at the
    # trivial state's -10, where the reversed term's pull on the agent set is sigmoid(-10) ~ 0.
    torch.testing.assert_close(ce.grad, (torch.sigmoid(ce.detach()) - 0.5) / 2)
    torch.testing.assert_close(ca.grad, torch.sigmoid(ca.detach()) - 0.5)
    zero = torch.zeros(3)
    term = losses.trail_constraint_term(zero, zero, "symmetric")
    assert term.item() == pytest.approx(0.0, abs=1e-7)


def test_sum_reduction_is_eq3_n_expert_and_n_agent_terms_per_g():
    gen = torch.Generator().manual_seed(3)
    e, a, ce, ca = (torch.randn(n, generator=gen) for n in (2, 6, 4, 4))
    ce = ce.abs()  # accuracy >= 1/2: the constraint is on
    loss, _ = losses.trail_discriminator_loss(e, a, ce, ca, reduction="sum")
    sp = F.softplus
    # G over N pairs sums N expert and N agent terms: N = 2 for the batch (2 expert rows), 4 for the sets; the
    # loss divides by the batch's N. Expert and agent rows of one G weigh alike, whatever their counts.
    g_batch = 2 * sp(-e).mean() + 2 * sp(a).mean()
    g_sets = sp(-ce).sum() + sp(ca).sum()
    torch.testing.assert_close(loss, (g_batch - g_sets) / 2)
    assert losses.set_weights([2, 6, 4, 4], "sum") == [1.0, 1.0, 2.0, 2.0]
    assert losses.set_weights([64, 192, 64, 64], "sum") == [1.0] * 4  # the default sizes: the same as mean
    assert losses.set_weights([64, 192, 32, 32], "sum") == [1.0, 1.0, 0.5, 0.5]
    assert losses.set_weights([2, 6, 4, 4], "mean") == [1.0] * 4


def test_logit_penalty_weighs_every_row_by_one_over_the_batchs_rows():
    batch = [torch.tensor([1.0, -2.0]), torch.tensor([3.0, 0.0])]
    sets = [torch.tensor([4.0]), torch.tensor([-1.0, 1.0])]
    assert losses.logit_penalty(batch, main_rows=4).item() == pytest.approx((1 + 4 + 9) / 4)
    # The constraining sets add their rows at the same per-row weight; the batch's part is unchanged.
    assert losses.logit_penalty(batch + sets, main_rows=4).item() == pytest.approx((1 + 4 + 9 + 16 + 1 + 1) / 4)


def test_clipped_target_share_is_the_next_state_mass_shifted_off_the_support():
    atoms = torch.tensor([0.0, 5.0, 10.0])
    probs = torch.tensor([[0.2, 0.3, 0.5], [0.2, 0.3, 0.5], [1.0, 0.0, 0.0]])
    # Row 0: r 1 + 0.5 z = 1, 3.5, 6: inside. Row 1: 6, 8.5, 11: the top atom (0.5) clipped. Row 2: -1 (mass 1).
    rewards, discounts = torch.tensor([1.0, 6.0, -1.0]), torch.tensor([0.5, 0.5, 0.5])
    share = losses.clipped_target_share(probs, rewards, discounts, atoms)
    assert share.item() == pytest.approx((0.0 + 0.5 + 1.0) / 3)
    assert losses.clipped_target_share(probs, torch.tensor([0.0, 5.0, 0.0]), discounts, atoms).item() == 0.0


def test_imitation_reward_is_minus_log_one_minus_d_and_finite():
    logits = torch.tensor([-100.0, -2.0, 0.0, 3.0, 100.0])
    reward = losses.imitation_reward(logits)
    assert torch.isfinite(reward).all() and (reward >= 0).all()
    moderate = logits[1:4].double()
    torch.testing.assert_close(reward[1:4].double(), -torch.log(1 - torch.sigmoid(moderate)), rtol=1e-6, atol=1e-7)
    assert reward[-1].item() == pytest.approx(100.0)
    assert reward[0].item() < 1e-40


def test_bc_loss_by_hand():
    loss, metrics = losses.bc_loss(torch.tensor([[0.5, -0.5], [0.0, 0.0]]), torch.tensor([[0.0, 0.5], [1.0, 0.0]]))
    # Row errors 0.25 + 1.0 and 1.0, averaged over rows.
    assert loss.item() == pytest.approx((1.25 + 1.0) / 2)
    assert metrics["bc_loss"].item() == pytest.approx(1.125)


def test_gradient_penalty_of_a_linear_discriminator_is_its_squared_weight_norm():
    w = torch.tensor([1.0, -2.0, 0.5], requires_grad=True)
    x = torch.randn(4, 3, requires_grad=True)
    penalty = losses.gradient_penalty(x @ w, [x])
    assert penalty.item() == pytest.approx(1 + 4 + 0.25)
    assert penalty.requires_grad


def test_ranking_auc_counts_the_pairs_the_expert_frame_wins_ties_as_half():
    # Expert [2, 0, -1] against agent [1, 0]: 2 beats both, 0 ties 0 and loses to 1, -1 loses both: (2 + 0.5) / 6.
    auc = losses.ranking_auc(torch.tensor([2.0, 0.0, -1.0]), torch.tensor([1.0, 0.0]))
    assert float(auc) == pytest.approx(2.5 / 6)
    # Both sets on the agent side of 0 (accuracy exactly 1/2) but fully ranked: AUC 1, the constraint can see it.
    expert, agent = torch.tensor([-1.0, -2.0]), torch.tensor([-5.0, -6.0])
    assert float(losses.discriminator_accuracy(expert, agent)) == 0.5 and float(losses.ranking_auc(expert, agent)) == 1
    assert float(losses.ranking_auc(agent, expert)) == 0.0
    _, metrics = losses.trail_discriminator_loss(torch.zeros(4), torch.zeros(4), expert, agent)
    assert float(metrics["constraint_auc"]) == 1.0


def test_the_pairwise_term_is_2_log_cosh_of_half_each_pairs_gap_with_a_bounded_gradient():
    expert = torch.tensor([1.0, -3.0], requires_grad=True)
    agent = torch.tensor([0.0, 40.0])
    # By hand: pairs' gaps 1, -39, -3, -43; 2 log cosh(d / 2) each, averaged over the 4 pairs.
    expected = sum(2 * math.log(math.cosh(d / 2)) for d in (1.0, -39.0, -3.0, -43.0)) / 4
    term = losses.pairwise_log_cosh(expert, agent)
    assert float(term) == pytest.approx(expected, rel=1e-6)
    term.backward()  # d/de_i = sum_j tanh((e_i - a_j) / 2) over the 2 x 2 pairs
    by_hand = [sum(math.tanh((e - a) / 2) for a in (0.0, 40.0)) / 4 for e in (1.0, -3.0)]
    assert expert.grad.tolist() == pytest.approx(by_hand, rel=1e-5)
    assert float(losses.pairwise_log_cosh(torch.zeros(3), torch.zeros(5))) == 0.0  # alike: nothing to pull
    far = torch.tensor([1e4], requires_grad=True)
    losses.pairwise_log_cosh(far, torch.tensor([-1e4])).backward()
    assert torch.isfinite(far.grad).all() and float(far.grad.abs().max()) <= 1.0  # never runs away


def test_the_auc_rule_is_on_while_d_ranks_one_set_above_the_other_either_way():
    ranked, reversed_ = (
        (torch.tensor([-1.0, -2.0]), torch.tensor([-5.0, -6.0])),
        (torch.tensor([-5.0]), torch.tensor([-1.0])),
    )
    assert float(losses.constraint_violated(*ranked, "auc")) == 1.0  # AUC 1, at accuracy exactly 1/2
    assert float(losses.constraint_violated(*reversed_, "auc")) == 1.0  # AUC 0: ranked the other way
    mixed = torch.tensor([1.0, -1.0, 2.0, -2.0]), torch.tensor([1.5, -1.5, 0.5, -0.5])
    assert float(losses.ranking_auc(*mixed)) == 0.5 and float(losses.constraint_violated(*mixed, "auc")) == 0.0
    term = losses.trail_constraint_term(*ranked, "pairwise", "auc")
    assert float(term) == pytest.approx(float(losses.pairwise_log_cosh(*ranked)))
    assert float(losses.trail_constraint_term(*mixed, "pairwise", "auc")) == 0.0  # off: no term
