"""Learner.step on synthetic batches: it learns, keeps its targets, and each method uses its own reward."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from tests.learner.setups import pixel_setup, small_config
from trail.agent.losses import imitation_reward
from trail.batch import Batch
from trail.config import reward_range
from trail.learner import Learner
from trail.learner.diagnostics import spurious_feature_run
from trail.synthetic import SyntheticPixels, pixel_spaces


@pytest.mark.parametrize("method", ["gail", "trail"])
def test_steps_on_a_fixed_batch_reduce_critic_loss_and_separate_expert_from_agent(method):
    config = small_config(method)
    learner, data = pixel_setup(config)
    # Discount 0 makes the target a point mass on the reward, so the loss can fall far below log(21).
    batch = dataclasses.replace(data.batch(), discount=torch.zeros(32))
    first = learner.step(batch).metrics
    tail = []
    for step in range(199):
        last = learner.step(batch)
        if step >= 179:
            tail.append(last.metrics["critic_loss"])
    assert learner.steps == 200
    # The last 20 steps' mean, as one step's loss is noisy. TRAIL's reversed term (on at the accuracy rule) keeps
    # moving D and so its reward: measured 0.26 of the first loss, against GAIL's 0.05.
    assert np.mean(tail) < 0.4 * first["critic_loss"]
    assert last.priorities is not None and last.priorities.shape == (32,)
    assert (last.priorities > 0).all()
    # On fresh frames the goal square alone tells expert from agent.
    fresh = data.observation(64, 32)
    with torch.no_grad():
        scores = torch.sigmoid(learner.discriminator(fresh))
    assert scores[:32].mean() > 0.8 and scores[32:].mean() < 0.2


def test_trail_reports_its_constraint_gradient_on_the_rows_it_writes_and_only_there():
    config = small_config("trail", launch={"learner_log_period": 3, "max_learner_steps": 7})
    learner, data = pixel_setup(config)
    assert [step for step in range(1, 10) if learner.reports(step)] == [1, 3, 6, 7, 9]
    reported = [learner.step(data.batch()).metrics for _ in range(4)]
    assert ["constraint_grad_norm" in m for m in reported] == [True, False, True, False]
    for metrics in reported:
        gap = metrics["constraint_expert_logit"] - metrics["constraint_agent_logit"]
        assert metrics["constraint_logit_gap"] == pytest.approx(gap, abs=1e-5)
        if "constraint_grad_norm" in metrics:  # zero exactly when the term is off
            assert (metrics["constraint_grad_norm"] > 0) == (metrics["constraint_active"] == 1.0)


def test_target_networks_copy_the_online_networks_every_period():
    config = small_config("d4pgfd", learner={"target_update_period": 3})
    learner, data = pixel_setup(config)
    initial = {k: v.clone() for k, v in learner.target.named_parameters()}
    for _ in range(2):
        learner.step(data.batch())
    assert all(torch.equal(initial[k], v) for k, v in learner.target.named_parameters())
    learner.step(data.batch())
    online = learner.networks.state_dict()
    assert all(torch.equal(online[k], v) for k, v in learner.target.state_dict().items())
    assert not all(torch.equal(initial[k], v) for k, v in learner.target.named_parameters())


def test_first_batch_fixes_the_feature_standardisation_of_every_encoder():
    config = small_config("gail", discriminator={"use_proprio": True})
    learner, data = pixel_setup(config)
    first = data.batch()
    learner.step(first)
    raw = learner.networks.encoder.raw_features(first.observation)
    assert raw is not None and raw.shape[1] > 0
    for encoder in (learner.networks.encoder, learner.target.encoder, learner.discriminator.encoder):
        torch.testing.assert_close(encoder.feature_mean, raw.mean(0))
        torch.testing.assert_close(encoder.feature_std, raw.std(0, correction=0).clamp_min(1e-2))
        # The features come last in the encoding: standardised, so zero mean over the fitting batch.
        features = encoder(first.observation)[:, -raw.shape[1] :]
        assert features.mean(0).abs().max() < 1e-4
    fitted = learner.networks.encoder.feature_mean.clone()
    learner.step(data.batch())
    assert torch.equal(learner.networks.encoder.feature_mean, fitted)


def test_without_demos_in_rl_the_critic_and_policy_learn_from_agent_rows_only():
    batch = pixel_setup(small_config("gail"))[1].batch()
    demos_changed = dataclasses.replace(batch, action=torch.where(batch.is_demo[:, None], 1.0, batch.action))
    losses = {}
    for demos_in_rl in (False, True):
        config = small_config("gail", learner={"demos_in_rl": demos_in_rl})
        for name, candidate in (("same", batch), ("changed", demos_changed)):
            torch.manual_seed(0)
            learner = Learner(config, *pixel_spaces(config.env.image_size))
            metrics = learner.step(candidate).metrics
            losses[demos_in_rl, name] = (metrics["critic_loss"], metrics["policy_loss"])
    # The demonstrations' actions enter neither loss without them in the RL update, and do with them.
    assert losses[False, "same"] == pytest.approx(losses[False, "changed"], rel=1e-6)
    assert abs(losses[True, "same"][0] - losses[True, "changed"][0]) > 1e-4
    assert losses[False, "same"][1] != pytest.approx(losses[True, "same"][1], rel=1e-6)  # policy: agent rows only


def test_learner_feature_keys_hide_a_feature_from_the_policy_and_critic():
    from trail.synthetic import features_spaces

    space, action = features_spaces(8)
    space = type(space)({**space.spaces, "bit": type(action)(0.0, 1.0, (1,))})
    config = small_config("gail", env={"observation": "features"}, learner={"feature_keys": ["features"]})
    learner = Learner(config, space, action)
    assert learner.networks.encoder.proprio_keys == ["features"]
    assert learner.discriminator is not None and learner.discriminator.encoder.proprio_keys == ["bit", "features"]


def test_d_trains_on_the_batchs_uniform_agent_rows_when_it_has_them():
    from trail.synthetic import features_spaces, spurious_feature_batch

    space, action = features_spaces(8)
    config = small_config("gail", env={"observation": "features"}, learner={"standardize_features": False})
    scores = {}
    for uniform in (False, True):
        learner, generator = Learner(config, space, action), torch.Generator().manual_seed(0)
        for _ in range(150):
            batch = spurious_feature_batch(32, 8, 0, generator)
            if uniform:  # D's agent rows carry the expert's bit: nothing left to tell the sets apart by
                agent = spurious_feature_batch(32, 24, 0, generator).observation["features"][:24]
                batch = dataclasses.replace(batch, discriminator_agent={"features": agent})
            learner.step(batch)
        with torch.no_grad():
            scores[uniform] = torch.sigmoid(learner.discriminator(batch.observation)[:8]).mean().item()
    assert scores[False] > 0.8 and 0.3 < scores[True] < 0.7, scores


@pytest.mark.parametrize("method", ["d4pgfd", "oracle"])
def test_env_and_oracle_rewards_come_from_the_batch_not_a_discriminator(method):
    config = small_config(method)
    learner, data = pixel_setup(config)
    assert learner.discriminator is None
    metrics = learner.step(data.batch()).metrics
    # Synthetic env reward and oracle reward are both 1 on the 8 demo rows of 32, 0 elsewhere.
    assert metrics["reward_mean"] == pytest.approx(8 / 32)
    assert "discriminator_loss" not in metrics


def test_imitation_reward_is_the_current_discriminator_on_every_nstep_frame():
    config = small_config("gail")
    learner, data = pixel_setup(config)
    batch = data.batch()
    frames = {k: torch.stack([v, data.observation(32, 8)[k]], dim=1) for k, v in batch.next_observation.items()}
    gamma = torch.tensor([1.0, 0.9])
    reward_discount = gamma.expand(32, 2).clone()
    reward_discount[:5, 1] = 0.0  # these episodes ended after one step
    batch = dataclasses.replace(batch, reward_observation=frames, reward_discount=reward_discount)
    metrics = learner.step(batch).metrics
    with torch.no_grad():  # the step's critic and policy updates leave D as the reward saw it
        logits = learner.discriminator({k: v.flatten(0, 1) for k, v in frames.items()}).view(32, 2)
    expected = (reward_discount * imitation_reward(logits)).sum(1).mean()
    assert metrics["reward_mean"] == pytest.approx(expected.item(), rel=1e-5)


def test_bc_regresses_demo_actions_and_trains_no_critic():
    config = small_config("bc")
    learner, data = pixel_setup(config)
    batch = data.batch()
    critic_before = [p.clone() for p in learner.networks.critic.parameters()]
    first = learner.step(batch)
    for _ in range(100):
        last = learner.step(batch)
    assert first.priorities is None
    assert last.metrics["bc_loss"] < 0.5 * first.metrics["bc_loss"]
    assert all(torch.equal(a, b) for a, b in zip(critic_before, learner.networks.critic.parameters(), strict=True))


def test_trail_without_constraining_sets_is_an_error():
    config = small_config("trail")
    learner, data = pixel_setup(config)
    batch = dataclasses.replace(data.batch(), constraint_expert=None, constraint_agent=None)
    with pytest.raises(ValueError, match="constraint_expert"):
        learner.step(batch)


def test_exported_params_are_versioned_cpu_copies():
    config = small_config("trail")
    learner, data = pixel_setup(config)
    first = learner.export_params()
    learner.step(data.batch())
    second = learner.export_params()
    assert (first["version"], second["version"]) == (1, 2)
    assert second["learner_step"] == 1
    assert set(first) == {"version", "learner_step", "encoder", "policy", "discriminator"}
    changed = [k for k in first["policy"] if not torch.equal(first["policy"][k], second["policy"][k])]
    assert changed, "the policy moved, so the earlier bundle must still hold the old values"
    assert all(t.device.type == "cpu" for t in second["discriminator"].values())


def stability_run(steps: int, **discriminator) -> dict[str, float]:
    """TRAIL on features that differ between expert and agent only in one spurious bit."""
    config = small_config(
        "trail",
        discriminator={"augment": {"enabled": False}, **discriminator},
        replay={"constraint_batch_size": 16},
    )
    result = spurious_feature_run(config, steps)
    assert all(math.isfinite(value) for value in result.values()), result
    return result


LITERAL = {"constraint_loss": "reversed", "constraint_rule": "accuracy", "logit_bound": None, "logit_penalty": 0.0}


def test_default_trail_keeps_finite_logits_and_its_constraint_binds_outside_the_trivial_state():
    # Default (issue 29's sweep): reversed loss, accuracy rule, logit penalty 1e-3. These synthetic sets carry a
    # marker of their own, so the reversed term is unbounded by construction and only the penalty holds it
    # (measured: max |logit| 1,001 on the sets, rewards <= 6.5). The constraint binds: on for 77% of the steps,
    # and the sets' accuracy leaves 1/2 (mean gap 0.09), where the earlier default (accuracy rule, tanh bound 10)
    # sat on every step at exactly 1/2, the trivial state.
    result = stability_run(2000)
    assert result["logit_abs_max"] < 1e4 and result["reward_max"] < 25.0
    assert 0.3 < result["active_share"] < 0.99 and result["mean_accuracy_gap"] > 0.05
    trivial = stability_run(2000, **{**LITERAL, "logit_bound": 10.0})
    assert trivial["logit_abs_max"] <= 10.0 and trivial["active_share"] > 0.99
    assert trivial["mean_accuracy_gap"] < 0.05  # accuracy ~1/2 all along: the trivial state, not a binding one


@pytest.mark.slow  # in .ci/run's slow step: the fast suite stays under 10 min on 2 cores
def test_flipped_labels_trail_stays_bounded_without_a_logit_bound():
    # Measured: max |logit| 9.2 over 2,000 steps (the GAIL term alone still grows them like log t).
    result = stability_run(2000, **{**LITERAL, "constraint_loss": "flipped_labels"})
    assert result["logit_abs_max"] < 25.0
    assert result["reward_max"] < 25.0


@pytest.mark.slow  # in .ci/run's slow step: the fast suite stays under 10 min on 2 cores
def test_literal_reversed_trail_loss_diverges_on_the_same_data():
    # The paper's objective has no lower bound. Measured: max |logit| ~3e4 after 2,000 steps.
    result = stability_run(2000, **LITERAL)
    assert result["logit_abs_max"] > 1000.0


def test_batch_to_moves_nested_observations():
    space, action = pixel_spaces(24)
    batch = SyntheticPixels(space, action, 4, 1, 2).batch()
    moved = batch.to("cpu")
    assert isinstance(moved, Batch) and moved.size == 4
    assert moved.constraint_expert["pixels_front"].shape == (2, 24, 24, 3)


def test_constraint_media_are_the_constraining_sets_frames_with_their_scores():
    learner, data = pixel_setup(small_config("trail"))
    batch = data.batch()
    arrays = learner.constraint_media(batch, count=4)
    assert arrays is not None and str(arrays["kind"]) == "constraint_sets"
    camera = learner.discriminator.encoder.camera_keys[0]
    for side, observation in (("expert", batch.constraint_expert), ("agent", batch.constraint_agent)):
        np.testing.assert_array_equal(arrays[f"{side}_frames"], observation[camera][:4].numpy())
        head = {key: value[:4] for key, value in observation.items()}
        with torch.no_grad():
            expected = torch.sigmoid(learner.discriminator(head)).numpy()
        np.testing.assert_allclose(arrays[f"{side}_scores"], expected, rtol=1e-6)
    assert learner.constraint_media(pixel_setup(small_config("gail"))[1].batch()) is None  # GAIL has no sets


def test_the_learner_logs_the_share_of_critic_targets_off_the_support_and_the_support_clip_removes_it():
    # D4PGfD's reward 1 on every demo row, on a [-10, 10] support with discount 0.99: 1 + 0.99 * 10 > 10.
    shares = {}
    for clip in ("none", "support"):
        torch.manual_seed(0)
        learner, data = pixel_setup(small_config("d4pgfd", learner={"reward_clip": clip}))
        batch = dataclasses.replace(data.batch(), env_reward=data.batch().is_demo.float()[:, None])
        metrics = learner.step(batch).metrics
        shares[clip] = metrics["critic_target_clipped"]
        assert metrics["reward_step_max"] == 1.0  # the reward as the method gives it, before any clip
    assert 0.0 < shares["none"] < 1.0
    assert shares["support"] == 0.0 and metrics["reward_clipped"] == pytest.approx(0.25)  # the demo rows' rewards
    assert metrics["reward_max"] == pytest.approx(10 * (1 - 0.99))


def test_the_support_clip_applies_to_every_method_and_only_past_the_supports_reward_range():
    config = small_config("gail", learner={"reward_clip": "support", "v_min": 0.0, "v_max": 150.0, "discount": 0.95})
    assert reward_range(config) == pytest.approx((0.0, 7.5))
    learner, data = pixel_setup(config)
    with torch.no_grad():  # a D whose every logit is 20: reward softplus(20) ~ 20 per step, clipped to 7.5
        learner.discriminator.head[-1].weight.zero_()
        learner.discriminator.head[-1].bias.fill_(20.0)
    rewards, metrics = learner._rewards(data.batch())
    assert torch.allclose(rewards, torch.full_like(rewards, 7.5)) and metrics["reward_clipped"] == 1.0
    assert metrics["reward_step_max"] == pytest.approx(20.0, abs=1e-6)
