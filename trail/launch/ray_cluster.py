"""The Ray backend: the local backend's roles as Ray actors, for `trail-launch --backend ray` on a cluster.

Roles run the same process entry points as the local backend (`actor_process`, `evaluator_process`,
`learner_process`); only the handles they connect through differ:

* replay: a `ReplayOwner` actor holds the shared-memory replay on the learner's node (one placement group
  packs both). Processes on that node attach to the shared memory directly, as on one machine; actors on
  other nodes send whole chunks to the owner, which inserts them under the same rate limit.
* parameters: the learner `ray.put`s each version once and tells a `ParameterServer` the reference; actors
  and the evaluator ask for the latest reference and fetch it from the object store.
* events (stop, done, actors stopped): flags in a `Flags` actor, polled at most every 0.2 s.

A worker that dies is restarted by Ray (`launch.max_restarts`) and the launcher starts its role again with a
fresh seed stream, as the local launcher does.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from typing import Any

import numpy as np
import ray
import torch

from trail.params import ParamsBundle
from trail.replay.sampler import ReplayError

log = logging.getLogger("trail.launch")
_POLL_SECONDS = 0.2


# ---- events ---------------------------------------------------------------------------------------------
@ray.remote(num_cpus=0)
class Flags:
    """Named booleans shared by every role, and the per-role start counters."""

    def __init__(self) -> None:
        self.flags: set[str] = set()

    def set(self, name: str) -> None:
        self.flags.add(name)

    def is_set(self, name: str) -> bool:
        return name in self.flags


class RayEvent:
    """`multiprocessing.Event`'s is_set / set / wait over a `Flags` actor; picklable into any worker."""

    def __init__(self, flags: Any, name: str):
        self.flags, self.name = flags, name
        self._checked, self._value = 0.0, False

    def __getstate__(self) -> dict[str, Any]:
        return {"flags": self.flags, "name": self.name}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["flags"], state["name"])

    def set(self) -> None:
        ray.get(self.flags.set.remote(self.name))
        self._value = True

    def is_set(self) -> bool:
        if not self._value and time.monotonic() - self._checked >= _POLL_SECONDS:  # once set, it stays set
            self._checked = time.monotonic()
            self._value = bool(ray.get(self.flags.is_set.remote(self.name)))
        return self._value

    def wait(self, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.is_set():
            if deadline is not None and time.monotonic() > deadline:
                return False
            time.sleep(_POLL_SECONDS)
        return True


# ---- parameters -----------------------------------------------------------------------------------------
@ray.remote(num_cpus=0)
class ParameterServer:
    """The latest published version and a reference to its bundle in the object store."""

    def __init__(self) -> None:
        self.version, self.step, self.ref = 0, 0, None

    def publish(self, version: int, step: int, refs: list[Any]) -> None:
        self.version, self.step, self.ref = version, step, refs[0]  # the old bundle is freed with its last ref

    def latest(self) -> tuple[int, int, list[Any]]:
        return self.version, self.step, [self.ref]  # in a list, so Ray passes the reference, not the bundle

    def current_version(self) -> int:
        return self.version


class RayParameters:
    """`ParameterSource` over the object store: one `ray.put` per version, fetched by reference."""

    def __init__(self, server: Any):
        self.server = server

    def publish(self, bundle: ParamsBundle) -> None:
        arrays = {
            k: ({n: t.detach().cpu().numpy() for n, t in v.items()} if isinstance(v, dict) else v)
            for k, v in bundle.items()
        }
        ref = ray.put(arrays)
        ray.get(self.server.publish.remote(int(bundle["version"]), int(bundle.get("learner_step", 0)), [ref]))

    def version(self) -> int:
        return int(ray.get(self.server.current_version.remote()))

    def fetch(self, newer_than: int = 0) -> ParamsBundle | None:
        version, _, (ref,) = ray.get(self.server.latest.remote())
        if version <= newer_than or ref is None:
            return None
        arrays = ray.get(ref)
        # Object-store arrays are read-only views; the networks copy them when they load.
        return {k: ({n: torch.from_numpy(np.array(a)) for n, a in v.items()} if isinstance(v, dict) else v)
                for k, v in arrays.items()}  # fmt: skip

    def close(self) -> None:
        pass


@dataclasses.dataclass(frozen=True)
class RayParametersHandle:
    server: Any

    def connect(self) -> RayParameters:
        return RayParameters(self.server)


# ---- replay ---------------------------------------------------------------------------------------------
@ray.remote
class ReplayOwner:
    """Owns the shared-memory replay on the learner's node; inserts chunks sent by actors on other nodes."""

    def __init__(self, config: Any, spaces: tuple[Any, Any], random_capacity: int):
        from trail.replay.client import LocalReplay

        cfg = config
        self.replay = LocalReplay.create(
            cfg.replay, *spaces, random_capacity=random_capacity, discount=cfg.learner.discount,
            seed=cfg.learner.seed, rate_limit_batch=cfg.learner.batch_size, rate_limit_chunk=cfg.actor.chunk_size,
            file_locks=True,
        )  # fmt: skip

    def handle(self) -> Any:
        return self.replay.handle

    def node(self) -> str:
        return ray.get_runtime_context().get_node_id()

    def insert(self, chunk: Any, table: str, timeout: float | None) -> bool:
        try:
            self.replay.insert(chunk, table, timeout)
        except ReplayError:
            return False
        return True

    def close(self) -> None:
        self.replay.close()


class RemoteReplay:
    """The actor-side `ReplayClient` off the replay's node: each chunk is one call to the `ReplayOwner`."""

    def __init__(self, owner: Any):
        self.owner = owner

    def insert(self, chunk: Any, table: str = "agent", timeout: float | None = None) -> None:
        if not ray.get(self.owner.insert.remote(chunk, table, timeout)):
            raise ReplayError(f"replay insert waited {timeout} s for the sample/insert ratio to allow it")

    def close(self) -> None:
        pass


@dataclasses.dataclass(frozen=True)
class RayReplayHandle:
    """Shared memory on the replay's node, chunks through the owner anywhere else."""

    local: Any  # the owner's ReplayHandle
    node: str
    owner: Any

    def connect(self, *, discount: float = 0.99, seed: int = 0) -> Any:
        if ray.get_runtime_context().get_node_id() == self.node:
            replay = self.local.connect(discount=discount, seed=seed)
            for storage in replay.tables.values():
                storage.untrack()  # a killed worker's own resource tracker must not unlink the owner's replay
            log.info("replay: the shared memory of this node (the replay owner's)")
            return replay
        log.info("replay: chunks go to the replay owner on node %s", self.node)
        return RemoteReplay(self.owner)


# ---- workers --------------------------------------------------------------------------------------------
@ray.remote
class RoleWorker:
    """A Ray actor process that runs one role's entry point (its `trail.launch.roles` spec) until it returns."""

    def pid(self) -> int:
        return os.getpid()

    def run(self, spec: Any) -> None:
        from trail.launch.roles import run_role

        run_role(spec)
