"""Runs an experiment matrix as `trail-launch` child processes, at most `parallel` at a time, resumably.

A run whose run.json says it ended complete (by its budget or target) is skipped; one that stopped
before (Ctrl-C, a crash, a killed machine) is resumed with what is left of its wall budget; the rest
start fresh. Demonstrations are recorded once per task variant into ``DIR/demos`` and shared.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from trail.config import Config, ConfigError, load_config
from trail.experiments.analysis import summarize_run
from trail.experiments.archive import Archive, config_digest, record_run
from trail.experiments.ray_cells import RayCells, demand
from trail.experiments.spec import Budget, ExperimentSpec, RunSpec, SpecError
from trail.launch.rundir import RunDir, RunDirError
from trail.telemetry.metrics import MetricsFollower

_POLL_SECONDS = 0.5
_MIN_SECONDS_LEFT = 5.0  # a run with less wall budget left than this counts as finished
_BAR = 24


@dataclasses.dataclass
class Plan:
    """What to do with one run now: `start`, `resume` or `skip` (finished), and the wall seconds it has left."""

    run: RunSpec
    action: str
    config: Config
    seconds_left: float | None
    overrides: list[str]
    archived: bool = False  # skipped because the archive holds it


def plan_run(spec: ExperimentSpec, run: RunSpec, archive: Archive | None = None) -> Plan:
    """Decide from the archive and the run directory whether `run` is finished, to be resumed, or to be started
    (again). A run the archive holds at the same config digest is finished, wherever it ran."""
    overrides = spec.run_overrides(run)
    try:
        config = load_config(run.method.config, overrides)
    except ConfigError as error:
        raise SpecError(f"{run.label}: {error}") from None
    budget = spec.budget_of(run.method)
    if archive is not None and archive.get(run, config_digest(config)) is not None:
        return Plan(run, "skip", config, None, overrides, archived=True)
    rundir = RunDir(run.path)
    if not rundir.config_file.is_file():
        return Plan(run, "start", config, budget.wall_seconds, overrides)
    try:
        state = rundir.read_state()
    except RunDirError as error:
        raise SpecError(f"{run.label}: {error}") from None
    end = state.get("end") or {}
    if short_of_steps(budget, end):  # stopped by its wall-clock safety: incomplete, so run again from the start
        return Plan(run, "start", config, budget.wall_seconds, overrides)
    spent = float(state.get("wall_seconds", 0.0))
    left = None if budget.wall_seconds is None else budget.wall_seconds - spent
    steps_done = budget.learner_steps is not None and int(end.get("learner_step", 0)) >= budget.learner_steps
    if end.get("complete") or steps_done or (left is not None and left < _MIN_SECONDS_LEFT):
        return Plan(run, "skip", config, left, overrides)
    return Plan(run, "resume", config, left, overrides)


def short_of_steps(budget: Budget, end: dict[str, Any]) -> bool:
    """Whether a run that ended had a learner-step budget and stopped before it: its wall limit is only a safety
    then, and a run it stopped is incomplete (run again, never reported with fewer steps)."""
    steps = budget.learner_steps
    return bool(end.get("complete")) and steps is not None and int(end.get("learner_step", 0)) < steps


def launch_command(plan: Plan, demos: tuple[str, str | None] | None, where: Sequence[str] = ()) -> list[str]:
    """The `trail-launch` argument list of a plan (the same module the console script runs); `where` are the
    overrides that put it on a Ray cluster (`RayCells.overrides`)."""
    base = [sys.executable, "-m", "trail.cli.launch"]
    budget = [f"launch.max_wall_seconds={plan.seconds_left:.1f}"] if plan.seconds_left is not None else []
    budget += [o for o in plan.overrides if o.startswith("launch.max_learner_steps=")]
    if plan.action == "resume":
        return [*base, "--resume", str(plan.run.path), *_sets([*budget, *where])]
    sets = [*plan.overrides, *where]
    if demos is not None:
        sets += [f"replay.demos={demos[0]}"] + ([f"replay.holdout_demos={demos[1]}"] if demos[1] else [])
    force = ["--force"] if plan.run.path.exists() and any(plan.run.path.iterdir()) else []
    return [*base, "--config", str(plan.run.method.config), "--run-dir", str(plan.run.path), *force, *_sets(sets)]


def _sets(overrides: list[str]) -> list[str]:
    return [arg for override in overrides for arg in ("--set", override)]


def shared_demos(config: Config, out: Path, say: Callable[[str], None]) -> tuple[str, str | None] | None:
    """The demo datasets a new run trains from, recorded once into DIR/demos/<train>+<holdout>/ (None when
    the config names its own with replay.demos)."""
    from trail.launch.rundir import ensure_demos

    if config.replay.demos is not None:
        return None
    cfg = config.replay
    folder = out / "demos" / f"{cfg.demo_episodes}+{cfg.holdout_episodes}"
    paths = ensure_demos(config, RunDir(out), workers=2, say=say, demos_dir=folder)
    return paths.train, paths.holdout


def _stop_with_parent() -> None:
    """In a run's child process before it executes trail-launch: SIGINT when this driver dies (Linux's
    PR_SET_PDEATHSIG), so a killed driver leaves no run going on unsupervised."""
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGINT)


@dataclasses.dataclass
class _Running:
    plan: Plan
    process: subprocess.Popen
    log: TextIO
    follower: MetricsFollower
    started: float
    step: int = 0
    success: float | None = None
    best: float | None = None


class ExperimentRunner:
    """Executes the plans of one matrix; `run()` returns the exit code (0 all finished, 1 a run failed)."""

    def __init__(self, spec: ExperimentSpec, out: Path, stream: TextIO | None = None,
                 progress_seconds: float = 60.0, archive: Archive | None = None,
                 cells: RayCells | None = None):  # fmt: skip
        self.spec, self.out, self.archive, self.cells = spec, out, archive, cells
        self.stream = stream or sys.stdout
        self.progress_seconds = progress_seconds
        self.running: list[_Running] = []
        self.todo: list[Plan] = []
        self.retried: set[str] = set()  # on Ray, a cell whose run fails is run again once
        self.held: set[str] = set()  # runs found held by a launcher of an earlier session, said once each
        self.took: list[float] = []  # seconds of each run finished in this session, for the ETA
        self.demos: dict[int, tuple[str, str | None] | None] = {}
        self.failed: list[str] = []
        self.finished = 0
        self.interrupts = 0
        self.start_time = time.monotonic()

    def say(self, message: str) -> None:
        print(f"[trail-experiment] {message}", file=self.stream, flush=True)

    def run(self, plans: list[Plan]) -> int:
        todo = [plan for plan in plans if plan.action != "skip"]
        self.total, self.finished = len(plans), len(plans) - len(todo)
        for plan in plans:
            if plan.action == "skip":
                where = (
                    f"in the archive ({self.archive.path(plan.run)})" if plan.archived and self.archive else "before"
                )
                self.say(f"{plan.run.label}: finished {where}, skipped")
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            return self._loop(todo)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _fits(self, plan: Plan) -> bool:
        """Whether `plan` starts now: one of `spec.parallel` on this machine; on Ray, while the cluster's CPUs hold
        it beside the running cells (a cell alone always starts: one larger than the cluster was refused)."""
        if self.cells is None:
            return len(self.running) < self.spec.parallel
        used = sum(demand(entry.plan.config) for entry in self.running)
        return not self.running or used + demand(plan.config) <= self.cells.cpus + 1e-9

    def _next(self, todo: list[Plan]) -> Plan | None:
        """The first plan to start now, in order, passing over runs a launcher still holds (one that a killed
        driver left stopping, which ends by itself): None when the first free plan does not fit yet."""
        for plan in todo:
            pid = RunDir(plan.run.path).holder()
            if pid is not None:
                if plan.run.label not in self.held:
                    self.held.add(plan.run.label)
                    self.say(f"{plan.run.label}: waiting for the launcher still holding it (pid {pid}) to end")
                continue
            return plan if self._fits(plan) else None
        return None

    def _loop(self, todo: list[Plan]) -> int:
        # Every new run's demonstrations first (each dataset once), so no running run waits on a recording.
        starts = [plan for plan in todo if plan.action == "start"]
        self.demos = {id(plan): shared_demos(plan.config, self.out, self.say) for plan in starts}
        reported, self.todo = time.monotonic(), todo
        while (todo or self.running) and not (self.interrupts and not self.running):
            while todo and not self.interrupts and (plan := self._next(todo)) is not None:
                todo.remove(plan)
                self._start(plan)
            time.sleep(_POLL_SECONDS)
            for entry in list(self.running):
                self._follow(entry)
                if entry.process.poll() is not None:
                    self._finish(entry)
            if time.monotonic() - reported >= self.progress_seconds and self.running:
                reported = time.monotonic()
                for entry in self.running:
                    self.say(self._line(entry))
                self.say(self.bar())
        if self.interrupts:
            self.say(f"interrupted: {len(todo)} runs not started; re-run the same command to resume")
            return 130
        if self.failed:
            self.say(f"{len(self.failed)} runs failed: {', '.join(self.failed)} (logs in {self.out / 'logs'})")
            return 1
        return 0

    def _start(self, plan: Plan) -> None:
        demos = self.demos.get(id(plan))
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        name = f"{plan.run.task.replace('/', '-')}_{plan.run.method.name}_seed{plan.run.seed}.log"
        log = open(logs / name, "a")  # noqa: SIM115 (closed when the run ends)
        command = launch_command(plan, demos, self.cells.overrides(plan.config) if self.cells is not None else ())
        log.write(f"$ {' '.join(command)}\n")
        log.flush()
        # Its own session: a terminal's Ctrl-C reaches only this process, which stops the runs in order. A driver
        # killed outright stops them too (SIGINT, as a Ctrl-C would): the next run of the command resumes them.
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                   preexec_fn=_stop_with_parent)  # fmt: skip
        entry = _Running(plan, process, log, MetricsFollower(plan.run.path / "metrics.jsonl"), time.monotonic())
        entry.follower.new_rows()  # a resumed run's earlier rows are not this session's progress
        self.running.append(entry)
        left = "" if plan.seconds_left is None else f", {plan.seconds_left:.0f} s of budget left"
        self.say(f"{plan.run.label}: {'resumed' if plan.action == 'resume' else 'started'}{left} ({plan.run.path})")

    def _follow(self, entry: _Running) -> None:
        for row in entry.follower.new_rows():
            if row.get("role") == "learner" and row.get("learner_step") is not None:
                entry.step = int(row["learner_step"])
            elif row.get("role") == "evaluator" and row.get("eval_success") is not None:
                entry.success = float(row["eval_success"])
                entry.best = max(entry.best or 0.0, entry.success)

    def _finish(self, entry: _Running) -> None:
        self.running.remove(entry)
        entry.log.close()
        code = entry.process.returncode
        end = RunDir(entry.plan.run.path).read_state().get("end") or {}
        took = time.monotonic() - entry.started
        budget = self.spec.budget_of(entry.plan.run.method)
        if code == 0 and short_of_steps(budget, end):
            self.failed.append(entry.plan.run.label)
            outcome = (f"incomplete after {took:.0f} s: {end.get('reason', '')} at step {end.get('learner_step')} of"
                       f" {budget.learner_steps}; the next run of this command starts it again")  # fmt: skip
        elif code == 0 and end.get("complete"):
            self.finished += 1
            self.took.append(took)
            outcome = f"finished in {took:.0f} s ({end.get('reason', '')})"
            if self.archive is not None:
                run = entry.plan.run
                path = self.archive.put(record_run(run, summarize_run(run.path, complete=True)), run)
                outcome += f"; archived in {path}"
        elif self.interrupts:
            outcome = f"stopped after {took:.0f} s; it resumes on the next run of this command"
        elif self.cells is not None and entry.plan.run.label not in self.retried and \
                (again := plan_run(self.spec, entry.plan.run, self.archive)).action != "skip":  # fmt: skip
            self.retried.add(entry.plan.run.label)
            self.todo.insert(0, again)  # resumed from its newest checkpoint, or started again without one
            self.demos.setdefault(id(again), self.demos.get(id(entry.plan)))
            outcome = f"failed with exit code {code} after {took:.0f} s (log: {entry.log.name}); running it once more"
        else:
            self.failed.append(entry.plan.run.label)
            outcome = f"failed with exit code {code} after {took:.0f} s (log: {entry.log.name})"
        self.say(f"{self._line(entry)} — {outcome}")
        self.say(self.bar())

    def _line(self, entry: _Running) -> str:
        success = "-" if entry.success is None else f"{entry.success:.2f} (best {entry.best:.2f})"
        took = time.monotonic() - entry.started
        return f"{entry.plan.run.label}: step {entry.step}, eval success {success}, {took:.0f} s"

    def bar(self) -> str:
        done = self.finished + len(self.failed)
        filled = round(_BAR * done / max(self.total, 1))
        elapsed = int(time.monotonic() - self.start_time)
        clock = f"{elapsed // 3600}:{elapsed % 3600 // 60:02d}:{elapsed % 60:02d}"
        waiting = len(self.todo)
        return (f"[{'#' * filled}{'.' * (_BAR - filled)}] {done}/{self.total} runs done"
                f" ({len(self.failed)} failed), {len(self.running)} running, {waiting} waiting, {clock} elapsed"
                f"{self._eta(waiting)}")  # fmt: skip

    def _eta(self, waiting: int) -> str:
        """`, ETA h:mm:ss` from the runs finished in this session: their mean time, for the runs left, as many
        at a time as run now (nothing before the first finishes)."""
        if not self.took or not (waiting or self.running):
            return ""
        at_once = max(len(self.running), 1)
        mean = sum(self.took) / len(self.took)
        running_left = sum(max(mean - (time.monotonic() - entry.started), 0.0) for entry in self.running) / at_once
        seconds = int(running_left + mean * -(-waiting // at_once))
        return f", ETA {seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.interrupts += 1
        # The first signal lets every run checkpoint; a second makes each launcher exit at once.
        for entry in self.running:
            if entry.process.poll() is None:
                os.kill(entry.process.pid, signal.SIGINT)
        if self.interrupts == 1:
            self.say(f"{signal.Signals(signum).name} received: stopping {len(self.running)} runs (checkpointing)")
