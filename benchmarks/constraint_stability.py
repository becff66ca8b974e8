"""Which way of applying TRAIL's constraint stays bounded and ignores a spurious feature?

Runs the spurious-feature check (trail.learner.diagnostics) for GAIL and several TRAIL variants and
prints, per variant: the largest |logit| seen, the mean gap |accuracy - 1/2| on the constraining sets
(for GAIL, which has none, on its expert/agent batch), the final mean reward, and the probe scores: D on
an agent frame that reached the goal, on an expert frame that only carries the spurious bit, and on a
plain agent frame. Usage: python benchmarks/constraint_stability.py [--steps 2000]
"""

from __future__ import annotations

import argparse
import time

import torch

from trail.config import validate_config
from trail.learner.diagnostics import spurious_feature_run

# Every TRAIL variant states its whole constraint on top of the paper's literal form.
_LITERAL = {"constraint_loss": "reversed", "constraint_rule": "accuracy", "logit_bound": None, "logit_penalty": 0.0}
_TRAIL_VARIANTS: dict[str, dict] = {
    "trail reversed (paper)": {},
    "trail reversed + logit_bound 10 (default until 12-16)": {"logit_bound": 10.0},
    "trail flipped_labels": {"constraint_loss": "flipped_labels"},
    "trail flipped_labels + logit_bound 10": {"constraint_loss": "flipped_labels", "logit_bound": 10.0},
    "trail flipped_labels + gradient_penalty 1": {"constraint_loss": "flipped_labels", "gradient_penalty": 1.0},
    "trail reversed + logit_penalty 1e-3 (default)": {"logit_penalty": 1e-3},
    "trail reversed, score_gap rule + logit_bound 10": {"constraint_rule": "score_gap", "logit_bound": 10.0},
    "trail reversed, score_gap rule + logit_penalty 1e-3 (until 12-21)": {
        "constraint_rule": "score_gap",
        "logit_penalty": 1e-3,
    },
}
VARIANTS: dict[str, dict] = {
    # GAIL as the experiments run it (configs/gail.yaml): the same discriminator defaults as every method.
    "gail": {"learner": {"method": "gail"}},
    **{name: {"discriminator": {**_LITERAL, **change}} for name, change in _TRAIL_VARIANTS.items()},
}


def config_for(variant: dict):
    data = {
        "learner": {
            "method": "trail",
            "device": "cpu",
            "batch_size": 32,
            "learning_rate": 1e-3,
            "policy_hidden_sizes": [64, 64],
            "critic_hidden_sizes": [64, 64],
            "v_min": -10.0,
            "v_max": 10.0,
            "reward_clip": "none",  # the reward column shows what D pays, not what that small support holds
        },
        "discriminator": {"learning_rate": 1e-3, "augment": {"enabled": False}},
        "replay": {"constraint_batch_size": 16},
    }
    for section, values in variant.items():
        data[section] = {**data.get(section, {}), **values}
    return validate_config(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{args.steps} learner steps, {args.seeds} seeds, features (8-d), batch 32 (8 demos), constraint sets 16")
    header = (
        f"{'variant':62} {'max|logit|':>11} {'acc gap':>8} {'reward':>8} {'D(goal)':>8} {'D(bit)':>8} {'D(agent)':>8}"
    )
    for goal_fraction in (0.0, 0.5):
        print(f"\ngoal_fraction = {goal_fraction} (share of expert frames showing the task-relevant goal cue)")
        print(header)
        for name, variant in VARIANTS.items():
            start = time.monotonic()
            runs = [spurious_feature_run(config_for(variant), args.steps, goal_fraction, s) for s in range(args.seeds)]

            def mean(key: str, runs=runs) -> float:
                return sum(run.get(key, float("nan")) for run in runs) / len(runs)

            print(
                f"{name:62} {max(r['logit_abs_max'] for r in runs):11.4g} {mean('mean_accuracy_gap'):8.3f}"
                f" {mean('reward_mean'):8.3g} {mean('probe_goal_score'):8.3f} {mean('probe_bit_score'):8.3f}"
                f" {mean('probe_agent_score'):8.3f}"
                f"   ({time.monotonic() - start:.0f}s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
