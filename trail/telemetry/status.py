"""The launcher's live view of a run, folded from metrics.jsonl rows: one status line on a terminal
(rich), a plain progress line every `plain_seconds` otherwise (CI logs)."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from typing import Any, TextIO


class RunStatus:
    """Totals over all processes of a run; actor rows restart from zero when an actor is restarted."""

    def __init__(self, max_steps: int, max_seconds: float, start_step: int = 0):
        self.max_steps, self.max_seconds = max_steps, max_seconds
        self.started = time.monotonic()
        self.learner_step, self.param_version, self.start_step = start_step, 0, start_step
        self.eval_success: float | None = None
        self.best_eval_success: float | None = None
        self._actors: dict[int, dict[str, Any]] = {}  # actor id -> latest row
        self._retired_steps = self._retired_episodes = 0  # totals of actors that were restarted
        self._first_env: tuple[float, int] | None = None

    def update(self, rows: Iterable[dict[str, Any]]) -> None:
        for row in rows:
            role = row.get("role")
            if role == "learner":
                self.learner_step = int(row.get("learner_step", self.learner_step))
                self.param_version = int(row.get("param_version", self.param_version))
            elif role == "evaluator" and row.get("eval_success") is not None:
                self.eval_success = float(row["eval_success"])
                self.best_eval_success = max(self.best_eval_success or 0.0, self.eval_success)
            elif role == "actor":
                previous = self._actors.get(int(row["actor_id"]))
                if previous is not None and row.get("actor_steps", 0) < previous.get("actor_steps", 0):
                    self._retired_steps += int(previous.get("actor_steps", 0))
                    self._retired_episodes += int(previous.get("episodes", 0))
                self._actors[int(row["actor_id"])] = row
                if self._first_env is None:
                    self._first_env = (time.monotonic(), self.env_steps)

    @property
    def env_steps(self) -> int:
        return self._retired_steps + sum(int(r.get("actor_steps", 0)) for r in self._actors.values())

    @property
    def episodes(self) -> int:
        return self._retired_episodes + sum(int(r.get("episodes", 0)) for r in self._actors.values())

    def line(self) -> str:
        elapsed = time.monotonic() - self.started
        updates = (self.learner_step - self.start_step) / max(elapsed, 1e-9)
        env_rate = 0.0
        if self._first_env is not None and time.monotonic() - self._first_env[0] >= 1.0:
            since, steps = self._first_env
            env_rate = (self.env_steps - steps) / (time.monotonic() - since)
        versions = [int(r.get("param_version", 0)) for r in self._actors.values()]
        lag = self.param_version - min(versions) if versions and self.param_version else 0
        success = "-" if self.eval_success is None else f"{self.eval_success:.2f}"
        left = max(0.0, self.max_seconds - elapsed)
        return (
            f"learner {self.learner_step}/{self.max_steps} ({updates:.2f} upd/s) | env {self.env_steps} steps "
            f"({env_rate:.0f}/s) | {self.episodes} episodes | eval success {success} | version lag {lag} | "
            f"{left:.0f} s left"
        )


class StatusDisplay:
    """Shows `RunStatus.line()`: live on a terminal, every `plain_seconds` as a plain line otherwise."""

    def __init__(self, stream: TextIO | None = None, plain_seconds: float = 10.0):
        self.stream = stream or sys.stdout
        self.live = None
        self.plain_seconds, self._printed = plain_seconds, 0.0
        if self.stream.isatty():
            from rich.console import Console
            from rich.live import Live

            self.live = Live("", console=Console(file=self.stream), refresh_per_second=4, transient=False)
            self.live.start()

    def refresh(self, status: RunStatus) -> None:
        if self.live is not None:
            self.live.update(status.line())
        elif time.monotonic() - self._printed >= self.plain_seconds:
            self._printed = time.monotonic()
            self.say(status.line())

    def say(self, message: str) -> None:
        """A line that stays (events: restarts, stop reasons), printed above the live line."""
        if self.live is not None:
            self.live.console.print(message, markup=False, highlight=False)
        else:
            print(f"[trail-launch] {message}", file=self.stream, flush=True)

    def close(self, status: RunStatus) -> None:
        if self.live is not None:
            self.live.update(status.line())
            self.live.stop()
            self.live = None
        else:
            self.say(status.line())
