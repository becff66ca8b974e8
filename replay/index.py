"""The sampler's view of one storage: which slots are sampleable transitions, their links and priorities.

Only the sampling process keeps this state, so the priority trees need no locks. `refresh` catches up
with the storage: it forgets slots that writers have since reserved for overwriting (FIFO eviction),
links each newly committed chunk to the previous chunk of its episode, and makes a transition
sampleable once every frame its N-step target needs has been committed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from trail.replay.storage import FINAL, FRAME, EpisodeStorage
from trail.replay.sum_tree import Draw, SumTree

PRIORITY_EPSILON = 1e-6  # keeps a transition with zero TD error sampleable
# Columns of `TableIndex.record`. BOOTSTRAP is k, the steps to the bootstrap state s_{t+k} (k <= N), or 0 when
# the episode terminated within the window: the bootstrap discount is gamma^k, or 0.
READY_POSITION, NEXT, BOOTSTRAP = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class Chain:
    """N-step structure of sampled transitions: which slots hold s_{t+1..t+n} and how to discount them."""

    reward_slots: np.ndarray  # [B, N] slots of s_{t+1}, ..., s_{t+N} (the final frame repeated past the end)
    bootstrap: np.ndarray  # [B] slot of the bootstrap state s_{t+k}, k <= N
    reward_discount: np.ndarray  # [B, N] gamma^j while inside the episode, else 0
    env_reward: np.ndarray  # [B, N]
    discount: np.ndarray  # [B] gamma^k, 0 if the episode terminated within the N steps


class TableIndex:
    """Priorities (`alpha` applied) over the ready transitions of `storage`, plus its early-frame set and,
    with `uniform`, weight 1 on every committed frame (for D's rows, drawn without priority: an episode's final
    frame, where actor early stopping cut it, included, though it starts no transition). With `ordinary`, also
    weight 1 on every committed frame past the early ones: D's ordinary rows when the early frames are TRAIL's
    constraining set, which the paper scores by the constraint term alone."""

    def __init__(self, storage: EpisodeStorage, n_step: int, early_frames: int, alpha: float, uniform: bool = False,
                 ordinary: bool = False):  # fmt: skip
        capacity = storage.capacity
        self.storage, self.n_step, self.early_frames, self.alpha = storage, n_step, early_frames, alpha
        # One row per slot, so a sampled batch's bookkeeping is one gather: the frame's absolute position while
        # the slot is a ready transition (else -1), the slot of the next frame of the same episode (else -1),
        # and the bootstrap code of its N-step window (`BOOTSTRAP`).
        self.record = np.full((capacity, 3), -1, np.int64)
        self.next = self.record[:, NEXT]
        self.position = np.full(capacity, -1, np.int64)  # absolute position of the frame a slot holds now
        self.ready = np.zeros(capacity, bool)
        self.priorities = SumTree(capacity)
        self.early = SumTree(capacity)  # weight 1 on the first `early_frames` frames of every episode
        self.uniform = SumTree(capacity) if uniform else None
        self.ordinary = SumTree(capacity) if ordinary else None
        self._ordinary_stale = False  # rebuilt at the next refresh after a load_state (once the frames are back)
        self.max_priority = 1.0
        self._size = 0  # ready slots, kept as a count: summing `ready` per batch costs more than the tree
        self._seen_counters: tuple[int, int] | None = None
        self.commits_seen = 0
        self.alive_from = 0  # absolute positions below this are evicted
        self._open: dict[int, tuple[int, int]] = {}  # episode -> (last slot, its position) while it continues
        self._pending: dict[int, np.ndarray] = {}  # episode -> transition slots waiting for later frames
        self._discounts: dict[float, np.ndarray] = {}
        self.loads = 0  # `load_state` calls: keys drawn before one are not `fresh`

    @property
    def size(self) -> int:
        """Sampleable transitions."""
        return self._size

    @property
    def early_size(self) -> int:
        return round(self.early.total)

    # ---- catching up with writers ---------------------------------------------------------------------------
    def refresh(self) -> None:
        if self._ordinary_stale and self.ordinary is not None:
            live = self.position >= 0
            self.ordinary.load_state((live & (self.storage.arrays["step"] >= self.early_frames)).astype(np.float64))
            self._ordinary_stale = False
        counters = self.storage.counters()
        if counters == self._seen_counters:  # nothing reserved or committed since the last refresh
            return
        self._evict(counters[0])
        rows, self.commits_seen = self.storage.commits_since(self.commits_seen)
        for start, frames in rows:
            if start >= self.alive_from:
                self._add_chunk(int(start), int(frames))
        self._seen_counters = self.storage.counters()
        self._evict(self._seen_counters[0])  # chunks overwritten while we read them are dropped again

    def _evict(self, reserved: int) -> None:
        alive_from = max(self.alive_from, reserved - self.storage.capacity)
        if alive_from <= self.alive_from:
            return
        count = min(alive_from - self.alive_from, self.storage.capacity)
        slots = (self.alive_from + np.arange(count)) % self.storage.capacity
        self.alive_from = alive_from
        slots = slots[self.position[slots] >= 0]
        self._size -= int(np.count_nonzero(self.ready[slots]))
        self.position[slots] = -1
        self.record[slots, : NEXT + 1] = -1  # not ready, no next frame
        self.ready[slots] = False
        self.priorities.update(slots, 0.0)
        self.early.update(slots, 0.0)
        if self.uniform is not None:
            self.uniform.update(slots, 0.0)
        if self.ordinary is not None:
            self.ordinary.update(slots, 0.0)

    def _add_chunk(self, start: int, frames: int) -> None:
        arrays = self.storage.arrays
        first = start % self.storage.capacity
        slots = np.arange(first, first + frames)
        self.position[slots] = start + np.arange(frames)
        self.next[slots[:-1]] = slots[1:]
        self.next[slots[-1]] = -1
        episode = int(arrays["episode"][first])
        previous = self._open.pop(episode, None)
        if previous is not None and self.position[previous[0]] == previous[1]:
            self.next[previous[0]] = first
        kind = arrays["kind"][slots]
        if kind[-1] != FINAL:
            self._open[episode] = (int(slots[-1]), start + frames - 1)
        is_early = arrays["step"][slots] < self.early_frames
        self.early.update(slots[is_early], 1.0)
        if self.uniform is not None:
            self.uniform.update(slots, 1.0)
        if self.ordinary is not None:
            self.ordinary.update(slots[~is_early], 1.0)
        waiting = self._pending.pop(episode, np.empty(0, np.int64))
        # A waiting slot may have been overwritten since (by another episode, or by this one's later frames):
        # only still-live, not-yet-ready slots of this episode wait on, each once, or `_size` would drift.
        live = (self.position[waiting] >= 0) & (arrays["episode"][waiting] == episode) & ~self.ready[waiting]
        candidates = np.unique(np.concatenate([waiting[live], slots[kind == FRAME]]))
        complete = self._complete(candidates)
        newly = candidates[complete]
        self.ready[newly] = True
        self.record[newly, READY_POSITION] = self.position[newly]
        self.record[newly, BOOTSTRAP] = self._bootstrap_codes(newly)
        self._size += len(newly)
        self.priorities.update(newly, self.max_priority)
        if (~complete).any():
            self._pending[episode] = candidates[~complete]

    def _complete(self, slots: np.ndarray) -> np.ndarray:
        """Whether every frame of each transition's N-step window is linked (or the episode ended first)."""
        kind = self.storage.arrays["kind"]
        ok = np.ones(len(slots), bool)
        current = slots
        for _ in range(self.n_step):
            moving = kind[current] == FRAME
            following = self.next[current]
            ok &= ~moving | (following >= 0)
            current = np.where(moving & (following >= 0), following, current)
        return ok

    def _bootstrap_codes(self, slots: np.ndarray) -> np.ndarray:
        """`BOOTSTRAP` of ready transitions: their windows are complete, so this never changes while they live."""
        kind, terminated = self.storage.arrays["kind"], self.storage.arrays["terminated"]
        steps = np.zeros(len(slots), np.int64)
        current = slots
        for _ in range(self.n_step):
            moving = kind[current] == FRAME
            steps += moving
            current = np.where(moving, self.next[current], current)
        ended = (kind[current] == FINAL) & terminated[current]
        return np.where(ended, 0, steps)

    # ---- sampling -------------------------------------------------------------------------------------------
    def sample(self, count: int, generator: np.random.Generator) -> Draw:
        """`count` ready slots drawn by priority, with their priorities (`alpha` applied): P(i) is that over
        `priorities.total`."""
        return self.priorities.draw(count, generator)

    def sample_early(self, count: int, generator: np.random.Generator) -> np.ndarray:
        """`count` slots drawn uniformly from the first `early_frames` frames of the stored episodes."""
        return self.early.sample(count, generator)

    def sample_uniform(self, count: int, generator: np.random.Generator) -> np.ndarray:
        """`count` committed frames' slots drawn uniformly (needs an index built with `uniform`)."""
        if self.uniform is None:
            raise ValueError("this TableIndex keeps no uniform tree: build it with uniform=True")
        return self.uniform.sample(count, generator)

    def sample_ordinary(self, count: int, generator: np.random.Generator) -> np.ndarray:
        """`count` committed frames' slots drawn uniformly from those past the first `early_frames` of their
        episode (needs an index built with `ordinary`)."""
        if self.ordinary is None:
            raise ValueError("this TableIndex keeps no ordinary-frame tree: build it with ordinary=True")
        return self.ordinary.sample(count, generator)

    def update(self, slots: np.ndarray, positions: np.ndarray, priorities: np.ndarray, fresh: bool = False) -> None:
        """New priorities (|TD| or loss values, before `alpha`) for slots that still hold the sampled frames.

        `fresh`: the slots and positions were sampled from this index's current state (no `load_state` since).
        Eviction is FIFO by position, so then every slot still holds its frame when the oldest position is
        still alive, and no slot needs looking up.
        """
        slots = np.asarray(slots, np.int64)
        if not slots.size:
            return
        values = np.abs(np.asarray(priorities, np.float64))
        if not (fresh and positions.min() >= self.alive_from):
            if slots.min() < 0:
                raise IndexError(f"priority update for slot {slots.min()}: slots are non-negative")
            keep = self.record.take(slots, 0)[:, READY_POSITION] == positions  # -1 once evicted, or a later frame's
            if not keep.all():
                if not keep.any():
                    return
                slots, values = slots[keep], values[keep]
        values += PRIORITY_EPSILON
        values **= self.alpha
        high = float(values.max())
        if not high < np.inf:  # NaN or inf: every value is >= PRIORITY_EPSILON ** alpha > 0 otherwise
            raise ValueError(f"priorities must be finite, got {high}")
        self.priorities.update(slots, values, checked=False)
        self.max_priority = max(self.max_priority, high)

    def discounts(self, discount: float) -> np.ndarray:
        """gamma^k by `BOOTSTRAP` code k (float32; code 0, a terminated window, gives 0). Read-only, cached."""
        table = self._discounts.get(discount)
        if table is None:
            table = np.array([0.0, *(discount**k for k in range(1, self.n_step + 1))], np.float32)
            table.flags.writeable = False
            self._discounts[discount] = table
        return table

    def chain(self, slots: np.ndarray, discount: float) -> Chain:
        """The N-step window of each sampled transition (slots must be ready). The sampler's 1-step batches read
        the same window from `record` instead (one gather)."""
        arrays, n = self.storage.arrays, self.n_step
        kind, reward, terminated = arrays["kind"], arrays["reward"], arrays["terminated"]
        reward_slots = np.empty((len(slots), n), np.int64)
        reward_discount = np.zeros((len(slots), n), np.float32)
        env_reward = np.zeros((len(slots), n), np.float32)
        bootstrap_discount = np.ones(len(slots), np.float32)
        current = slots
        for j in range(n):
            moving = kind[current] == FRAME
            reward_discount[:, j] = np.where(moving, discount**j, 0.0)
            env_reward[:, j] = np.where(moving, reward[current], 0.0)
            current = np.where(moving, self.next[current], current)
            bootstrap_discount = np.where(moving, bootstrap_discount * discount, bootstrap_discount)
            reward_slots[:, j] = current
        ended = (kind[current] == FINAL) & terminated[current]
        return Chain(reward_slots, current, reward_discount, env_reward, np.where(ended, 0.0, bootstrap_discount))

    # ---- checkpoints ----------------------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        open_items = np.array([(e, s, p) for e, (s, p) in self._open.items()], np.int64).reshape(-1, 3)
        pending_episodes = np.array([e for e, v in self._pending.items() for _ in v], np.int64)
        pending_slots = np.concatenate([*self._pending.values(), np.empty(0, np.int64)])
        scalars = np.array([self.commits_seen, self.alive_from], np.int64)
        return {
            "next": self.next.copy(), "position": self.position, "ready": self.ready, "scalars": scalars,
            "priorities": self.priorities.state(), "early": self.early.state(),
            "max_priority": np.array(self.max_priority), "open": open_items,
            "pending_episodes": pending_episodes, "pending_slots": pending_slots,
        }  # fmt: skip

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self.loads += 1
        self.next[:], self.position[:], self.ready[:] = state["next"], state["position"], state["ready"]
        self.record[:, READY_POSITION] = np.where(self.ready, self.position, -1)
        ready = np.flatnonzero(self.ready)
        self.record[ready, BOOTSTRAP] = self._bootstrap_codes(ready)
        self.commits_seen, self.alive_from = (int(x) for x in state["scalars"])
        self.priorities.load_state(state["priorities"])
        self.early.load_state(state["early"])
        if self.uniform is not None:  # every live frame: derived from `position`, so checkpoints need not hold it
            self.uniform.load_state((self.position >= 0).astype(np.float64))
        # Likewise the live frames past the early ones, but their steps are in the frames, which a replay
        # checkpoint restores after the sampler's state: rebuilt at the next refresh.
        self._ordinary_stale = self.ordinary is not None
        self.max_priority = float(state["max_priority"])
        self._size, self._seen_counters = int(np.count_nonzero(self.ready)), None
        self._open = {int(e): (int(s), int(p)) for e, s, p in state["open"]}
        self._pending = {}
        for episode in np.unique(state["pending_episodes"]):
            self._pending[int(episode)] = state["pending_slots"][state["pending_episodes"] == episode]
