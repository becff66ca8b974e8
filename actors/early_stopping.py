"""Actor early stopping (AES, paper section 5): end an episode once the discriminator says it has gone on enough.

`AdaptiveEarlyStopping` restarts when D(s) has been strictly above the median of the episode's scores so
far (current step included) for `patience` consecutive steps; `FixedEarlyStopping` ends every episode
after a fixed number of steps (supplementary E); `NoEarlyStopping` never does.
"""

from __future__ import annotations

import bisect
from typing import Protocol

from trail.sections import ActorConfig


class EarlyStopping(Protocol):
    def reset(self) -> None: ...

    def step(self, score: float) -> bool:
        """Record this step's discriminator score; True ends the episode after this step."""
        ...


class AdaptiveEarlyStopping:
    """Stop after `patience` consecutive scores strictly above the episode's running median."""

    def __init__(self, patience: int = 10):
        if patience < 1:
            raise ValueError(f"patience={patience}: expected at least 1")
        self.patience = patience
        self.reset()

    def reset(self) -> None:
        self._sorted: list[float] = []
        self._streak = 0

    @property
    def median(self) -> float:
        scores, n = self._sorted, len(self._sorted)
        if not n:
            raise ValueError("no scores yet this episode")
        return scores[n // 2] if n % 2 else 0.5 * (scores[n // 2 - 1] + scores[n // 2])

    def step(self, score: float) -> bool:
        bisect.insort(self._sorted, float(score))
        self._streak = self._streak + 1 if score > self.median else 0
        return self._streak >= self.patience


class FixedEarlyStopping:
    """Stop every episode after `stop_step` steps."""

    def __init__(self, stop_step: int):
        if stop_step < 1:
            raise ValueError(f"stop_step={stop_step}: expected at least 1")
        self.stop_step = stop_step
        self.reset()

    def reset(self) -> None:
        self._steps = 0

    def step(self, score: float) -> bool:
        self._steps += 1
        return self._steps >= self.stop_step


class NoEarlyStopping:
    def reset(self) -> None:
        return None

    def step(self, score: float) -> bool:
        return False


def early_stopping(config: ActorConfig) -> EarlyStopping:
    """The rule `actor.early_stopping` names, with its `patience` or `fixed_stop_step`."""
    if config.early_stopping == "adaptive":
        return AdaptiveEarlyStopping(config.patience)
    if config.early_stopping == "fixed":
        return FixedEarlyStopping(config.fixed_stop_step)
    return NoEarlyStopping()
