"""Mixed learner batches: prioritized agent transitions + demonstrations, N-step targets, constraining sets.

Frames are gathered with `ndarray.take(..., out=, mode="clip")` straight from (shared) storage into batch
buffers allocated once (pinned when CUDA is present); every tensor of the returned `Batch` (frames, actions,
discounts, rewards, weights, `is_demo`) is a view of those buffers, valid until the sample after next (two
buffer sets alternate), and read-only: what does not change between batches of one layout (`is_demo`, a
1-step `reward_discount`, `SampleKeys.table`) is written once.

The sampler's own work runs right after each multi-megabyte gather, when every numpy call misses the cache
and costs microseconds whatever its size, so a batch is built in as few calls as it can be: one draw from the
sum tree gives slots and priorities, one gather of the index's per-slot records gives positions, next slots
and bootstrap codes, and the small per-row arrays are written in place.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from trail.batch import Batch
from trail.replay.index import BOOTSTRAP, NEXT, READY_POSITION, TableIndex
from trail.replay.storage import EpisodeStorage
from trail.sections import ReplayConfig

AGENT, DEMO = 0, 1


class ReplayError(RuntimeError):
    """The replay cannot serve a request (empty table, missing demos); the message is one line."""


@dataclasses.dataclass(frozen=True)
class SampleKeys:
    """Where each batch row came from, so the learner's priorities go back to the right slots."""

    table: np.ndarray  # [B] AGENT or DEMO
    slots: np.ndarray  # [B]
    positions: np.ndarray  # [B] absolute positions: a slot overwritten since sampling is not updated
    epoch: int = -1  # the sampler state they were drawn from (`ReplaySampler.epoch`); -1: unknown, check each slot


@dataclasses.dataclass(frozen=True)
class SampledBatch:
    batch: Batch
    keys: SampleKeys


def _allocate(shape: tuple[int, ...], dtype: np.dtype, pin: bool) -> torch.Tensor:
    if pin:  # page-locked for fast, asynchronous copies to the GPU
        return torch.empty(shape, dtype=torch.from_numpy(np.empty(0, dtype)).dtype, pin_memory=True)
    return torch.from_numpy(np.empty(shape, dtype))  # numpy's allocator gets transparent huge pages; torch's not


class _Buffers:
    """Preallocated numpy arrays (and their torch views) for one batch layout: frames per role, the batch's
    per-row arrays (`rows`: action, discount, reward_discount, env_reward, is_demo, weight) and the keys' table."""

    def __init__(self, storage: EpisodeStorage, rows: dict[str, int], n_step: int, n_agent: int, pin: bool):
        self.numpy: dict[str, dict[str, np.ndarray]] = {}
        self.torch: dict[str, dict[str, torch.Tensor]] = {}
        for role, count in rows.items():
            self.numpy[role], self.torch[role] = {}, {}
            for name, array in storage.arrays.items():
                if not name.startswith("obs."):
                    continue
                shape = (count, n_step, *array.shape[1:]) if role == "reward" else (count, *array.shape[1:])
                tensor = _allocate(shape, array.dtype, pin)
                self.torch[role][name[4:]], self.numpy[role][name[4:]] = tensor, tensor.numpy()
        batch, action = rows["obs"], storage.arrays["action"]
        layout = {
            "action": ((batch, *action.shape[1:]), action.dtype), "discount": ((batch,), np.float32),
            "reward_discount": ((batch, n_step), np.float32), "env_reward": ((batch, n_step), np.float32),
            "is_demo": ((batch,), np.bool_), "weight": ((batch,), np.float32),
        }  # fmt: skip
        self.row_tensors = {name: _allocate(shape, np.dtype(dtype), pin) for name, (shape, dtype) in layout.items()}
        self.rows = {name: tensor.numpy() for name, tensor in self.row_tensors.items()}
        self.rows["is_demo"][:] = np.arange(batch) >= n_agent  # agent rows first, then demo rows
        self.rows["reward_discount"][:] = 1.0  # N = 1: always; N > 1: rewritten every batch
        self.table = np.where(self.rows["is_demo"], DEMO, AGENT).astype(np.int8)
        self.table.flags.writeable = False


Plan = list[tuple[np.ndarray, np.ndarray]]  # (storage array, the batch rows it is gathered into)


