from __future__ import annotations

import copy

import pytest
import torch

from trail.agent.networks import Discriminator, discriminator_from_config
from trail.config import validate_config
from trail.learner.discriminator import discriminator_step, gradient_norm
from trail.sections import DiscriminatorConfig
from trail.synthetic import features_spaces


def test_the_gradient_norm_is_of_the_term_alone_over_every_parameter():
    first, second = torch.nn.Parameter(torch.tensor([1.0, 2.0])), torch.nn.Parameter(torch.tensor([3.0]))
    x, y = torch.tensor([3.0, 4.0]), torch.tensor([12.0])
    term = (first * x).sum() + (second * y).sum()
    # d term / d first = x, d term / d second = y: the norm of (3, 4, 12) is 13.
    assert gradient_norm(term, [first, second]).item() == pytest.approx(13.0)
    term.backward()  # the graph is still there for the update
    assert first.grad.tolist() == [3.0, 4.0]


def _features_discriminator(**discriminator: object) -> tuple[Discriminator, DiscriminatorConfig]:
    config = validate_config({"discriminator": {"logit_bound": None, **discriminator}})
    observation_space, _ = features_spaces(4)
    return discriminator_from_config(config, observation_space), config.discriminator


def test_a_trail_step_narrows_the_constraining_sets_gap_that_a_gail_step_widens():
    gen = torch.Generator().manual_seed(0)
    expert, agent, constraint_expert, constraint_agent = (
        {"features": torch.randn(32, 4, generator=gen) + shift} for shift in (1.0, -1.0, 1.0, -1.0)
    )
    torch.manual_seed(0)
    start, config = _features_discriminator(logit_penalty=0.0)
    warmup = torch.optim.SGD(start.parameters(), lr=0.1)
    for _ in range(20):  # GAIL steps: D now scores the expert-like constraining set above the agent-like one
        discriminator_step(start, warmup, config, [expert, agent], gen)

    def gap(discriminator: Discriminator) -> float:
        with torch.no_grad():
            return float(discriminator(constraint_expert).mean() - discriminator(constraint_agent).mean())

    before, after = gap(start), {}
    for method, sets in (("gail", [expert, agent]), ("trail", [expert, agent, constraint_expert, constraint_agent])):
        discriminator = copy.deepcopy(start)
        metrics = discriminator_step(discriminator, torch.optim.SGD(discriminator.parameters(), lr=0.1), config,
                                     sets, gen)  # fmt: skip
        after[method] = gap(discriminator)
    assert before > 0 and metrics["constraint_active"] == 1.0
    assert after["gail"] > before and after["trail"] < after["gail"]
    with pytest.raises(ValueError, match="3 sets"):
        discriminator_step(start, warmup, config, [expert, agent, constraint_expert], gen)


def test_logit_penalty_adds_the_mean_squared_logit_to_the_loss_and_shrinks_the_logits():
    gen = torch.Generator().manual_seed(1)
    sets = [{"features": torch.randn(32, 4, generator=gen) * 5 + shift} for shift in (3.0, -3.0)]
    runs = {}
    for weight in (0.0, 0.1):
        torch.manual_seed(0)
        discriminator, config = _features_discriminator(logit_penalty=weight)
        optimizer = torch.optim.Adam(discriminator.parameters(), lr=1e-2)
        for _ in range(300):
            metrics = discriminator_step(discriminator, optimizer, config, sets, gen)
        runs[weight] = metrics
    assert "logit_penalty" not in runs[0.0] and runs[0.1]["logit_penalty"] > 0
    assert runs[0.1]["logit_abs_max"] < runs[0.0]["logit_abs_max"]


def test_the_logit_penalty_weighs_a_batch_row_the_same_in_gail_and_trail():
    gen = torch.Generator().manual_seed(2)
    batch = [{"features": torch.randn(n, 4, generator=gen) * 4} for n in (16, 48)]
    sets = [{"features": torch.randn(16, 4, generator=gen) * 4} for _ in range(2)]
    torch.manual_seed(0)
    discriminator, config = _features_discriminator(logit_penalty=1.0, augment={"enabled": False})
    with torch.no_grad():
        logits = [discriminator(s) for s in batch + sets]
    batch_part = sum(x.pow(2).sum() for x in logits[:2]).item() / 64
    sets_part = sum(x.pow(2).sum() for x in logits[2:]).item() / 64
    reported = {}
    for name, given in (("gail", batch), ("trail", batch + sets)):
        copy_ = copy.deepcopy(discriminator)
        optimizer = torch.optim.SGD(copy_.parameters(), lr=0.0)  # report the penalty, change nothing
        reported[name] = discriminator_step(copy_, optimizer, config, given, gen)["logit_penalty"].item()
    # Per row 1 / (the batch's 64 rows) in both: GAIL's penalty is the batch's part, TRAIL's adds its sets' rows.
    assert reported["gail"] == pytest.approx(batch_part, rel=1e-5)
    assert reported["trail"] == pytest.approx(batch_part + sets_part, rel=1e-5)


def test_feature_noise_augments_ds_training_rows_reproducibly_and_zero_leaves_the_step_as_it_was():
    sets = [{"features": torch.randn(16, 4, generator=torch.Generator().manual_seed(2)) + s} for s in (1.0, -1.0)]
    torch.manual_seed(0)
    start, plain = _features_discriminator()
    _, noisy = _features_discriminator(feature_noise=0.16)
    losses = {}
    for name, config, seed in (("plain", plain, 5), ("noisy", noisy, 5), ("noisy again", noisy, 5),
                               ("noisy, other draw", noisy, 6)):  # fmt: skip
        d = copy.deepcopy(start)
        step = discriminator_step(d, torch.optim.SGD(d.parameters(), lr=0.1), config, sets,
                                  torch.Generator().manual_seed(seed))  # fmt: skip
        losses[name] = float(step["discriminator_loss"])
    with torch.no_grad():
        expected = float(torch.nn.functional.softplus(-start(sets[0])).mean()
                         + torch.nn.functional.softplus(start(sets[1])).mean())  # fmt: skip
    assert losses["plain"] == pytest.approx(expected, rel=1e-5)  # GAIL's loss on the rows as they are
    assert losses["noisy"] != losses["plain"] and losses["noisy"] == losses["noisy again"]
    assert losses["noisy, other draw"] != losses["noisy"]
