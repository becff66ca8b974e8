"""A teleoperation session: episodes run, restart, discard and keep; kept ones are staged, resumed and written."""

from __future__ import annotations

from pathlib import Path

import minari
import numpy as np
import pytest

from trail.config import validate_config
from trail.demos.episodes import DemoError
from trail.demos.loading import load_episodes
from trail.launch.rundir import RunDir, ensure_demos
from trail.replay import LocalReplay
from trail.tasks import make
from trail.teleop.commands import Command
from trail.teleop.session import ENDED, PAUSED, READY, RUNNING, TeleopSession, splits

VARIANT = {"episode_length": 4}
TRAIN, HOLDOUT = "trail/jaco-lift-episode_length4/teleop-v0", "trail/jaco-lift-episode_length4/teleop-holdout-v0"


def _session(root: Path, episodes: int = 2, holdout: int = 1) -> TeleopSession:
    wanted = splits("jaco/lift", VARIANT, episodes, holdout, seed=5)
    return TeleopSession("jaco/lift", VARIANT, wanted, root, view_size=0)


def _run(session: TeleopSession, command: Command | None = None) -> None:
    command = command or Command(x=1.0)
    while session.state in (READY, RUNNING):
        session.step(command)


def test_splits_name_teleop_datasets_beside_the_scripted_ones():
    train, holdout = splits("jaco/lift_distracted", {}, 3, 2, seed=7)
    assert (train.dataset_id, train.wanted, train.first_seed) == ("trail/jaco-lift-distractors2/teleop-v0", 3, 7)
    assert (holdout.dataset_id, holdout.first_seed) == ("trail/jaco-lift-distractors2/teleop-holdout-v0", 1_000_007)
    assert [s.name for s in splits("jaco/lift", {}, 3, 0, seed=0)] == ["train"]


def test_restart_discard_pause_and_keep(tmp_path):
    session = _session(tmp_path)
    first = session.view().copy()
    assert session.state == READY and session.seed == 5 and first.shape == (64, 64, 3)
    session.step(Command(x=1.0))
    session.pause()
    session.step(Command(x=1.0))  # paused: no step
    assert session.state == PAUSED and session.status()["step"] == 1
    session.resume()
    assert session.state == RUNNING
    session.restart()  # same seed: the same first frame
    assert session.seed == 5 and session.status()["step"] == 0 and np.array_equal(session.view(), first)
    assert not session.keep()  # not finished
    session.discard()
    assert session.seed == 6 and session.discarded == 1 and not np.array_equal(session.view(), first)
    _run(session)
    assert session.state == ENDED and session.status()["step"] == 4
    session.step(Command(x=1.0))  # an ended episode takes no more steps
    assert session.status()["step"] == 4
    assert session.keep() and session.status()["kept"] == {"train": 1, "holdout": 0} and session.seed == 7
    assert len(session.staging.files("train")) == 1


def test_a_still_step_queued_before_a_discard_does_not_start_the_next_episode(tmp_path):
    # The server's loop decides to step a running episode, and a discard can land before that step does.
    session = _session(tmp_path)
    session.step(Command(x=1.0))
    session.discard()
    session.step(Command())
    assert session.state == READY and session.status()["step"] == 0
    session.step(Command(grip=1.0))  # gripping starts it, as moving does
    assert session.state == RUNNING and session.status()["step"] == 1


def test_an_interrupted_session_resumes_with_its_kept_episodes_and_writes_when_complete(tmp_path, monkeypatch):
    session = _session(tmp_path)
    _run(session, Command(y=1.0, grip=1.0))
    session.keep()
    kept = session.kept["train"][0]
    session.close()  # interrupted here: nothing is written, the episode is staged

    session = _session(tmp_path)
    assert session.resumed == 1 and session.seed == 6 and session.split.name == "train"
    assert not (tmp_path / TRAIN).exists()
    for command in (Command(z=1.0), Command(yaw=-1.0)):  # the second train episode, then the holdout one
        _run(session, command)
        session.keep()
    assert session.done and session.status()["kept"] == {"train": 2, "holdout": 1}
    paths = session.write(latency={"count": 3, "median_ms": 40.0})
    assert paths == [tmp_path / TRAIN, tmp_path / HOLDOUT] and not (tmp_path / ".trail-teleop").exists()

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset = minari.load_dataset(TRAIN)
    assert dataset.total_episodes == 2 and dataset.total_steps == 8
    assert dataset.storage.metadata["algorithm_name"] == "trail.teleop"
    assert dataset.storage.metadata["trail_teleop_latency_ms"]["median_ms"] == 40.0
    episodes = load_episodes(TRAIN, tmp_path)
    assert [e.seed for e in episodes] == [5, 6]
    assert [e.seed for e in load_episodes(HOLDOUT, tmp_path)] == [1_000_005]
    first = episodes[0]
    for key, value in kept.observations.items():  # staged and written losslessly
        np.testing.assert_array_equal(first.observations[key], value)
    np.testing.assert_array_equal(first.commands, np.tile([0.0, 1.0, 0.0, 0.0, 1.0], (4, 1)))
    assert (dataset.storage.metadata["trail_task"], dataset.storage.metadata["trail_variant"]) == ("jaco/lift", VARIANT)


def test_more_staged_episodes_than_wanted_is_refused(tmp_path):
    session = _session(tmp_path, episodes=2)
    for _ in range(2):
        _run(session)
        session.keep()
    session.close()
    with pytest.raises(DemoError, match="holds 2 kept train episodes, more than the 1 asked for"):
        _session(tmp_path, episodes=1)


def test_the_replay_takes_a_teleoperated_dataset_as_it_takes_a_scripted_one(tmp_path):
    variant = {"image_size": 24, "episode_length": 6}
    session = TeleopSession("jaco/lift", variant, splits("jaco/lift", variant, 2, 0, seed=0), tmp_path, view_size=0)
    for command in (Command(x=1.0), Command(z=1.0, grip=1.0)):
        _run(session, command)
        session.keep()
    (path,) = session.write()
    config = validate_config({"env": {"image_size": 24, "episode_length": 6},
                              "replay": {"capacity": 200, "demos": str(path), "constraint_frames": 2}})  # fmt: skip
    assert ensure_demos(config, RunDir(tmp_path / "run")).train == str(path)
    env = make("jaco/lift", **variant)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space, discount=0.99)
    try:
        assert replay.add_demonstrations_from([config.replay.demos]) == 2
        stored = replay.demos.arrays["obs.pixels_front"][: 2 * 7]
        recorded = np.concatenate([e.observations["pixels_front"] for e in load_episodes(path)])
        np.testing.assert_array_equal(stored, recorded)
    finally:
        replay.close()