def _plan(storage: EpisodeStorage, out: dict[str, np.ndarray], rows: slice, flat_rows: int) -> Plan:
    """Source/target pairs for gathering `flat_rows` frames into `rows` of every observation buffer."""
    pairs = []
    for key, target in out.items():
        source = storage.arrays[f"obs.{key}"]
        pairs.append((source, target[rows].reshape(flat_rows, *source.shape[1:])))
    return pairs


def _gather(plan: Plan, slots: np.ndarray) -> None:
    flat = slots.ravel()
    for source, target in plan:
        source.take(flat, 0, target, "clip")  # the method: np.take's Python wrapper costs a microsecond or two


class ReplaySampler:
    """Samples `Batch`es from an agent table, an optional demo table and optional random-policy tables."""

    def __init__(
        self,
        config: ReplayConfig,
        agent: EpisodeStorage,
        *,
        discount: float,
        demos: EpisodeStorage | None = None,
        random_expert: EpisodeStorage | None = None,
        random_agent: EpisodeStorage | None = None,
        seed: int = 0,
        pin_memory: bool | None = None,
    ):
        self.config, self.discount = config, discount
        k = config.constraint_frames
        uniform = config.discriminator_rows == "uniform"
        # With early-frame constraining sets, D's ordinary rows (expert and agent) are drawn from the frames past
        # the first K of each episode: those K are scored by the constraint term only (paper section 4).
        self.separate_early = config.constraint_source == "early" and config.constraint_batch_size > 0
        self.agent = TableIndex(agent, config.n_step, k, config.alpha, uniform=uniform,
                                ordinary=uniform and self.separate_early)  # fmt: skip
        demo_alpha = config.alpha if config.demo_prioritized else 0.0
        self.demos = (
            TableIndex(demos, config.n_step, k, demo_alpha, ordinary=self.separate_early) if demos is not None else None
        )
        # Random-policy constraining sets use every frame of those episodes.
        big = np.iinfo(np.int32).max
        self.random = {
            role: TableIndex(storage, 1, big, 0.0)
            for role, storage in (("expert", random_expert), ("agent", random_agent))
            if storage is not None
        }
        self.generator = np.random.default_rng(seed)
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else pin_memory
        self._buffers: dict[tuple[int, int, int, int], list[_Buffers]] = {}
        self._plans: dict[tuple, Plan] = {}
        self._flip = 0

    @property
    def epoch(self) -> int:
        """Changes whenever an index's state is replaced (`load_state`): keys drawn before are checked per slot."""
        return self.agent.loads + (self.demos.loads if self.demos is not None else 0)  # the tables keys index

    def refresh(self) -> None:
        for index in (self.agent, self.demos, *self.random.values()):
            if index is not None:
                index.refresh()

    @property
    def size(self) -> int:
        """Sampleable agent transitions."""
        return self.agent.size

    def sample(self, batch_size: int, constraint_size: int | None = None) -> SampledBatch:
        """A batch with `demo_fraction` demo rows (when a demo table exists) and, if asked, constraining sets."""
        self.refresh()
        n_demo = round(batch_size * self.config.demo_fraction) if self.demos is not None else 0
        n_agent = batch_size - n_demo
        if n_agent and self.agent.size == 0:
            raise ReplayError("replay has no sampleable agent transitions yet")
        if n_demo and self.demos.size == 0:
            raise ReplayError("the demonstration table is empty")
        n_constraint = self.config.constraint_batch_size if constraint_size is None else constraint_size
        for _ in range(100):  # a writer overwrote sampled slots mid-gather: draw again (rare)
            sampled = self._try(batch_size, n_agent, n_demo, n_constraint)
            if sampled is not None:
                return sampled
            self.refresh()
            if n_agent and self.agent.size == 0:  # writers turned the whole ring over meanwhile
                raise ReplayError("replay has no sampleable agent transitions yet")
        raise ReplayError("replay writers overwrote every sample for 100 attempts; capacity is too small")

    def _try(self, batch_size: int, n_agent: int, n_demo: int, n_constraint: int) -> SampledBatch | None:
        n = self.config.n_step
        key = (batch_size, n_constraint, n, n_agent)
        sets = self._buffers.get(key)
        if sets is None:
            rows = {"obs": batch_size, "next": batch_size, "expert": n_constraint, "agent": n_constraint}
            if n > 1:
                rows["reward"] = batch_size
            if self.agent.uniform is not None:
                rows["discriminator_agent"] = n_agent
            if self._apart(n_constraint) and n_demo:
                rows["discriminator_expert"] = n_demo
            storage = self.agent.storage
            sets = self._buffers[key] = [_Buffers(storage, rows, n, n_agent, self.pin_memory) for _ in range(2)]
        buffers = sets[self._flip]  # a retry refills the same set: the previous batch stays valid
        out = buffers.rows

        slot_parts, position_parts = [], []
        row = 0
        for table_id, index, count in ((AGENT, self.agent, n_agent), (DEMO, self.demos, n_demo)):
            if not count:
                continue
            rows = slice(row, row + count)
            slots, priority, lowest = index.sample(count, self.generator)
            # (N P(i))^-beta / max_j (N P(j))^-beta = (min_j p_j / p_i)^beta, p the priorities: N and the total
            # cancel, and the maximum weight is 1 by construction.
            weight = out["weight"][rows]
            np.divide(lowest, priority, out=weight)
            weight **= self.config.beta
            arrays = index.storage.arrays
            if n == 1:  # the paper's setting: the window is the record's next slot and bootstrap code
                record = index.record.take(slots, 0)
                bootstrap, positions = record[:, NEXT], record[:, READY_POSITION]
                index.discounts(self.discount).take(record[:, BOOTSTRAP], 0, out["discount"][rows], "clip")
                arrays["reward"].take(slots, 0, out["env_reward"][rows, 0], "clip")
            else:
                chain = index.chain(slots, self.discount)
                bootstrap, positions = chain.bootstrap, index.position[slots]
                out["discount"][rows] = chain.discount
                out["reward_discount"][rows] = chain.reward_discount
                out["env_reward"][rows] = chain.env_reward
                _gather(self._planned(buffers, table_id, "reward", rows), chain.reward_slots)
            _gather(self._planned(buffers, table_id, "obs", rows), slots)
            _gather(self._planned(buffers, table_id, "next", rows), bootstrap)
            arrays["action"].take(slots, 0, out["action"][rows], "clip")
            slot_parts.append(slots)
            position_parts.append(positions)
            row += count

        constraints_stale = self._constraints(n_constraint, buffers) if n_constraint else False
        uniform_positions = None
        apart = self._apart(n_constraint)
        if self.agent.uniform is not None and n_agent:
            slots = self._ordinary(self.agent, n_agent) if apart else self.agent.sample_uniform(n_agent, self.generator)
            uniform_positions = self.agent.position[slots]
            _gather(self._planned(buffers, AGENT, "discriminator_agent", slice(None)), slots)
        if apart and n_demo:  # the demo table is never overwritten: nothing to check
            slots = self._ordinary(self.demos, n_demo)
            _gather(self._planned(buffers, DEMO, "discriminator_expert", slice(None)), slots)
        # Seqlock-style check: a slot reserved by a writer since the refresh may have been torn while we read it.
        # Only s_t's position needs checking: the window's later frames were reserved after it, so outlive it.
        if constraints_stale:
            return None
        if n_agent:
            alive_from = self.agent.storage.reserved() - self.agent.storage.capacity
            if position_parts[0].min() < alive_from:
                return None
            if uniform_positions is not None and uniform_positions.min() < alive_from:
                return None

        tensors = buffers.row_tensors
        batch = Batch(
            observation=buffers.torch["obs"],
            action=tensors["action"],
            next_observation=buffers.torch["next"],
            discount=tensors["discount"],
            reward_discount=tensors["reward_discount"],
            env_reward=tensors["env_reward"],
            is_demo=tensors["is_demo"],
            weight=tensors["weight"],
            reward_observation=buffers.torch["reward"] if n > 1 else None,
            constraint_expert=buffers.torch["expert"] if n_constraint else None,
            constraint_agent=buffers.torch["agent"] if n_constraint else None,
            discriminator_agent=buffers.torch["discriminator_agent"] if uniform_positions is not None else None,
            discriminator_expert=buffers.torch["discriminator_expert"] if apart and n_demo else None,
        )
        self._flip ^= 1
        if len(slot_parts) == 1:
            keys = SampleKeys(buffers.table, slot_parts[0], position_parts[0], self.epoch)
        else:
            keys = SampleKeys(buffers.table, np.concatenate(slot_parts), np.concatenate(position_parts), self.epoch)
        return SampledBatch(batch, keys)

    def _apart(self, n_constraint: int) -> bool:
        """Whether this batch keeps the early frames out of D's ordinary rows: its constraining sets are them."""
        return self.separate_early and n_constraint > 0

    def _ordinary(self, index: TableIndex, count: int) -> np.ndarray:
        if index.ordinary is None or not index.ordinary.total > 0:
            k = self.config.constraint_frames
            raise ReplayError(f"no frames past the first {k} of an episode yet to draw D's rows from")
        return index.sample_ordinary(count, self.generator)

    def _constraints(self, count: int, buffers: _Buffers) -> bool:
        """Fill the expert and agent constraining sets; True if a writer may have overwritten one of their frames."""
        source = self.config.constraint_source
        if source in ("random", "branches"):  # both live in the random tables
            sources = {role: self.random.get(role) for role in ("expert", "agent")}
            missing = [role for role, index in sources.items() if index is None or index.early_size == 0]
            if missing:
                raise ReplayError(f"constraint_source {source!r} needs random-table frames for {', '.join(missing)}")
        else:
            if self.demos is None or self.demos.early_size == 0:
                raise ReplayError("early-frame constraining sets need demonstrations in the demo table")
            if self.agent.early_size == 0:
                raise ReplayError("early-frame constraining sets need agent episodes in the replay")
            sources = {"expert": self.demos, "agent": self.agent}
        stale = False
        for role, index in sources.items():
            slots = index.sample_early(count, self.generator)
            positions = index.position[slots]
            _gather(self._planned(buffers, f"constraint_{role}", role, slice(None), index), slots)
            alive_from = index.storage.reserved() - index.storage.capacity
            stale |= bool(positions.min() < alive_from)
        return stale

    def _planned(
        self, buffers: _Buffers, table: int | str, role: str, rows: slice, index: TableIndex | None = None
    ) -> Plan:
        """The cached gather plan of one table into one role's rows (built once per layout)."""
        key = (id(buffers), table, role, rows.start, rows.stop)
        plan = self._plans.get(key)
        if plan is None:
            source = index if index is not None else (self.agent if table == AGENT else self.demos)
            count = len(range(*rows.indices(len(next(iter(buffers.numpy[role].values()))))))
            flat = count * (self.config.n_step if role == "reward" else 1)
            plan = self._plans[key] = _plan(source.storage, buffers.numpy[role], rows, flat)
        return plan

    def update_priorities(self, keys: SampleKeys, priorities: np.ndarray) -> None:
        priorities = np.asarray(priorities, np.float64).ravel()
        if priorities.shape != keys.slots.shape:
            raise ValueError(f"{priorities.shape[0]} priorities for a batch of {keys.slots.shape[0]} rows")
        fresh = keys.epoch == self.epoch
        if not keys.table.any():  # agent rows only (no demo table, or demo_fraction 0): no row masks
            self.agent.update(keys.slots, keys.positions, priorities, fresh)
            return
        for table_id, index in ((AGENT, self.agent), (DEMO, self.demos)):
            rows = keys.table == table_id
            if index is not None and rows.any():
                index.update(keys.slots[rows], keys.positions[rows], priorities[rows], fresh)

    # ---- checkpoints ----------------------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        state: dict[str, np.ndarray] = {}
        for name, index in self._indices().items():
            state.update({f"{name}.{k}": v for k, v in index.state().items()})
        state["generator"] = np.frombuffer(json.dumps(self.generator.bit_generator.state).encode(), np.uint8)
        return state

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        for name, index in self._indices().items():
            index.load_state({k[len(name) + 1 :]: v for k, v in state.items() if k.startswith(f"{name}.")})
        self.generator.bit_generator.state = json.loads(bytes(state["generator"]).decode())

    def _indices(self) -> dict[str, TableIndex]:
        found = {"agent": self.agent, **{f"random_{k}": v for k, v in self.random.items()}}
        if self.demos is not None:
            found["demos"] = self.demos
        return found
