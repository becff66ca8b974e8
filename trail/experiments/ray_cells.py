"""Where a matrix's cells run with ``trail-experiment --backend ray``: the Ray cluster each cell's ``trail-launch
--backend ray`` joins, and how many cells its CPUs hold at once.

Each cell is a whole run on the cluster (its learner and replay, actors and evaluator as Ray actors, with the
CPUs ``launch.actor_cpus`` and ``launch.learner_cpus`` reserve); its launcher is a process on this machine that
supervises it and writes its run directory, so the experiment directory needs no shared filesystem beyond what
``trail-launch --backend ray`` already needs. Without ``--address`` this driver starts a Ray head of its own,
loopback only with token authentication, for as many CPUs as this machine has.
"""

from __future__ import annotations

import dataclasses
import math
import os
import secrets
from typing import Any

from trail.config import Config


@dataclasses.dataclass
class RayCells:
    """The cluster a matrix's cells join: its address and its CPUs when the matrix started."""

    address: str
    cpus: float

    def overrides(self, config: Config) -> list[str]:
        """What turns a cell's trail-launch into a run on this cluster. Its learner's torch threads follow its CPU
        reservation: by default a learner takes every core its node's other roles leave, as many times over as
        the node holds cells."""
        where = ["launch.backend=ray", f"launch.ray_address={self.address}"]
        if config.learner.threads is None:
            where.append(f"learner.threads={max(1, math.floor(config.launch.learner_cpus))}")
        return where

    def close(self) -> None:
        import ray

        if ray.is_initialized():
            ray.shutdown()


def demand(config: Config) -> float:
    """The Ray CPUs a cell's roles reserve (as trail-launch --backend ray places them); imported when asked,
    as trail.launch.ray_launch imports Ray, which must not be imported before its environment is set."""
    from trail.launch.ray_launch import needed_cpus

    return needed_cpus(config)


def join(address: str | None) -> RayCells:
    """Join the cluster at `address`, or start a loopback head here when it is None."""
    if address is None:
        from trail.launch import use_local_ray_environment

        use_local_ray_environment()
        os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(16))  # the cells' launchers inherit it
    import ray

    options: dict[str, Any] = {"log_to_driver": False, "configure_logging": False, "namespace": "trail-experiment"}
    if address is None:
        context = ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, dashboard_host="127.0.0.1",
                           **options)  # fmt: skip
        address = str(context.address_info["gcs_address"])
    else:
        ray.init(address=address, **options)
    return RayCells(address, float(ray.cluster_resources().get("CPU", 0.0)))
