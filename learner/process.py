"""The learner as a process of the local backend: demos in, checkpoints out, rows into metrics.jsonl.

It resumes from a checkpoint (networks, optimisers, targets, RNGs, parameter version, replay contents and
sampler state), trains until `launch.max_learner_steps` or until the launcher's stop event, and writes a
final checkpoint once the actors have stopped writing, so the saved replay is exactly what was trained on.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

import torch

from trail.config import Config, config_to_yaml, constraint_set_size
from trail.launch.lifeline import become_role
from trail.learner.checkpoint import (
    REPLAY_FILE,
    checkpoint_path,
    load_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)
from trail.learner.learner import Learner
from trail.learner.loop import LearnerLoop
from trail.replay.sampler import ReplayError
from trail.telemetry.media import save_media
from trail.telemetry.metrics import MetricsWriter

_WAIT_NOTE_SECONDS = 30.0


def learner_threads(config: Config) -> int:
    """Torch threads for the learner: `learner.threads`, or the cores the actors and evaluator leave free
    (oversubscribed cores slow every process down many times over, not just the learner)."""
    if config.learner.threads is not None:
        return config.learner.threads
    others = config.launch.actors + (1 if config.eval.episodes > 0 else 0)
    return max(1, (os.cpu_count() or 1) - others)


def uses_random_tables(config: Config) -> bool:
    """Whether TRAIL's constraining sets come from the random tables (random-policy episodes or branches)."""
    return constraint_set_size(config) > 0 and config.replay.constraint_source in ("random", "branches")


def random_table_frames(config: Config) -> int:
    """The capacity each random table needs (0: none)."""
    if not uses_random_tables(config):
        return 0
    replay = config.replay
    if replay.constraint_source == "branches":
        return replay.branches * (replay.branch_length + 1)
    return replay.random_episodes * (config.env.episode_length + 1)


