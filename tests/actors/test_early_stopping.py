"""AES: the adaptive rule against a brute-force median, the fixed rule, and the config factory."""

from __future__ import annotations

import numpy as np
import pytest

from trail.actors.early_stopping import (
    AdaptiveEarlyStopping,
    FixedEarlyStopping,
    NoEarlyStopping,
    early_stopping,
)
from trail.sections import ActorConfig


def brute_force_stop_step(scores: np.ndarray, patience: int) -> int | None:
    streak = 0
    for t in range(len(scores)):
        streak = streak + 1 if scores[t] > np.median(scores[: t + 1]) else 0
        if streak >= patience:
            return t
    return None


@pytest.mark.parametrize("seed", range(20))
def test_adaptive_matches_the_definition(seed):
    rng = np.random.default_rng(seed)
    # Scores that drift upwards at a random point, like D(s) once the agent starts to look like the expert.
    scores = np.concatenate([rng.random(rng.integers(5, 60)), 0.5 + rng.random(100)]).round(2)  # ties happen
    rule = AdaptiveEarlyStopping(patience=10)
    stopped = next((t for t, s in enumerate(scores) if rule.step(s)), None)
    assert stopped == brute_force_stop_step(scores, 10)


def test_adaptive_needs_strictly_above_and_consecutive_steps():
    rule = AdaptiveEarlyStopping(patience=3)
    assert [rule.step(s) for s in [0.5, 0.5, 0.5, 0.5]] == [False] * 4  # equal to the median: never above
    rule.reset()
    assert [rule.step(s) for s in [0.1, 0.9, 0.95, 0.0, 0.99, 0.99, 0.999]] == [False] * 6 + [True]
    rule.reset()  # a new episode forgets the old scores
    assert rule.step(0.0) is False and rule.median == 0.0


def test_fixed_and_none_and_factory():
    fixed = FixedEarlyStopping(3)
    assert [fixed.step(0.0) for _ in range(3)] == [False, False, True]
    fixed.reset()
    assert fixed.step(1.0) is False
    assert not any(NoEarlyStopping().step(1.0) for _ in range(500))
    assert isinstance(early_stopping(ActorConfig(early_stopping="adaptive", patience=4)), AdaptiveEarlyStopping)
    assert early_stopping(ActorConfig(early_stopping="fixed", fixed_stop_step=7)).stop_step == 7
    assert isinstance(early_stopping(ActorConfig(early_stopping="none")), NoEarlyStopping)
    with pytest.raises(ValueError, match="patience=0"):
        AdaptiveEarlyStopping(0)
