"""The learner: discriminator, D4PG critic and policy updates (installed as ``trail.learner``)."""

from trail.learner.learner import Learner, ParamsBundle, StepResult

__all__ = ["Learner", "ParamsBundle", "StepResult"]
