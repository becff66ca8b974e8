"""`ReplayClient`, what actors and the learner see, and its local backend over shared memory.

The owner (the launcher) creates the shared tables and passes `handle` to actor and learner processes at
start; actors `connect` and `insert` chunks, the learner `connect`s with its demonstrations and samples.
Only the owner unlinks the shared memory: on `close`, at interpreter exit, on SIGTERM, and (through
Python's resource tracker) when it is killed outright.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import signal
import time
import weakref
from collections.abc import Callable, Iterable
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from trail.replay.rate import SampleToInsertRatio
from trail.replay.sampler import ReplayError, ReplaySampler, SampledBatch, SampleKeys
from trail.replay.storage import Chunk, EpisodeStorage, StorageHandle, slot_fields
from trail.sections import ReplayConfig

TABLES = ("agent", "random_expert", "random_agent")  # shared tables actors write; demos live with the learner


@runtime_checkable
class ReplayClient(Protocol):
    """The replay as actors and the learner use it, whatever the backend."""

    def insert(self, chunk: Chunk, table: str = "agent", timeout: float | None = None) -> None:
        """Write a chunk, waiting up to `timeout` s (None: as long as it takes) if rate-limited."""
        ...

    def sample(self, batch_size: int, constraint_size: int | None = None, timeout: float | None = None) -> SampledBatch:
        """A mixed batch, waiting up to `timeout` s if rate-limited."""
        ...

    def update_priorities(self, keys: SampleKeys, priorities: np.ndarray) -> None: ...

    def size(self) -> int: ...


@dataclasses.dataclass(frozen=True)
class ReplayHandle:
    """Picklable description of a local replay, passed to `Process(args=...)`."""

    config: ReplayConfig
    tables: dict[str, StorageHandle]
    rate: SampleToInsertRatio | None = None

    def connect(self, *, discount: float = 0.99, seed: int = 0) -> LocalReplay:
        """The client a process gets from this handle (every backend's handle has this method)."""
        return LocalReplay.connect(self, discount=discount, seed=seed)


def episode_chunks(
    observations: dict[str, np.ndarray],
    actions: np.ndarray,
    rewards: np.ndarray,
    *,
    episode: int,
    terminated: bool = False,
    actor: int = 0,
    version: int = 0,
    chunk_size: int | None = None,
) -> list[Chunk]:
    """A whole episode (T actions, T + 1 observations) as chunks of at most `chunk_size` transitions."""
    steps = len(actions)
    size = steps if chunk_size is None else chunk_size
    chunks = []
    for start in range(0, max(steps, 1), max(size, 1)):
        stop = min(start + size, steps)
        final = stop == steps
        frames = slice(start, stop + int(final))
        chunks.append(
            Chunk({k: v[frames] for k, v in observations.items()}, actions[start:stop], rewards[start:stop],
                  episode=episode, first_step=start, actor=actor, versions=version, final=final,
                  terminated=terminated and final)
        )  # fmt: skip
    return chunks


class LocalReplay:
    """`ReplayClient` over shared-memory tables on one machine; demos in the learner's local memory."""

    def __init__(
        self,
        config: ReplayConfig,
        tables: dict[str, EpisodeStorage],
        *,
        owner: bool,
        discount: float = 0.99,
        seed: int = 0,
        rate: SampleToInsertRatio | None = None,
    ):
        self.config, self.tables, self.owner, self.rate = config, tables, owner, rate
        self.discount, self.seed = discount, seed
        self.demos: EpisodeStorage | None = None
        self._sampler: ReplaySampler | None = None
        self._closed = False
        if owner:
            if not _OWNED:
                _install_cleanup()
            _OWNED.add(self)

    # ---- construction ---------------------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        config: ReplayConfig,
        observation_space: gym.spaces.Dict,
        action_space: gym.spaces.Box,
        *,
        random_capacity: int = 0,
        discount: float = 0.99,
        seed: int = 0,
        rate_limit_batch: int | None = None,
        rate_limit_chunk: int = 1,
        file_locks: bool = False,
    ) -> LocalReplay:
        """The owner: allocates the agent table (`config.capacity` frames) and, if asked, random-policy tables.

        With `rate_limit_batch` (the learner's batch size) inserts and samples of the agent table wait for each
        other to keep `samples_per_insert` (`SampleToInsertRatio`); without it they never wait. `rate_limit_chunk`
        is the actors' chunk size (inserts are whole chunks; the ratio's slack must admit one). `file_locks`
        lets processes that multiprocessing did not start (Ray workers) attach (`trail.shm.FileLock`).
        """
        fields = slot_fields(observation_space, int(np.prod(action_space.shape)))
        tables = {"agent": EpisodeStorage(fields, config.capacity, shared=True, file_lock=file_locks)}
        if random_capacity:
            for name in ("random_expert", "random_agent"):
                tables[name] = EpisodeStorage(fields, random_capacity, shared=True, file_lock=file_locks)
        rate = None
        if rate_limit_batch is not None:
            rate = SampleToInsertRatio.from_tolerance(
                config.samples_per_insert,
                config.min_size,
                config.samples_per_insert_tolerance,
                rate_limit_batch,
                rate_limit_chunk,
            )
        return cls(config, tables, owner=True, discount=discount, seed=seed, rate=rate)

    @property
    def handle(self) -> ReplayHandle:
        return ReplayHandle(self.config, {name: storage.handle for name, storage in self.tables.items()}, self.rate)

    @classmethod
    def connect(cls, handle: ReplayHandle, *, discount: float = 0.99, seed: int = 0) -> LocalReplay:
        """Attach to an owner's tables from another process."""
        tables = {name: EpisodeStorage.attach(h) for name, h in handle.tables.items()}
        return cls(handle.config, tables, owner=False, discount=discount, seed=seed, rate=handle.rate)

    def add_demonstrations(self, episodes: Iterable[Any]) -> int:
        """Fill the (never evicted) demo table from episodes with `observations`, `actions`, `rewards`."""
        if self._sampler is not None:
            raise RuntimeError("add demonstrations before the first sample() or size() call")
        episodes = list(episodes)
        if not episodes:
            raise ValueError("no demonstration episodes given")
        frames = sum(len(e.actions) + 1 for e in episodes)
        self.demos = EpisodeStorage(self.tables["agent"].fields, frames)
        for i, episode in enumerate(episodes):
            for chunk in episode_chunks(episode.observations, episode.actions, episode.rewards, episode=-(i + 1)):
                self.demos.insert(chunk)
        return len(episodes)

    def add_demonstrations_from(self, datasets: Iterable[str], root: str | None = None) -> int:
        """Fill the demo table from Minari datasets written by `trail-demos` (ids or directories)."""
        from trail.demos.loading import load_episodes  # Minari is only imported when demos are asked for

        return self.add_demonstrations(e for dataset in datasets for e in load_episodes(dataset, root))

    # ---- ReplayClient ---------------------------------------------------------------------------------------
    def insert(self, chunk: Chunk, table: str = "agent", timeout: float | None = None) -> None:
        """Write a chunk; with rate limiting, first wait (up to `timeout` s) until the learner has caught up."""
        if table not in self.tables:
            raise KeyError(f"replay table {table!r} does not exist; tables: {', '.join(self.tables)}")
        storage = self.tables[table]
        if self.rate is not None and table == "agent":
            # Admit a whole chunk once there is room for one transition (overshooting by less than a chunk):
            # waiting for room for all of it starves actors with long chunks while others insert short ones.
            self._wait(lambda: self.rate.can_insert(*storage.traffic(), 1), timeout, "insert")
        storage.insert(chunk)

    @property
    def sampler(self) -> ReplaySampler:
        if self._sampler is None:
            self._sampler = ReplaySampler(
                self.config, self.tables["agent"], discount=self.discount, demos=self.demos,
                random_expert=self.tables.get("random_expert"), random_agent=self.tables.get("random_agent"),
                seed=self.seed,
            )  # fmt: skip
        return self._sampler

    def sample(self, batch_size: int, constraint_size: int | None = None, timeout: float | None = None) -> SampledBatch:
        """A mixed batch; with rate limiting, first wait (up to `timeout` s) for enough inserts."""
        storage = self.tables["agent"]
        agent_rows = batch_size - (round(batch_size * self.config.demo_fraction) if self.demos is not None else 0)
        if self.rate is not None:  # only agent rows count: demonstrations are not inserted by actors
            self._wait(lambda: self.rate.can_sample(*storage.traffic(), agent_rows), timeout, "sample")
        sampled = self.sampler.sample(batch_size, constraint_size)
        storage.record_sampled(agent_rows)
        return sampled

    @staticmethod
    def _wait(allowed: Callable[[], bool], timeout: float | None, what: str) -> None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not allowed():
            if deadline is not None and time.monotonic() > deadline:
                raise ReplayError(f"replay {what} waited {timeout:.1f} s for the sample/insert ratio to allow it")
            time.sleep(0.001)

    def update_priorities(self, keys: SampleKeys, priorities: np.ndarray) -> None:
        self.sampler.update_priorities(keys, priorities)

    def size(self) -> int:
        """Sampleable agent transitions (builds the sampler's index here on first use: a learner-side call)."""
        self.sampler.refresh()
        return self.sampler.size

    # ---- lifetime -------------------------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._sampler = None
        for storage in self.tables.values():
            storage.close()
        _OWNED.discard(self)

    def __enter__(self) -> LocalReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_OWNED: weakref.WeakSet[LocalReplay] = weakref.WeakSet()


def _close_owned() -> None:
    for replay in list(_OWNED):
        replay.close()


def _on_sigterm(signum: int, frame: object) -> None:
    _close_owned()
    signal.signal(signum, signal.SIG_DFL)
    signal.raise_signal(signum)


def _install_cleanup() -> None:
    """Unlink owned tables at exit and on SIGTERM (only from the main thread, only over the default handler)."""
    atexit.register(_close_owned)
    with contextlib.suppress(ValueError):  # not the main thread: atexit still covers normal exit
        if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, _on_sigterm)
