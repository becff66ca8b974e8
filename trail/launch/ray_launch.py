"""`run_ray`: the launcher of the Ray backend (the roles and handles are in `ray_cluster`).

Without `launch.ray_address` it starts a private Ray for the run — bound to loopback, token authentication
on, dashboard off unless `launch.ray_dashboard` — and stops it at the end; with one it joins that cluster and
removes only the actors it created. Supervision mirrors the local launcher: restart dead actors and the
evaluator with a fresh seed stream, stop on the step or time budget, a dead learner, or Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from pathlib import Path
from typing import Any

import ray
from ray.util.placement_group import placement_group, remove_placement_group
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy, PlacementGroupSchedulingStrategy

from trail.config import Config
from trail.launch.ray_cluster import (
    Flags,
    ParameterServer,
    RayEvent,
    RayParametersHandle,
    RayReplayHandle,
    ReplayOwner,
    RoleWorker,
)
from trail.launch.roles import EvaluatorSpec, LearnerSpec, RoleSpec, actor_spec
from trail.launch.rundir import RunDir
from trail.launch.supervision import Supervisor
from trail.telemetry.proclog import clear_failure
from trail.telemetry.status import StatusDisplay

# Passed to every worker so a cluster node renders and threads as this machine does.
_WORKER_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "OMP_WAIT_POLICY")
_RESTART_SECONDS = 60.0  # a worker Ray has not brought back by then is replaced by a new one


def needed_cpus(config: Config) -> float:
    """Ray CPUs the run's roles reserve: every actor, the learner, the evaluator and the replay owner."""
    cfg = config.launch
    return cfg.actors * cfg.actor_cpus + cfg.learner_cpus + (cfg.actor_cpus if config.eval.episodes else 0) + 0.01


def cluster_shortfall(config: Config) -> str | None:
    """A line on actors the joined cluster's CPUs cannot place now (None if it can place them all). Not a
    refusal: an autoscaling cluster (docker/ray-cluster.yaml) adds the nodes its pending actors ask for."""
    have = ray.cluster_resources().get("CPU", 0.0)
    cfg = config.launch
    if needed_cpus(config) <= have:
        return None
    placed = max(0, math.floor((have - needed_cpus(config) + cfg.actors * cfg.actor_cpus) / cfg.actor_cpus))
    return (f"launch.actors = {cfg.actors}, but the cluster has {have:g} CPUs now: {placed} actors start at once, "
            "the rest when its autoscaler adds nodes")  # fmt: skip


def start_local_ray(config: Config) -> dict[str, Any]:
    """A private Ray for this run: loopback only, token auth (`LOCAL_RAY_ENV`), enough CPUs for every role."""
    # Logical CPUs are scheduling tokens: reserve what the roles ask for, as many processes as the local
    # backend starts on the same cores.
    needed = needed_cpus(config)
    context = ray.init(
        num_cpus=math.ceil(max(needed, os.cpu_count() or 1)), include_dashboard=config.launch.ray_dashboard,
        dashboard_host="127.0.0.1", log_to_driver=False, configure_logging=False, namespace="trail",
    )  # fmt: skip
    return dict(context.address_info)


