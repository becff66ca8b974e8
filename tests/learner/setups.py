"""Helpers of the learner tests: a small pixel config and a learner with synthetic batches for it.

A module of its own (no test in it, no skip), so the learner, compile and parameter tests share it.
"""

from __future__ import annotations

from trail.config import Config, constraint_set_size, demo_rows, validate_config
from trail.learner import Learner
from trail.synthetic import SyntheticPixels, pixel_spaces


def small_config(method: str = "gail", **sections: dict) -> Config:
    data = {
        "env": {"image_size": 24},
        "learner": {
            "method": method,
            "device": "cpu",
            "batch_size": 32,
            "learning_rate": 1e-3,
            "encoder_channels": [8, 16, 16],
            "policy_hidden_sizes": [64, 64],
            "critic_hidden_sizes": [64, 64],
            "v_min": -10.0,
            "v_max": 10.0,
            # That support at discount 0.99 holds per-step rewards up to 0.1: these tests check rewards as each
            # method makes them (tests/learner/test_learner.py tests the support clip on its own).
            "reward_clip": "none",
        },
        "discriminator": {"encoder_channels": [8, 16, 16], "input_size": 24, "learning_rate": 1e-3},
        "replay": {"constraint_batch_size": 8},
    }
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    return validate_config(data)


def pixel_setup(config: Config) -> tuple[Learner, SyntheticPixels]:
    space, action = pixel_spaces(config.env.image_size)
    learner = Learner(config, space, action)
    constraint = constraint_set_size(config)
    return learner, SyntheticPixels(space, action, config.learner.batch_size, demo_rows(config), constraint, seed=3)
