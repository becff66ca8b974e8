"""What every launcher backend does the same way: watch the run, decide when it ends, keep run.json current.

A backend subclasses `Supervisor` and supplies how each role starts, how a dead learner shows, how dead
actors are restarted and how the roles are stopped; `supervise` is the loop around those.
"""

from __future__ import annotations

import abc
import logging
import os
import shutil
import signal
import time
from pathlib import Path
from typing import Any

from trail.config import Config
from trail.launch.rundir import RunDir
from trail.telemetry.metrics import MetricsFollower
from trail.telemetry.proclog import last_failure
from trail.telemetry.status import RunStatus, StatusDisplay

log = logging.getLogger("trail.launch")
_STATE_SECONDS = 10.0
_POLL_SECONDS = 0.2
_FULL_DISK_BYTES = 1 << 20  # less free than this, and a role that left no cause is taken to have met a full disk


class Supervisor(abc.ABC):
    """One run; subclasses set `stop` and `done` (events with set / is_set) before `supervise`."""

    stop: Any
    done: Any

    def __init__(self, config: Config, run: RunDir, display: StatusDisplay | None, resume_from: Path | None):
        self.config, self.run, self.display, self.resume_from = config, run, display, resume_from
        self.state = run.read_state()
        self.starts: dict[str, int] = dict(self.state.get("starts", {}))
        self.started_at: dict[str, float] = {}  # role name -> time.time() of its current start
        self.stalled: set[str] = set()  # actors reported as stalled and not heard from since
        self.reason = ""
        self.interrupts = 0

    def _first_interrupt(self, signum: int) -> bool:
        """Count a SIGINT/SIGTERM; on the first once the run is set up, ask for a checkpointed stop and say so
        (True). A second one is the caller's to end at once (False)."""
        self.interrupts += 1
        if self.interrupts > 1 or self.stop is None:
            return False
        if not self.stop.is_set():  # a signal during the stop does not rename why the run ended
            self.reason = f"{signal.Signals(signum).name} received"
        self.stop.set()
        if self.display is not None:
            self.display.say(f"{self.reason}: stopping (checkpointing); Ctrl-C again to exit at once")
        return True

    @abc.abstractmethod
    def _start_learner(self, spaces: tuple[Any, Any]) -> None: ...

    @abc.abstractmethod
    def _start_actor(self, actor_id: int) -> None:
        """Start (or start again, with the next seed stream) actor `actor_id`."""

    @abc.abstractmethod
    def _start_evaluator(self) -> None: ...

    @abc.abstractmethod
    def _learner_failure(self) -> str | None:
        """Why the learner is gone (a stop reason), or None while it runs."""

    @abc.abstractmethod
    def _restart_dead(self) -> None:
        """Start again every actor or evaluator that has ended."""

    @abc.abstractmethod
    def _kill(self, name: str) -> None:
        """End role `name` at once (a stalled actor); `_restart_dead` then starts it again."""

    @abc.abstractmethod
    def _shutdown(self, code: int) -> int:
        """Stop the roles (actors first, then the learner's final checkpoint); the run's exit code."""

    def _task_spaces(self) -> tuple[tuple[Any, Any], int]:
        """The task's observation and action spaces, and the random-policy tables' capacity (0: none)."""
        from trail.envs import env_from_config
        from trail.learner.process import random_table_frames

        cfg = self.config
        # Every role inherits this: OpenMP threads that spin while waiting take the cores the other processes
        # need (measured: the learner 3-5x slower beside polling actors without it).
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        env = env_from_config(cfg.env, seed=cfg.launch.seed)
        spaces = (env.observation_space, env.action_space)
        env.close()
        random = random_table_frames(cfg)
        return spaces, random

    def _failure(self, name: str, how: str) -> str:
        """One line on a role that ended: which, how, the cause it left (`record_failure`) and where its log is."""
        cause = last_failure(self.run.logs, name)
        if cause is None and shutil.disk_usage(self.run.path).free < _FULL_DISK_BYTES:
            cause = f"the disk of {self.run.path} is full"
        role = "the learner" if name == "learner" else name
        return f"{role} {how}" + (f": {cause}" if cause else "") + f" (see {self.run.logs / name}.log)"

    def _check_stalls(self) -> None:
        """Report each actor, and the evaluator, silent for `launch.stall_seconds` (once per stall); kill one
        silent past `launch.stall_restart_seconds`, so that it is started again. A role that has not yet beaten
        since its start is starting, not stalled: only `launch.start_seconds` without a beat has it restarted."""
        from trail.launch.lifeline import alive_file, beaten_since, silent_for

        cfg = self.config.launch
        names = [f"actor-{actor_id}" for actor_id in range(cfg.actors)]
        for name in [*names, *(["evaluator"] if self.config.eval.episodes > 0 else [])]:
            if name not in self.started_at:
                continue
            heartbeat, started = alive_file(self.run.logs, name), self.started_at[name]
            silent = silent_for(heartbeat, started)
            if not beaten_since(heartbeat, started):
                if cfg.start_seconds is not None and silent >= cfg.start_seconds:
                    self._say(f"{name} has shown no sign of life in the {silent:.0f} s since it was started "
                              f"(launch.start_seconds = {cfg.start_seconds:g}; see {self.run.logs / name}.log): "
                              "killing it to start it again")  # fmt: skip
                    del self.started_at[name]
                    self._kill(name)
                continue
            if silent < cfg.stall_seconds:
                if name in self.stalled:
                    self.stalled.discard(name)
                    self._say(f"{name} is alive again")
                continue
            if name not in self.stalled:
                self.stalled.add(name)
                self._say(f"{name} has shown no sign of life for {silent:.0f} s (launch.stall_seconds = "
                          f"{cfg.stall_seconds:g}; see {self.run.logs / name}.log)")  # fmt: skip
            if cfg.stall_restart_seconds is not None and silent >= cfg.stall_restart_seconds:
                self._say(f"{name} silent for {silent:.0f} s (launch.stall_restart_seconds = "
                          f"{cfg.stall_restart_seconds:g}): killing it to start it again")  # fmt: skip
                self.stalled.discard(name)
                del self.started_at[name]  # until its next start
                self._kill(name)

    def _say(self, message: str) -> None:
        log.info(message)
        if self.display is not None:
            self.display.say(message)

    def supervise(self, spaces: tuple[Any, Any]) -> int:
        cfg = self.config
        status = RunStatus(cfg.launch.max_learner_steps, cfg.launch.max_wall_seconds, self._resumed_step())
        follower = MetricsFollower(self.run.metrics_file)
        follower.new_rows()  # a resumed run's old rows are history, not this run's progress
        self._start_learner(spaces)
        for actor_id in range(cfg.launch.actors):
            self._start_actor(actor_id)
        if cfg.eval.episodes > 0:
            self._start_evaluator()
        started = time.monotonic()
        deadline = started + cfg.launch.max_wall_seconds
        wall_before, saved = float(self.state.get("wall_seconds", 0.0)), started
        self.state.pop("end", None)  # a resumed run is running again until it writes its new end
        code, complete = 0, False
        while not self.stop.is_set():
            time.sleep(_POLL_SECONDS)
            status.update(follower.new_rows())
            if time.monotonic() - saved > _STATE_SECONDS:  # so a killed launcher still leaves its wall time
                saved = time.monotonic()
                self._save_wall(wall_before + saved - started)
            if self.display is not None:
                self.display.refresh(status)
            failure = None if self.done.is_set() else self._learner_failure()
            if self.done.is_set():
                self.reason = f"reached launch.max_learner_steps = {cfg.launch.max_learner_steps}"
            elif failure is not None:
                self.reason, code = failure, 1
            elif (target := cfg.launch.target_success) is not None and (status.best_eval_success or 0.0) >= target:
                self.reason = f"an evaluation reached launch.target_success = {target:g}"
            elif time.monotonic() > deadline:
                self.reason = f"reached launch.max_wall_seconds = {cfg.launch.max_wall_seconds:g}"
            else:
                self._restart_dead()
                self._check_stalls()
                continue
            complete = code == 0  # a budget or the target ended it (not a signal, not a dead learner)
            self.stop.set()
        self._say(f"stopping: {self.reason}")
        code = self._shutdown(code)
        status.update(follower.new_rows())
        self.state["end"] = {"reason": self.reason, "complete": complete and code == 0, "code": code,
                             "learner_step": status.learner_step, "time": time.time()}  # fmt: skip
        self._save_wall(wall_before + time.monotonic() - started)
        if self.display is not None:
            self.display.close(status)
        return code

    def _save_wall(self, seconds: float) -> None:
        """run.json's `wall_seconds`: the supervised time of this run over all its resumes."""
        self.state["wall_seconds"] = round(seconds, 1)
        self.run.write_state(self.state)

    def _recorder(self) -> Any:
        """The Rerun recorder of DIR/recording.rrd (None when rerun.record is off)."""
        if not self.config.rerun.record:
            return None
        from trail.telemetry.recording import RunRecorder

        rerun = self.config.rerun
        return RunRecorder(self.run.path, rerun.stream, max_rows_per_second=rerun.max_rows_per_second).start()

    def _tracking(self) -> Any:
        """The forwarder of metrics.jsonl to the trackers the config chooses (None when it chooses none)."""
        from trail.tracking.forwarder import TrackingForwarder, chosen

        if not chosen(self.config.tracking):
            return None
        return TrackingForwarder(self.run.path, self.config, self._say).start()

    def _complete(self) -> bool:
        """Whether the run ended by its budget or target (what a tracker's run is closed as)."""
        return bool(self.state.get("end", {}).get("complete"))

    def _resumed_step(self) -> int:
        from trail.learner.checkpoint import checkpoint_step

        return 0 if self.resume_from is None else checkpoint_step(self.resume_from)