class LearnerRun:
    """Wires a `Learner` to the replay, the parameter source, checkpoints and metrics for one run."""

    def __init__(self, config: Config, learner: Learner, replay: Any, params: Any, run: Any, log: logging.Logger):
        self.config, self.learner, self.replay, self.params, self.run, self.log = (
            config, learner, replay, params, run, log
        )  # fmt: skip
        self.loop = LearnerLoop(config, learner, replay, params)
        self.writer = MetricsWriter(run.metrics_file)
        self.media_due = 0  # the learner step from which the next logged row carries constraining-set images

    def restore(self, checkpoint: str) -> None:
        file = resolve_checkpoint(checkpoint)
        state = load_checkpoint(file)
        self.learner.load_state_dict(state["learner"])
        if (file.parent / REPLAY_FILE).is_file():
            from trail.replay.checkpoint import load_replay

            load_replay(self.replay, file.parent / REPLAY_FILE)
        self.log.info("resumed from %s at learner step %d, parameter version %d", file.parent, self.learner.steps,
                      self.learner.param_version)  # fmt: skip

    def checkpoint(self, final: bool = False) -> None:
        """Save the learner (and replay); a final one at the step of a periodic one reuses it instead."""
        launch = self.config.launch
        existing = checkpoint_path(self.run.checkpoints, self.learner.steps)
        if final and existing.is_dir():
            self.log.info("final checkpoint: %s already holds step %d", existing.name, self.learner.steps)
            return
        state = {"learner": self.learner.state_dict(), "config": config_to_yaml(self.config)}
        replay = self.replay if launch.checkpoint_replay else None
        start = time.monotonic()
        path = save_checkpoint(self.run.checkpoints, state, replay, keep=launch.keep_checkpoints)
        self.log.info("checkpoint %s (%.1f s)", path.name, time.monotonic() - start)

    def _media(self, step: int) -> dict[str, str]:
        """{"media": path} of the constraining sets' frames when the image period is due, else {}."""
        rerun = self.config.rerun
        if not rerun.record or rerun.image_period == 0 or step < self.media_due or self.loop.last_batch is None:
            return {}
        self.media_due = (step // rerun.image_period + 1) * rerun.image_period
        arrays = self.learner.constraint_media(self.loop.last_batch)
        return {} if arrays is None else {"media": save_media(self.run.path, f"learner-{step:09d}", arrays)}

    def train(self, should_stop: Any) -> bool:
        """Steps until the step budget (True) or `should_stop()` (False)."""
        launch = self.config.launch
        if self.params.version() != self.learner.param_version or self.learner.param_version == 0:
            self.loop.publish()
        noted = time.monotonic()
        active = []  # the TRAIL constraint's indicator on every step since the last row
        while self.learner.steps < launch.max_learner_steps:
            if should_stop():
                return False
            try:
                row = self.loop.step(timeout=0.5)
            except ReplayError as error:  # waiting for min_size or for the actors to keep the sample/insert ratio
                if time.monotonic() - noted > _WAIT_NOTE_SECONDS:
                    noted = time.monotonic()
                    self.log.info("waiting for data at step %d: %s", self.learner.steps, error)
                continue
            step = self.learner.steps
            if "constraint_active" in row:
                active.append(row["constraint_active"])
            if self.learner.reports(step):
                if active:
                    row["constraint_active_share"] = sum(active) / len(active)
                    active.clear()
                row["actor_steps"] = self.replay.tables["agent"].traffic()[0]
                row["replay_size"] = self.replay.size()
                self.writer.write(row | self._media(step))
            if step % launch.checkpoint_period == 0:
                self.checkpoint()
        return True


def learner_process(config: Config, run_dir: str, spaces: tuple[Any, Any], replay_handle: Any, params_handle: Any,
                    resume_from: str | None, stop: Any, done: Any, actors_stopped: Any) -> None:  # fmt: skip
    """Spawn entry point: sets `done` when the step budget is reached, checkpoints once `actors_stopped`."""
    from trail.demos.datasets import load_demos
    from trail.launch.rundir import RunDir
    from trail.telemetry.proclog import record_failure, setup_process_logging

    become_role()
    torch.set_num_threads(learner_threads(config))
    run = RunDir(run_dir)
    log = setup_process_logging(run.logs, "learner")
    replay = params = None
    try:
        demos = run.demo_paths()
        replay = replay_handle.connect(discount=config.learner.discount, seed=config.learner.seed)
        count = replay.add_demonstrations(load_demos(demos.train, config.env))
        learner = Learner(config, *spaces)
        params = params_handle.connect()
        job = LearnerRun(config, learner, replay, params, run, log)
        log.info("%d demonstrations from %s; method %s on %s, encoders %s, precision %s", count, demos.train,
                 config.learner.method, learner.device, "compiled" if learner.compiled else "eager",
                 learner.precision or torch.float32)  # fmt: skip
        if resume_from is not None:
            job.restore(resume_from)
        elif uses_random_tables(config):
            from trail.actors.random_policy import fill_branch_tables, fill_random_tables

            fill = fill_branch_tables if config.replay.constraint_source == "branches" else fill_random_tables
            frames = fill(config, replay, demos.train, seed=config.learner.seed)
            log.info("recorded %d %s frames for the constraining sets", frames, config.replay.constraint_source
                     .replace("random", "random-policy").replace("branches", "demo-branch"))  # fmt: skip
        finished = job.train(stop.is_set)
        if finished:
            done.set()
            log.info("reached launch.max_learner_steps = %d", config.launch.max_learner_steps)
        if not actors_stopped.wait(config.launch.stop_timeout):
            log.warning("actors still running after %.0f s; checkpointing anyway", config.launch.stop_timeout)
        job.checkpoint(final=True)
        job.writer.close()
    except Exception as error:
        log.exception("learner failed")
        record_failure(run.logs, "learner", error)
        raise
    finally:
        if replay is not None:
            replay.close()
        if params is not None:
            params.close()
