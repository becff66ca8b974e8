"""The local backend: actors, learner and evaluator as processes on one machine, meeting in shared memory.

The launcher owns the shared replay and parameter segments (and unlinks them however the run ends),
starts the processes, restarts an actor or the evaluator that dies, stops everything when the learner
dies, the step or time budget is spent, or on Ctrl-C / SIGTERM (a second Ctrl-C exits at once).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import time
from pathlib import Path
from typing import Any

from trail.config import Config
from trail.launch.roles import EvaluatorSpec, LearnerSpec, RoleSpec, actor_spec, run_role
from trail.launch.rundir import RunDir
from trail.launch.supervision import Supervisor
from trail.telemetry.proclog import clear_failure
from trail.telemetry.status import StatusDisplay


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "is still running"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


@dataclasses.dataclass
class _Child:
    name: str
    process: Any
    started: float


class LocalLauncher(Supervisor):
    """One run of the local backend; `run_job()` returns the process exit code (0: ended by budget or signal)."""

    def __init__(self, config: Config, run: RunDir, display: StatusDisplay | None = None,
                 resume_from: Path | None = None):  # fmt: skip
        super().__init__(config, run, display, resume_from)
        self.context = multiprocessing.get_context("spawn")
        self.stop, self.done, self.actors_stopped = (self.context.Event() for _ in range(3))
        self.children: dict[str, _Child] = {}
        self.replay: Any = None
        self.params: Any = None
        self.recorder: Any = None
        self.tracking: Any = None

    # ---- processes --------------------------------------------------------------------------------------
    def _start(self, name: str, spec: RoleSpec) -> None:
        clear_failure(self.run.logs, name)
        process = self.context.Process(target=run_role, args=(spec,), name=name, daemon=False)
        process.start()
        self.children[name] = _Child(name, process, time.monotonic())
        self.started_at[name] = time.time()
        self.starts[name] = self.starts.get(name, 0) + 1
        self.run.write_processes({n: c.process.pid for n, c in self.children.items()})
        self.state["starts"] = self.starts
        self.run.write_state(self.state)

    def _start_actor(self, actor_id: int) -> None:
        name = f"actor-{actor_id}"
        spec = actor_spec(self.config, actor_id, self.starts.get(name, 0), self.replay.handle, self.params.handle,
                          self.stop, str(self.run.path))  # fmt: skip
        self._start(name, spec)

    def _start_evaluator(self) -> None:
        self._start("evaluator", EvaluatorSpec(self.config, str(self.run.path), self.params.handle, self.stop))

    def _start_learner(self, spaces: tuple[Any, Any]) -> None:
        resume = None if self.resume_from is None else str(self.resume_from)
        spec = LearnerSpec(self.config, str(self.run.path), spaces, self.replay.handle, self.params.handle, resume,
                           self.stop, self.done, self.actors_stopped)  # fmt: skip
        self._start("learner", spec)

    # ---- the run ----------------------------------------------------------------------------------------
    def _on_signal(self, signum: int, frame: object) -> None:
        if self._first_interrupt(signum):
            return
        self._kill_all()
        self.recorder = self.tracking = None  # exit at once: the recording and trackers keep what they were sent
        self._release()
        os._exit(130)

    def _kill_all(self) -> None:
        for child in self.children.values():
            if child.process.is_alive():
                child.process.kill()

    def _release(self) -> None:
        if self.tracking is not None:
            self.tracking.close(self._complete())
            self.tracking = None
        for resource in (self.recorder, self.replay, self.params):
            if resource is not None:
                resource.close()

    def run_job(self) -> int:
        from trail.actors.actor import ActingNetworks
        from trail.params import SharedParameters
        from trail.replay.client import LocalReplay

        cfg = self.config
        spaces, random_capacity = self._task_spaces()
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.replay = LocalReplay.create(
                cfg.replay, *spaces, random_capacity=random_capacity, discount=cfg.learner.discount,
                seed=cfg.learner.seed, rate_limit_batch=cfg.learner.batch_size, rate_limit_chunk=cfg.actor.chunk_size,
            )  # fmt: skip
            self.params = SharedParameters.create(ActingNetworks(cfg, *spaces).bundle())
            self.recorder, self.tracking = self._recorder(), self._tracking()
            return self.supervise(spaces)
        finally:
            self._kill_all()
            self._release()
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _learner_failure(self) -> str | None:
        learner = self.children["learner"].process
        if learner.is_alive():
            return None
        return self._failure("learner", _exit_reason(learner.exitcode))

    def _restart_dead(self) -> None:
        for name, child in list(self.children.items()):
            if name == "learner" or child.process.is_alive():
                continue
            reason = self._failure(name, _exit_reason(child.process.exitcode))
            child.process.join()
            self._say(f"{reason}; restarting it (start {self.starts.get(name, 0) + 1})")
            if name == "evaluator":
                self._start_evaluator()
            else:
                self._start_actor(int(name.split("-")[1]))

    def _kill(self, name: str) -> None:
        self.children[name].process.kill()  # SIGKILL ends a SIGSTOPped process too

    def _shutdown(self, code: int) -> int:
        """Actors and evaluator first (so the learner's final checkpoint sees a still replay), then the learner."""
        timeout = self.config.launch.stop_timeout
        others = [c for n, c in self.children.items() if n != "learner"]
        deadline = time.monotonic() + timeout
        for child in others:
            child.process.join(max(0.0, deadline - time.monotonic()))
        for child in others:
            if child.process.is_alive():
                self._say(f"{child.name} did not stop within {timeout:g} s; killing it")
                child.process.kill()
                child.process.join()
        self.actors_stopped.set()
        learner = self.children["learner"].process
        learner.join(timeout)
        if learner.is_alive():
            self._say(f"the learner did not finish its final checkpoint within {timeout:g} s; killing it")
            learner.kill()
            learner.join()
            return 1
        if code == 0 and learner.exitcode != 0:
            self.reason = self._failure("learner", _exit_reason(learner.exitcode))
            self._say(self.reason)
            return 1
        return code


def run_local(config: Config, run: RunDir, *, resume_from: Path | None = None, display: StatusDisplay | None = None,
              ) -> tuple[int, str]:  # fmt: skip
    """Run a prepared run dir (config and demos in place) on this machine; returns the exit code and why it
    ended."""
    launcher = LocalLauncher(config, run, display, resume_from)
    return launcher.run_job(), launcher.reason
