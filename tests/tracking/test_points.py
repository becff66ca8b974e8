"""A metrics row as a tracker takes it: its series, the series' own step, and every scalar under its name."""

from __future__ import annotations

from trail.tracking.points import flat_config, point_of


def test_each_role_is_put_at_its_own_step_and_keeps_every_scalar():
    learner = point_of({"time": 5.0, "role": "learner", "learner_step": 30, "actor_steps": 900, "critic_loss": 0.5,
                        "constraint_active": True, "media": "media/x.npz"})  # fmt: skip
    assert (learner.series, learner.step_key, learner.step) == ("learner", "learner_step", 30)
    assert learner.media == "media/x.npz"
    assert learner.values == {"actor_steps": 900.0, "critic_loss": 0.5, "constraint_active": 1.0}
    actor = point_of({"time": 6.0, "role": "actor", "actor_id": 3, "actor_steps": 120, "learner_step": 30,
                      "episodes": 2, "stop_steps": [11, 12]})  # fmt: skip
    assert (actor.series, actor.role, actor.step_key, actor.step) == ("actor-3", "actor", "actor_steps", 120)
    assert actor.values == {"learner_step": 30.0, "episodes": 2.0}  # the id and the list are not scalars
    evaluator = point_of({"time": 7.0, "role": "evaluator", "learner_step": 40, "eval_success": 0.25})
    assert (evaluator.series, evaluator.step, evaluator.values) == ("evaluator", 40, {"eval_success": 0.25})


def test_a_row_without_a_role_a_time_or_a_step_is_not_a_point():
    assert point_of({"time": 1.0, "learner_step": 3, "x": 1.0}) is None
    assert point_of({"role": "learner", "learner_step": 3}) is None
    assert point_of({"time": 1.0, "role": "learner", "x": 1.0}) is None
    assert point_of({"time": 1.0, "role": "eval-cli", "actor_steps": 8, "x": 2.0}).step == 8  # another role's step


def test_a_nested_config_flattens_to_dotted_scalars():
    flat = flat_config({"learner": {"batch_size": 32, "sizes": [64, 64], "seed": None}, "env": {"variant": {}}})
    assert flat == {"learner.batch_size": 32, "learner.sizes": "[64, 64]", "learner.seed": None, "env.variant": "{}"}