class RayLauncher(Supervisor):
    """One run on Ray; `run_job()` returns the exit code (0: ended by budget or signal)."""

    def __init__(self, config: Config, run: RunDir, display: StatusDisplay | None = None,
                 resume_from: Path | None = None):  # fmt: skip
        super().__init__(config, run, display, resume_from)
        self.workers: dict[str, Any] = {}
        self.calls: dict[str, Any] = {}  # role name -> ObjectRef of its running entry point
        self.pids: dict[str, int] = {}
        self.restarting: dict[str, tuple[Any, float]] = {}  # role -> (its worker's pid probe, when to give up)
        self.replay_owner = self.group = self.flags = self.stop = None
        self.recorder: Any = None
        self.tracking: Any = None

    def _on_signal(self, signum: int, frame: object) -> None:
        if self._first_interrupt(signum):
            return
        self._release()
        os._exit(130)

    # ---- set-up -----------------------------------------------------------------------------------------
    def run_job(self) -> int:
        cfg = self.config
        spaces, random = self._task_spaces()
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            if cfg.launch.ray_address is None:
                info = start_local_ray(cfg)
                self.owned_ray = True
                self._say(f"started a local Ray on {info.get('gcs_address')} (loopback only, token auth)")
            else:
                ray.init(address=cfg.launch.ray_address, log_to_driver=False, configure_logging=False,
                         namespace="trail")  # fmt: skip
                self._say(f"joined the Ray cluster at {cfg.launch.ray_address}")
                if (shortfall := cluster_shortfall(cfg)) is not None:
                    self._say(shortfall)
            self._place_learner_and_replay(spaces, random)
            # The run's own state lives beside the learner, never on an actor node that may be lost.
            beside = {"scheduling_strategy": PlacementGroupSchedulingStrategy(self.group, 1)}
            self.flags = Flags.options(**beside).remote()
            self.stop, self.done, self.actors_stopped = (RayEvent(self.flags, n) for n in ("stop", "done", "drained"))
            self.params = RayParametersHandle(ParameterServer.options(**beside).remote())
            self.recorder, self.tracking = self._recorder(), self._tracking()
            return self.supervise(spaces)
        finally:
            self._release()
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _learner_gpus(self) -> float:
        chosen = self.config.launch.learner_gpus
        if chosen is not None:
            return chosen
        wants_gpu = self.config.learner.device != "cpu"
        return 1.0 if wants_gpu and ray.cluster_resources().get("GPU", 0) >= 1 else 0.0

    def _place_learner_and_replay(self, spaces: tuple[Any, Any], random_capacity: int) -> None:
        """One STRICT_PACK placement group: the learner and the replay owner share a node (and shared memory)."""
        cfg = self.config.launch
        learner = {"CPU": cfg.learner_cpus}
        if (gpus := self._learner_gpus()) > 0:
            learner["GPU"] = gpus
        self.group = placement_group([learner, {"CPU": 0.01}], strategy="STRICT_PACK")
        ray.get(self.group.ready(), timeout=300)
        self.learner_options = {"scheduling_strategy": PlacementGroupSchedulingStrategy(self.group, 0),
                                "num_cpus": cfg.learner_cpus, "num_gpus": learner.get("GPU", 0)}  # fmt: skip
        owner_strategy = PlacementGroupSchedulingStrategy(self.group, 1)
        self.replay_owner = ReplayOwner.options(num_cpus=0.01, scheduling_strategy=owner_strategy).remote(
            self.config, spaces, random_capacity
        )
        local, node = ray.get([self.replay_owner.handle.remote(), self.replay_owner.node.remote()])
        self.replay = RayReplayHandle(local, node, self.replay_owner)

    # ---- roles ------------------------------------------------------------------------------------------
    def _worker(self, name: str, options: dict[str, Any]) -> Any:
        env = {k: os.environ[k] for k in _WORKER_ENV if k in os.environ}
        unique = f"{self._prefix}{name}-{self.starts.get(name, 0)}"  # a replacement never takes a dead one's name
        worker = RoleWorker.options(name=unique, max_restarts=self.config.launch.max_restarts,
                                    runtime_env={"env_vars": env}, **options).remote()  # fmt: skip
        self.workers[name] = worker
        return worker

    def _start(self, name: str, spec: RoleSpec) -> None:
        clear_failure(self.run.logs, name)
        self.starts[name] = self.starts.get(name, 0) + 1
        worker = self.workers[name]
        try:  # before `run`: an actor's calls execute in order, and `run` returns only at the end
            self.pids[name] = ray.get(worker.pid.remote(), timeout=300)
        except Exception:  # not placed in time, or died at once: the supervision loop sees its `run` fail
            self.pids.pop(name, None)
        self.calls[name] = worker.run.remote(spec)
        self.started_at[name] = time.time()
        self.run.write_processes(self.pids)
        self.state["starts"] = self.starts
        self.run.write_state(self.state)

    def _start_actor(self, actor_id: int) -> None:
        name = f"actor-{actor_id}"
        if name not in self.workers:
            self._worker(name, {"num_cpus": self.config.launch.actor_cpus, **self._actor_placement(actor_id)})
        spec = actor_spec(self.config, actor_id, self.starts.get(name, 0), self.replay, self.params, self.stop,
                          self._run_dir)  # fmt: skip
        self._start(name, spec)

    def _actor_placement(self, actor_id: int) -> dict[str, Any]:
        """Ray options that keep actor `actor_id` off the learner's node (`launch.actor_placement: apart`):
        a soft affinity to one of the other live nodes, taken in turn; {} with "any" or no other node."""
        if self.config.launch.actor_placement != "apart":
            return {}
        others = sorted(n["NodeID"] for n in ray.nodes() if n["Alive"] and n["NodeID"] != self.replay.node)
        if not others:
            return {}
        node = others[actor_id % len(others)]
        return {"scheduling_strategy": NodeAffinitySchedulingStrategy(node_id=node, soft=True)}

    def _start_evaluator(self) -> None:
        if "evaluator" not in self.workers:
            self._worker("evaluator", {"num_cpus": self.config.launch.actor_cpus})
        self._start("evaluator", EvaluatorSpec(self.config, self._run_dir, self.params, self.stop))

    def _start_learner(self, spaces: tuple[Any, Any]) -> None:
        self._worker("learner", self.learner_options)
        resume = None if self.resume_from is None else str(self.resume_from)
        self._start("learner", LearnerSpec(self.config, self._run_dir, spaces, self.replay, self.params, resume,
                                           self.stop, self.done, self.actors_stopped))  # fmt: skip

    @property
    def _run_dir(self) -> str:
        """Absolute: roles on other nodes find the run at the same path on the shared filesystem."""
        return str(self.run.path.resolve())

    @property
    def _prefix(self) -> str:
        return f"trail-{os.getpid()}-"  # unique per launcher, so two runs can share a cluster

    # ---- supervision ------------------------------------------------------------------------------------
    def _finished(self, name: str) -> tuple[bool, str]:
        """Whether the role's call has ended, and how (empty if it returned normally)."""
        ready, _ = ray.wait([self.calls[name]], timeout=0)
        if not ready:
            return False, ""
        try:
            ray.get(ready[0])
        except Exception as error:  # the worker died (killed, node lost) or the role raised
            return True, type(error).__name__
        return True, ""

    def _learner_failure(self) -> str | None:
        ended, how = self._finished("learner")
        if not ended:
            return None
        return self._failure("learner", f"ended ({how or 'returned'})")

    def _restart_dead(self) -> None:
        """Report every role whose call has ended, all in the same poll, then start each again once Ray says
        whether its worker came back. Nothing here waits: one slow restart must not hide another loss (a lost
        node takes several roles at once), nor keep the loop from the learner, the budget and the signals."""
        for name in list(self.calls):
            if name == "learner" or name in self.restarting:
                continue
            ended, how = self._finished(name)
            if not ended:
                continue
            reason = self._failure(name, f"ended ({how or 'returned'})")
            self._say(f"{reason}; restarting it (start {self.starts.get(name, 0) + 1})")
            self.restarting[name] = (self.workers[name].pid.remote(), time.monotonic() + _RESTART_SECONDS)
            self.started_at.pop(name, None)  # not watched for stalls until it starts again
        for name, (probe, deadline) in list(self.restarting.items()):
            back = self._came_back(name, probe, deadline)
            if back is None:
                continue
            del self.restarting[name]
            if not back:
                del self.workers[name]  # out of restarts (or never back): a new worker takes the role
            if name == "evaluator":
                self._start_evaluator()
            else:
                self._start_actor(int(name.split("-")[1]))

    def _came_back(self, name: str, probe: Any, deadline: float) -> bool | None:
        """Whether role `name`'s worker is up again (Ray restarts it up to launch.max_restarts times), is gone
        for good (False), or is not known yet (None; probed again on the next poll)."""
        ready, _ = ray.wait([probe], timeout=0)
        if not ready:
            return False if time.monotonic() > deadline else None
        try:
            ray.get(ready[0])
            return True
        except ray.exceptions.ActorDiedError:
            return False
        except ray.exceptions.RayError:  # restarting: unavailable for now
            if time.monotonic() > deadline:
                return False
            self.restarting[name] = (self.workers[name].pid.remote(), deadline)
            return None

    def _kill(self, name: str) -> None:
        ray.kill(self.workers[name], no_restart=False)  # Ray brings the worker back; its `run` call fails

    def _shutdown(self, code: int) -> int:
        """Actors and evaluator first, so the learner's final checkpoint sees a still replay, then the learner."""
        timeout = self.config.launch.stop_timeout
        others = [self.calls[n] for n in self.calls if n != "learner"]
        if others:
            ray.wait(others, num_returns=len(others), timeout=timeout)
        for name in [n for n in self.calls if n != "learner"]:
            if not self._finished(name)[0]:
                self._say(f"{name} did not stop within {timeout:g} s; killing it")
            ray.kill(self.workers[name], no_restart=True)
        self.actors_stopped.set()
        ready, _ = ray.wait([self.calls["learner"]], timeout=timeout + 60)  # the final checkpoint
        if not ready:
            self._say(f"the learner did not finish its final checkpoint within {timeout + 60:g} s; killing it")
            return 1
        _, how = self._finished("learner")
        if how:
            self.reason = self._failure("learner", f"ended with {how}")
            self._say(self.reason)
            return 1
        return code

    def _release(self) -> None:
        if self.tracking is not None:
            self.tracking.close(self._complete())
            self.tracking = None
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        if not ray.is_initialized():
            return
        for worker in self.workers.values():
            ray.kill(worker, no_restart=True)
        if self.replay_owner is not None:
            with contextlib.suppress(Exception):  # dead already: its process exit unlinked the shared memory
                ray.get(self.replay_owner.close.remote(), timeout=30)
            ray.kill(self.replay_owner, no_restart=True)
            self.replay_owner = None
        if self.group is not None:
            remove_placement_group(self.group)
            self.group = None
        if self.flags is not None:
            ray.kill(self.flags)
            self.flags = None
        ray.shutdown()  # also stops the local Ray this run started; a joined cluster keeps running


def run_ray(config: Config, run: RunDir, *, resume_from: Path | None = None, display: StatusDisplay | None = None,
            ) -> tuple[int, str]:  # fmt: skip
    """Run a prepared run dir on Ray (a private local instance, or the cluster at `launch.ray_address`); returns
    the exit code and why it ended."""
    launcher = RayLauncher(config, run, display, resume_from)
    return launcher.run_job(), launcher.reason
