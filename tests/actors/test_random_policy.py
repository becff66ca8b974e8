"""TRAIL-Random's tables: random-policy episodes in the expert's setting (demo starts) and the agent's."""

from __future__ import annotations

import numpy as np

from trail.actors.random_policy import fill_random_tables, recorded_variant
from trail.config import validate_config
from trail.replay import LocalReplay
from trail.replay.client import episode_chunks
from trail.rundir import RunDir, demo_variant, ensure_demos
from trail.tasks.factory import env_from_config


def test_random_tables_hold_whole_random_episodes_from_demo_starts_and_agent_starts(tmp_path):
    config = validate_config({
        "env": {"task": "jaco/reach", "observation": "features", "episode_length": 12},
        "learner": {"method": "trail", "batch_size": 16},
        "replay": {"constraint_source": "random", "random_episodes": 3, "demo_episodes": 3, "holdout_episodes": 0,
                   "constraint_batch_size": 8},
    })  # fmt: skip
    demos = ensure_demos(config, RunDir(tmp_path), say=lambda _: None)
    assert recorded_variant(demos.train) == demo_variant(config)
    env = env_from_config(config.env)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space, random_capacity=3 * 13)
    try:
        assert fill_random_tables(config, replay, demos.train, seed=0) == 2 * 3 * 13
        starts = {}
        for table in ("random_expert", "random_agent"):
            storage = replay.tables[table]
            assert storage.traffic()[0] == 3 * 12
            first = storage.arrays["step"][: 3 * 13] == 0
            starts[table] = storage.arrays["obs.task_state"][: 3 * 13][first]
            actions = storage.arrays["action"][: 3 * 13][storage.arrays["kind"][: 3 * 13] == 0]
            assert np.abs(actions).max() <= 1.0 and actions.std() > 0.3  # uniform in [-1, 1]
        episodes = _episodes(demos.train)
        replay.add_demonstrations(episodes)
        for chunk in episode_chunks(episodes[0].observations, episodes[0].actions, episodes[0].rewards, episode=7):
            replay.insert(chunk)  # some agent data, so the learner can sample
        demo_starts = np.stack([e.observations["task_state"][0] for e in episodes])
        # Expert-setting episodes start where demonstrations started; agent-setting ones from fresh resets.
        for start in starts["random_expert"]:
            assert np.isclose(demo_starts, start, atol=1e-5).all(axis=1).any()
        assert not any(np.isclose(demo_starts, s, atol=1e-5).all(axis=1).any() for s in starts["random_agent"])
        batch = replay.sample(16, 8).batch
        assert batch.constraint_expert is not None and batch.constraint_agent is not None
    finally:
        replay.close()
        env.close()


def _episodes(path: str):
    from trail.tasks.demos import load_episodes

    return load_episodes(path)


def test_run_demos_are_recorded_once_and_kept_by_force(tmp_path):
    config = validate_config({
        "env": {"task": "jaco/reach", "observation": "features", "episode_length": 25},
        "replay": {"demo_episodes": 2, "holdout_episodes": 1},
    })  # fmt: skip
    run, said = RunDir(tmp_path / "run"), []
    run.prepare()
    first = ensure_demos(config, run, say=said.append)
    assert len(said) == 2 and first.holdout is not None
    (run.metrics_file).write_text("{}\n")
    run.prepare(force=True)  # the previous run's files go, its recorded demos stay
    assert not run.metrics_file.exists()
    assert ensure_demos(config, run, say=said.append) == first and len(said) == 2
