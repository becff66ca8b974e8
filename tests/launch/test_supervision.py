"""What every backend's supervisor decides alike: a stalled actor is reported, then killed to be started again."""

from __future__ import annotations

import os
import time

from trail.actors.actor import heartbeat_file
from trail.config import validate_config
from trail.launch.lifeline import Heartbeat, alive_file, silent_for
from trail.launch.rundir import RunDir
from trail.launch.supervision import Supervisor


class Watched(Supervisor):
    """A supervisor without processes: it records what it was asked to kill and says into a list."""

    def __init__(self, config, run):
        super().__init__(config, run, None, None)
        self.killed: list[str] = []
        self.said: list[str] = []

    def _say(self, message: str) -> None:
        self.said.append(message)

    def _kill(self, name: str) -> None:
        self.killed.append(name)

    _start_learner = _start_actor = _start_evaluator = _learner_failure = _restart_dead = _shutdown = None


def _watched(tmp_path, sections: dict, started_ago: dict[str, float]) -> tuple[Watched, RunDir]:
    """A supervisor of a prepared run directory whose roles started `started_ago` seconds before now."""
    run = RunDir(tmp_path)
    run.prepare()
    watched = Watched(validate_config(sections), run)
    watched.started_at = {name: time.time() - ago for name, ago in started_ago.items()}
    return watched, run


def _silent(path, seconds: float) -> None:
    path.touch()
    then = time.time() - seconds
    os.utime(path, (then, then))


def test_a_silent_actor_is_reported_once_then_killed_past_the_second_threshold(tmp_path):
    launch = {"actors": 3, "stall_seconds": 5, "stall_restart_seconds": 20}
    watched, run = _watched(tmp_path, {"launch": launch}, {"actor-0": 100, "actor-1": 100, "actor-2": 2})  # 2: new
    Heartbeat(heartbeat_file(run.logs, 0))
    _silent(heartbeat_file(run.logs, 1), 8)
    watched._check_stalls()
    watched._check_stalls()
    assert len(watched.said) == 1 and watched.said[0].startswith("actor-1 has shown no sign of life for 8 s")
    assert watched.killed == []
    Heartbeat(heartbeat_file(run.logs, 1))  # it wakes up
    watched._check_stalls()
    assert watched.said[-1] == "actor-1 is alive again" and watched.killed == []
    _silent(heartbeat_file(run.logs, 1), 25)
    watched._check_stalls()
    assert watched.killed == ["actor-1"] and "killing it to start it again" in watched.said[-1]
    assert "actor-1" not in watched.started_at  # not judged again until its next start
    watched._check_stalls()
    assert watched.killed == ["actor-1"]


def test_a_heartbeat_touches_its_file_at_most_once_a_period(tmp_path):
    path = tmp_path / "actor-0.alive"
    beat = Heartbeat(path, period=60.0)
    _silent(path, 30)
    beat.beat()  # within the period: not touched again
    assert 29 < silent_for(path, 0.0) < 40
    assert silent_for(tmp_path / "missing", time.time() - 3) >= 3


def test_a_silent_evaluator_is_reported_and_killed_like_an_actor(tmp_path):
    launch = {"actors": 1, "stall_seconds": 5, "stall_restart_seconds": 20}
    watched, run = _watched(tmp_path, {"launch": launch}, {"actor-0": 100, "evaluator": 100})
    Heartbeat(heartbeat_file(run.logs, 0))
    _silent(alive_file(run.logs, "evaluator"), 8)
    watched._check_stalls()
    assert watched.said == [watched.said[0]] and watched.said[0].startswith("evaluator has shown no sign of life")
    _silent(alive_file(run.logs, "evaluator"), 25)
    watched._check_stalls()
    assert watched.killed == ["evaluator"] and "evaluator" not in watched.started_at
    # No evaluator runs without episodes: never judged.
    unwatched, _ = _watched(
        tmp_path / "no-eval", {"launch": {"actors": 1}, "eval": {"episodes": 0}}, {"evaluator": 1000}
    )
    unwatched._check_stalls()
    assert unwatched.killed == [] and unwatched.said == []


def test_a_role_still_starting_is_judged_by_start_seconds_not_by_the_stall_limits(tmp_path):
    # A slow machine or a cold node can take minutes to import and build envs before the first beat.
    launch = {"actors": 2, "stall_seconds": 5, "stall_restart_seconds": 20, "start_seconds": 120}
    watched, run = _watched(tmp_path, {"launch": launch}, {"actor-0": 100, "actor-1": 130, "evaluator": 50})
    _silent(heartbeat_file(run.logs, 1), 200)  # a beat of its previous start, before this one: still starting
    watched._check_stalls()
    assert watched.killed == ["actor-1"] and len(watched.said) == 1, watched.said
    assert watched.said[0].startswith("actor-1 has shown no sign of life in the 130 s since it was started")
    assert "launch.start_seconds = 120" in watched.said[0] and "actor-1" not in watched.started_at
    Heartbeat(heartbeat_file(run.logs, 0))  # actor-0 is up; from now on the stall limits judge it
    _silent(heartbeat_file(run.logs, 0), 8)
    watched._check_stalls()
    assert watched.said[-1].startswith("actor-0 has shown no sign of life for 8 s (launch.stall_seconds = 5")
    assert watched.killed == ["actor-1"]  # the evaluator, 50 s into its start without a beat, is left to start
    never, _ = _watched(tmp_path / "never", {"launch": {**launch, "start_seconds": None}}, {"actor-0": 10_000})
    never._check_stalls()
    assert never.killed == [] and never.said == []
