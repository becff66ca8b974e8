"""SumTree: proportional sampling matches priority / total; zero slots never drawn; updates take effect; the
draws equal those of the binary tree it replaced for the same uniforms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from trail.replay import SumTree, sum_tree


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


class ReferenceSumTree:
    """The binary sum tree `SumTree` replaced: one leaf per slot, a root-to-leaf descent per draw. Slow and obvious."""

    def __init__(self, capacity: int):
        self.leaves = 1 << max(0, (capacity - 1).bit_length())
        self.tree = np.zeros(2 * self.leaves)

    def update(self, indices, priorities) -> None:
        for index, priority in zip(np.ravel(indices), np.broadcast_to(priorities, np.shape(indices)), strict=True):
            node = self.leaves + int(index)
            self.tree[node] = priority
            while node > 1:
                node //= 2
                self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def sample(self, batch_size: int, generator: np.random.Generator) -> np.ndarray:
        """Draws with `SumTree.sample`'s uniforms: one `uniform(0, total)` per slot, again for empty leaves."""
        drawn = np.array([self._descend(m) for m in generator.uniform(0.0, self.tree[1], batch_size)], np.int64)
        empty = self.tree[self.leaves + drawn] <= 0.0
        while empty.any():
            drawn[empty] = [self._descend(m) for m in generator.uniform(0.0, self.tree[1], int(empty.sum()))]
            empty = self.tree[self.leaves + drawn] <= 0.0
        return drawn

    def _descend(self, mass: float) -> int:
        node = 1
        while node < self.leaves:
            if mass >= self.tree[2 * node]:
                mass -= self.tree[2 * node]
                node = 2 * node + 1
            else:
                node = 2 * node
        return node - self.leaves


@pytest.mark.parametrize("block", [8, 16, 32])
@pytest.mark.parametrize("capacity", [1, 7, 16, 17, 100, 1000, 4099])
def test_draws_equal_the_binary_trees_for_the_same_uniforms(capacity, block):
    # Integer priorities make every partial sum exact, so both trees must pick exactly the same leaves; zeros
    # (whole empty blocks, a block's last leaf, trailing slots) must never be drawn by either.
    rng = np.random.default_rng(capacity * block)
    tree, reference = SumTree(capacity, block=block), ReferenceSumTree(capacity)
    for step in range(4):  # whole updates, then partial ones with repeated indices
        indices = np.arange(capacity) if step == 0 else rng.integers(0, capacity, 3 * capacity)
        priorities = rng.integers(0, 6, len(indices)).astype(np.float64)
        priorities[rng.random(len(indices)) < 0.3] = 0.0
        if step == 0:
            priorities[0] = 1.0  # never all zero
        tree.update(indices, priorities)
        reference.update(indices, priorities)
        np.testing.assert_array_equal(tree.priorities, reference.tree[reference.leaves :][:capacity])
        assert tree.total == reference.tree[1]
        if tree.total == 0:
            continue
        ours = tree.sample(5000, np.random.default_rng(step))
        np.testing.assert_array_equal(ours, reference.sample(5000, np.random.default_rng(step)))


def test_draw_returns_the_drawn_priorities_and_the_smallest():
    tree = SumTree(300)
    tree.update(np.arange(300), np.random.default_rng(0).gamma(0.3, size=300))
    indices, priorities, lowest = tree.draw(1000, np.random.default_rng(1))
    np.testing.assert_array_equal(priorities, tree.get(indices))
    assert lowest == priorities.min() > 0


def test_counting_without_bitwise_count_gives_the_same_draws(monkeypatch):
    # numpy < 2.0 has no bitwise_count: the byte-sum fallback must count exactly the same.
    words = np.random.default_rng(0).integers(0, 2, (500, 16)).astype(bool).view(np.uint64)
    np.testing.assert_array_equal(sum_tree._byte_sums(words), np.bitwise_count(words))
    tree = SumTree(1000)
    tree.update(np.arange(1000), np.random.default_rng(2).random(1000))
    expected = tree.sample(20_000, np.random.default_rng(3))
    monkeypatch.setattr(sum_tree, "_count_ones", sum_tree._byte_sums)
    np.testing.assert_array_equal(tree.sample(20_000, np.random.default_rng(3)), expected)


def test_unchecked_updates_equal_checked_ones_and_bad_blocks_are_refused():
    checked, unchecked = SumTree(50), SumTree(50)
    indices, priorities = np.array([3, 7, 3, 49]), np.array([1.0, 2.0, 4.0, 0.5])
    checked.update(indices, priorities)
    unchecked.update(indices, priorities, checked=False)
    np.testing.assert_array_equal(checked.priorities, unchecked.priorities)
    assert checked.total == unchecked.total == 6.5
    with pytest.raises(ValueError, match="SumTree priorities"):
        checked.update(np.array([1]), np.array([np.nan]))
    for block in (4, 12, 24):
        with pytest.raises(ValueError, match="block"):
            SumTree(10, block=block)
