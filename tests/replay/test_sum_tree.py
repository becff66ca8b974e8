"""SumTree: proportional sampling matches priority / total; zero slots never drawn; updates take effect."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from trail.replay import SumTree


def _chi_square_p(tree: SumTree, priorities: np.ndarray, draws: int, seed: int) -> float:
    counts = np.bincount(tree.sample(draws, np.random.default_rng(seed)), minlength=len(priorities))
    live = priorities > 0
    expected = draws * priorities[live] / priorities.sum()
    assert counts[~live].sum() == 0  # slots with priority 0 are never drawn
    return float(stats.chisquare(counts[live], expected).pvalue)


@pytest.mark.parametrize("capacity", [1, 7, 100, 1000])  # powers of two are not required
def test_samples_follow_priorities(capacity):
    rng = np.random.default_rng(capacity)
    priorities = rng.gamma(0.5, size=capacity)
    priorities[rng.random(capacity) < 0.3] = 0.0
    if priorities.sum() == 0:
        priorities[0] = 1.0
    tree = SumTree(capacity)
    tree.update(np.arange(capacity), priorities)
    assert tree.total == pytest.approx(priorities.sum())
    if priorities.astype(bool).sum() > 1:
        assert _chi_square_p(tree, priorities, 200_000, 0) > 1e-3


def test_a_skewed_distribution_is_not_mistaken_for_uniform():
    priorities = np.linspace(1.0, 2.0, 50)
    tree = SumTree(50)
    tree.update(np.arange(50), priorities)
    counts = np.bincount(tree.sample(200_000, np.random.default_rng(1)), minlength=50)
    uniform_p = stats.chisquare(counts).pvalue
    assert uniform_p < 1e-6 and _chi_square_p(tree, priorities, 200_000, 2) > 1e-3


def test_updates_change_the_distribution_and_unwritten_slots_stay_empty():
    tree = SumTree(10)
    tree.update(np.array([2, 5]), np.array([1.0, 3.0]))
    draws = tree.sample(40_000, np.random.default_rng(0))
    assert set(np.unique(draws)) == {2, 5}
    assert np.mean(draws == 5) == pytest.approx(0.75, abs=0.01)
    tree.update(np.array([5, 7]), np.array([0.0, 1.0]))
    draws = tree.sample(40_000, np.random.default_rng(1))
    assert set(np.unique(draws)) == {2, 7} and tree.total == pytest.approx(2.0)
    tree.update(np.array([3, 3]), np.array([5.0, 9.0]))  # the last value of a repeated index wins
    assert tree.get(np.array([3]))[0] == 9.0 and tree.total == pytest.approx(11.0)


def test_state_round_trip_and_bad_input():
    tree = SumTree(13)
    tree.update(np.arange(13), np.arange(13.0))
    copy = SumTree(13)
    copy.load_state(tree.state())
    assert copy.total == tree.total
    np.testing.assert_array_equal(
        copy.sample(100, np.random.default_rng(3)), tree.sample(100, np.random.default_rng(3))
    )
    with pytest.raises(IndexError):
        tree.update(np.array([13]), np.array([1.0]))
    with pytest.raises(ValueError):
        tree.update(np.array([0]), np.array([-1.0]))
    with pytest.raises(ValueError, match="every priority is zero"):
        SumTree(4).sample(1, np.random.default_rng(0))
