"""A vectorised sum tree: proportional sampling and batched priority updates without a Python loop per item."""

from __future__ import annotations

import numpy as np


class SumTree:
    """Priorities of `capacity` slots in a binary tree of partial sums (leaves padded to a power of two).

    `update` sets leaf priorities and recomputes their ancestors level by level; `sample` draws indices with
    probability priority / total by descending all draws through the tree at once. Priorities are taken as
    given (the sampler applies `alpha`); slots never written hold 0 and are never drawn.
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"SumTree capacity={capacity}: expected at least 1")
        self.capacity = int(capacity)
        self._leaves = 1 << max(0, (self.capacity - 1).bit_length())
        self._depth = self._leaves.bit_length() - 1
        self._tree = np.zeros(2 * self._leaves, dtype=np.float64)  # node k has children 2k, 2k+1; root is 1

    @property
    def total(self) -> float:
        """The sum of all priorities."""
        return float(self._tree[1])

    @property
    def priorities(self) -> np.ndarray:
        """A read-only view of the leaf priorities, slot order."""
        view = self._tree[self._leaves : self._leaves + self.capacity]
        view.flags.writeable = False
        return view

    def get(self, indices: np.ndarray) -> np.ndarray:
        return self._tree[self._leaves + np.asarray(indices, dtype=np.int64)]

    def update(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Set the priorities of `indices` (the last one wins for repeated indices); non-negative, finite."""
        indices = np.asarray(indices, dtype=np.int64).ravel()
        priorities = np.broadcast_to(np.asarray(priorities, dtype=np.float64).ravel(), indices.shape)
        if indices.size == 0:
            return
        if indices.min() < 0 or indices.max() >= self.capacity:
            raise IndexError(f"SumTree index out of range [0, {self.capacity}): {indices.min()}..{indices.max()}")
        if not np.all(np.isfinite(priorities)) or priorities.min() < 0:
            raise ValueError("SumTree priorities must be finite and non-negative")
        nodes = indices + self._leaves
        self._tree[nodes] = priorities  # fancy assignment: the last write of a repeated index wins
        for _ in range(self._depth):
            # Repeated parents are fine: every copy writes the same sum of the (already updated) children.
            nodes >>= 1
            self._tree[nodes] = self._tree[2 * nodes] + self._tree[2 * nodes + 1]

    def sample(self, batch_size: int, generator: np.random.Generator) -> np.ndarray:
        """`batch_size` slot indices, independently, with probability priority / total."""
        if self.total <= 0.0:
            raise ValueError("SumTree.sample: every priority is zero")
        indices = self._descend(generator.random(batch_size) * self.total)
        empty = np.take(self._tree, indices + self._leaves) <= 0.0
        while empty.any():  # a draw rounded onto an empty leaf at a subtree edge: draw it again (rare)
            indices[empty] = self._descend(generator.random(int(empty.sum())) * self.total)
            empty = np.take(self._tree, indices + self._leaves) <= 0.0
        return indices

    def _descend(self, mass: np.ndarray) -> np.ndarray:
        nodes = np.ones(len(mass), dtype=np.int64)
        for _ in range(self._depth):
            nodes *= 2
            left_mass = np.take(self._tree, nodes)
            right = mass >= left_mass
            mass -= left_mass * right
            nodes += right
        return nodes - self._leaves

    def state(self) -> np.ndarray:
        """Leaf priorities, for checkpoints."""
        return self._tree[self._leaves : self._leaves + self.capacity].copy()

    def load_state(self, priorities: np.ndarray) -> None:
        if priorities.shape != (self.capacity,):
            raise ValueError(f"SumTree state has shape {priorities.shape}, expected ({self.capacity},)")
        self._tree[:] = 0.0
        self._tree[self._leaves : self._leaves + self.capacity] = priorities
        for level in range(self._depth - 1, -1, -1):
            start, stop = 1 << level, 1 << (level + 1)
            self._tree[start:stop] = self._tree[2 * start : 2 * stop : 2] + self._tree[2 * start + 1 : 2 * stop : 2]
