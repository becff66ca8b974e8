"""Proportional sampling and batched priority updates in a fixed, small number of numpy calls per batch.

The sampler calls this twice per learner step (one draw, one update of the batch's priorities), right after
gathering several megabytes of frames: every numpy call then runs with cold caches and costs microseconds,
whatever its size. A binary tree needs about five calls per level for a draw and four for an update, 17
levels deep at 100k slots. This layout needs about a dozen calls for either, at any capacity.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

_BYTE_SUM = np.uint64(0x0101010101010101)


def _byte_sums(words: np.ndarray) -> np.ndarray:
    """How many bytes of each uint64 are 1, when each is 0 or 1: the product sums them into the top byte."""
    return ((words * _BYTE_SUM) >> np.uint64(56)).view(np.int64)


_count_ones = getattr(np, "bitwise_count", _byte_sums)  # numpy >= 2.0 counts the set bits (the same here) in one call


class Draw(NamedTuple):
    indices: np.ndarray  # [B] drawn slots
    priorities: np.ndarray  # [B] their priorities
    lowest: float  # the smallest of them (> 0)


class SumTree:
    """Priorities of `capacity` slots, sampled with probability priority / total.

    Slots are grouped in blocks of `block` (a power of two, at least 8). The tree keeps three levels: the
    leaf priorities; per block, the running (inclusive) sums of its leaves, the last one being the block's
    sum; and the running sum of the block sums, recomputed (one `cumsum`) on the first draw after an update.
    A draw finds its block with one `searchsorted` over the block running sums, then its leaf by counting
    how many of the block's first `block - 1` running sums lie at or below its remaining mass (one compare,
    counted eight lanes at a time), so the count never leaves the block whatever the rounding. An update
    writes the leaves and recomputes the running sums of the blocks it touched.

    Priorities are taken as given (the sampler applies `alpha`); slots never written hold 0 and are never
    drawn. The draw is the same function of the generator's uniforms as a binary sum tree's descent: leaf i
    is chosen when the sum of the priorities before it <= u * total < that sum + priority i (exactly equal
    results for priorities whose sums are exact, e.g. integers; `tests/replay/test_sum_tree.py` checks it
    against a reference binary tree).
    """

    def __init__(self, capacity: int, block: int = 16):
        if capacity < 1:
            raise ValueError(f"SumTree capacity={capacity}: expected at least 1")
        if block < 8 or block % 8 or block & (block - 1):
            raise ValueError(f"SumTree block={block}: expected a power of two, at least 8")
        self.capacity, self.block = int(capacity), int(block)
        self._shift = self.block.bit_length() - 1
        blocks = -(-self.capacity // self.block)
        self._leaves = np.zeros(blocks * self.block, np.float64)  # padded to whole blocks; the padding stays 0
        self._rows = self._leaves.reshape(blocks, self.block)
        self._running = np.zeros((blocks, self.block), np.float64)  # per block, inclusive running sums
        self._prefix = np.zeros(blocks + 1, np.float64)  # [0, running sum of the block sums]; stale if _dirty
        self._dirty = False
        self._below = np.zeros((0, self.block), bool)  # scratch for `_descend`; its last column stays False

    @property
    def total(self) -> float:
        """The sum of all priorities."""
        return float(self._cumulative()[-1])

    @property
    def priorities(self) -> np.ndarray:
        """A read-only view of the leaf priorities, slot order."""
        view = self._leaves[: self.capacity]
        view.flags.writeable = False
        return view

    def get(self, indices: np.ndarray) -> np.ndarray:
        return self._leaves[np.asarray(indices, dtype=np.int64)]

    def update(self, indices: np.ndarray, priorities: np.ndarray | float, *, checked: bool = True) -> None:
        """Set the priorities of `indices` (the last one wins for repeated indices); non-negative, finite.

        `checked=False` skips validating the input, for a caller that has already (the sampler's index).
        """
        indices = np.asarray(indices, dtype=np.int64).ravel()
        if indices.size == 0:
            return
        values = np.asarray(priorities, dtype=np.float64)
        if values.ndim:
            values = values.ravel()
            if values.shape != indices.shape:
                values = np.broadcast_to(values, indices.shape)
        if checked:
            low, high = indices.min(), indices.max()
            if low < 0 or high >= self.capacity:
                raise IndexError(f"SumTree index out of range [0, {self.capacity}): {low}..{high}")
            if not (values.min() >= 0.0 and values.max() < np.inf):  # NaN fails both
                raise ValueError("SumTree priorities must be finite and non-negative")
        self._leaves[indices] = values  # fancy assignment: the last write of a repeated index wins
        blocks = indices >> self._shift
        running = self._rows.take(blocks, axis=0)  # a repeated block is recomputed from the same leaves: harmless
        np.cumsum(running, axis=1, out=running)
        self._running[blocks] = running
        self._dirty = True

    def sample(self, batch_size: int, generator: np.random.Generator) -> np.ndarray:
        """`batch_size` slot indices, independently, with probability priority / total."""
        return self.draw(batch_size, generator).indices

    def draw(self, batch_size: int, generator: np.random.Generator) -> Draw:
        """`sample`, with the drawn slots' priorities and the smallest of them."""
        prefix = self._cumulative()
        total = prefix[-1]
        if not total > 0.0:
            raise ValueError("SumTree.sample: every priority is zero")
        # total * u for the generator's uniforms u in [0, 1): below total, as the product is rounded to nearest.
        indices = self._descend(generator.uniform(0.0, total, batch_size), prefix)
        drawn = self._leaves[indices]
        lowest = drawn.min()
        while lowest <= 0.0:  # a draw rounded onto an empty leaf at a block edge: draw it again (rare)
            empty = drawn <= 0.0
            indices[empty] = self._descend(generator.uniform(0.0, total, int(empty.sum())), prefix)
            drawn = self._leaves[indices]
            lowest = drawn.min()
        return Draw(indices, drawn, float(lowest))

    def _descend(self, mass: np.ndarray, prefix: np.ndarray) -> np.ndarray:
        """The leaf of each mass in [0, total); `mass` is overwritten."""
        # Block j holds mass m when prefix[j] <= m < prefix[j + 1]; a mass below total never passes the last
        # non-empty block, because the prefix's trailing entries equal total.
        block = prefix[1:].searchsorted(mass, "right")
        mass -= prefix[block]
        if len(self._below) < len(mass):
            self._below = np.zeros((len(mass), self.block), bool)
        below = self._below[: len(mass)]  # [B, block]: the leaves wholly before the mass (never the last one)
        np.less_equal(self._running.take(block, axis=0)[:, :-1], mass[:, None], out=below[:, :-1])
        words = below.view(np.uint64)  # eight 0/1 bytes per word
        counts = _count_ones(words)
        block <<= self._shift
        if counts.shape[1] == 1:
            block += counts[:, 0]
        else:  # a reduction along a short axis costs more than adding the columns
            for word in range(counts.shape[1]):
                block += counts[:, word]
        return block

    def _cumulative(self) -> np.ndarray:
        if self._dirty:
            np.cumsum(self._running[:, -1], out=self._prefix[1:])
            self._dirty = False
        return self._prefix

    def state(self) -> np.ndarray:
        """Leaf priorities, for checkpoints."""
        return self._leaves[: self.capacity].copy()

    def load_state(self, priorities: np.ndarray) -> None:
        if priorities.shape != (self.capacity,):
            raise ValueError(f"SumTree state has shape {priorities.shape}, expected ({self.capacity},)")
        self._leaves[:] = 0.0
        self._leaves[: self.capacity] = priorities
        np.cumsum(self._rows, axis=1, out=self._running)
        self._dirty = True
