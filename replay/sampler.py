"""Mixed learner batches: prioritized agent transitions + demonstrations, N-step targets, constraining sets.

Frames are gathered with `np.take(..., out=, mode="clip")` straight from (shared) storage into batch
buffers allocated once (pinned when CUDA is present); the returned `Batch` tensors are views of those
buffers, valid until the sample after next (two buffer sets alternate).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from trail.batch import Batch
from trail.config import ReplayConfig
from trail.replay.index import TableIndex
from trail.replay.storage import EpisodeStorage

AGENT, DEMO = 0, 1


class ReplayError(RuntimeError):
    """The replay cannot serve a request (empty table, missing demos); the message is one line."""


@dataclasses.dataclass(frozen=True)
class SampleKeys:
    """Where each batch row came from, so the learner's priorities go back to the right slots."""

    table: np.ndarray  # [B] AGENT or DEMO
    slots: np.ndarray  # [B]
    positions: np.ndarray  # [B] absolute positions: a slot overwritten since sampling is not updated


@dataclasses.dataclass(frozen=True)
class SampledBatch:
    batch: Batch
    keys: SampleKeys


class _Buffers:
    """Preallocated numpy arrays (and their torch views) for one batch layout."""

    def __init__(self, storage: EpisodeStorage, rows: dict[str, int], n_step: int, pin: bool):
        self.numpy: dict[str, dict[str, np.ndarray]] = {}
        self.torch: dict[str, dict[str, torch.Tensor]] = {}
        for role, count in rows.items():
            self.numpy[role], self.torch[role] = {}, {}
            for name, array in storage.arrays.items():
                if not name.startswith("obs."):
                    continue
                shape = (count, n_step, *array.shape[1:]) if role == "reward" else (count, *array.shape[1:])
                if pin:  # page-locked for fast, asynchronous copies to the GPU
                    tensor = torch.empty(shape, dtype=torch.from_numpy(array[:1]).dtype, pin_memory=True)
                else:  # numpy's allocator gets transparent huge pages for these large buffers; torch's does not
                    tensor = torch.from_numpy(np.empty(shape, array.dtype))
                self.torch[role][name[4:]], self.numpy[role][name[4:]] = tensor, tensor.numpy()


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
        np.take(source, flat, axis=0, out=target, mode="clip")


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
        self.agent = TableIndex(agent, config.n_step, k, config.alpha, uniform=uniform)
        demo_alpha = config.alpha if config.demo_prioritized else 0.0
        self.demos = TableIndex(demos, config.n_step, k, demo_alpha) if demos is not None else None
        # Random-policy constraining sets use every frame of those episodes.
        big = np.iinfo(np.int32).max
        self.random = {
            role: TableIndex(storage, 1, big, 0.0)
            for role, storage in (("expert", random_expert), ("agent", random_agent))
            if storage is not None
        }
        self.generator = np.random.default_rng(seed)
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else pin_memory
        self._buffers: dict[tuple[int, int, int], list[_Buffers]] = {}
        self._plans: dict[tuple, Plan] = {}
        self._flip = 0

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
        key = (batch_size, n_constraint, n)
        if key not in self._buffers:
            rows = {"obs": batch_size, "next": batch_size, "expert": n_constraint, "agent": n_constraint}
            if n > 1:
                rows["reward"] = batch_size
            if self.agent.uniform is not None:
                rows["discriminator_agent"] = n_agent
            self._buffers[key] = [_Buffers(self.agent.storage, rows, n, self.pin_memory) for _ in range(2)]
        buffers = self._buffers[key][self._flip]
        self._flip ^= 1

        parts = [(AGENT, self.agent, n_agent), (DEMO, self.demos, n_demo)]
        tables, slot_parts, position_parts, weights, chains, actions = [], [], [], [], [], []
        row = 0
        for table_id, index, count in parts:
            if not count:
                continue
            slots, probability = index.sample(count, self.generator)
            weight = (np.float32(index.size) * probability.astype(np.float32)) ** np.float32(-self.config.beta)
            chain = index.chain(slots, self.discount)
            rows = slice(row, row + count)
            _gather(self._planned(buffers, table_id, "obs", rows), slots)
            _gather(self._planned(buffers, table_id, "next", rows), chain.bootstrap)
            if n > 1:
                _gather(self._planned(buffers, table_id, "reward", rows), chain.reward_slots)
            actions.append(np.take(index.storage.arrays["action"], slots, axis=0))
            tables.append(np.full(count, table_id, np.int8))
            slot_parts.append(slots)
            position_parts.append(index.position[slots].copy())
            weights.append(weight / weight.max())
            chains.append(chain)
            row += count

        constraints_stale = self._constraints(n_constraint, buffers) if n_constraint else False
        uniform_positions = None
        if self.agent.uniform is not None and n_agent:
            slots = self.agent.sample_uniform(n_agent, self.generator)
            uniform_positions = self.agent.position[slots].copy()
            _gather(self._planned(buffers, AGENT, "discriminator_agent", slice(None)), slots)
        # Seqlock-style check: a slot reserved by a writer since the refresh may have been torn while we read it.
        alive_from = self.agent.storage.reserved() - self.agent.storage.capacity
        agent_stale = tables[0][0] == AGENT and bool((position_parts[0] < alive_from).any())
        agent_stale |= uniform_positions is not None and bool((uniform_positions < alive_from).any())
        if agent_stale or constraints_stale:
            return None

        def cat(parts: list[np.ndarray]) -> np.ndarray:
            return parts[0] if len(parts) == 1 else np.concatenate(parts)

        tensor = lambda field: torch.from_numpy(cat([getattr(c, field) for c in chains]))  # noqa: E731
        table = cat(tables)
        batch = Batch(
            observation=buffers.torch["obs"],
            action=torch.from_numpy(cat(actions)),
            next_observation=buffers.torch["next"],
            discount=tensor("discount"),
            reward_discount=tensor("reward_discount"),
            env_reward=tensor("env_reward"),
            is_demo=torch.from_numpy(table == DEMO),
            weight=torch.from_numpy(cat(weights)),
            reward_observation=buffers.torch["reward"] if n > 1 else None,
            constraint_expert=buffers.torch["expert"] if n_constraint else None,
            constraint_agent=buffers.torch["agent"] if n_constraint else None,
            discriminator_agent=buffers.torch["discriminator_agent"] if uniform_positions is not None else None,
        )
        keys = SampleKeys(table, cat(slot_parts), cat(position_parts))
        return SampledBatch(batch, keys)

    def _constraints(self, count: int, buffers: _Buffers) -> bool:
        """Fill the expert and agent constraining sets; True if a writer may have overwritten one of their frames."""
        if self.config.constraint_source == "random":
            sources = {role: self.random.get(role) for role in ("expert", "agent")}
            missing = [role for role, index in sources.items() if index is None or index.early_size == 0]
            if missing:
                raise ReplayError(f"constraint_source 'random' needs random-policy frames for {', '.join(missing)}")
        else:
            if self.demos is None or self.demos.early_size == 0:
                raise ReplayError("early-frame constraining sets need demonstrations in the demo table")
            if self.agent.early_size == 0:
                raise ReplayError("early-frame constraining sets need agent episodes in the replay")
            sources = {"expert": self.demos, "agent": self.agent}
        stale = False
        for role, index in sources.items():
            slots = index.sample_early(count, self.generator)
            positions = index.position[slots].copy()
            _gather(self._planned(buffers, f"constraint_{role}", role, slice(None), index), slots)
            alive_from = index.storage.reserved() - index.storage.capacity
            stale |= bool((positions < alive_from).any())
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
        for table_id, index in ((AGENT, self.agent), (DEMO, self.demos)):
            rows = keys.table == table_id
            if index is not None and rows.any():
                index.update(keys.slots[rows], keys.positions[rows], priorities[rows])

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
