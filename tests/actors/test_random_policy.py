"""TRAIL-Random's tables: paired random-policy episodes in the expert's setting and the agent's."""

from __future__ import annotations

import numpy as np

from trail.actors.random_policy import (
    demo_branches,
    fill_branch_tables,
    fill_random_tables,
    random_twins,
    recorded_variant,
)
from trail.config import validate_config
from trail.envs import env_from_config
from trail.launch.rundir import RunDir, demo_variant, ensure_demos
from trail.replay import LocalReplay
from trail.replay.client import episode_chunks


def test_random_tables_are_twins_that_differ_only_in_the_settings_appearance(tmp_path):
    # The diagnostic's setting: the expert's body another colour than the agent's.
    config = validate_config({
        "env": {"task": "jaco/reach", "observation": "features", "episode_length": 12,
                "variant": {"appearance": "agent"}},
        "learner": {"method": "trail", "batch_size": 16},
        "replay": {"constraint_source": "random", "random_episodes": 3, "demo_episodes": 3, "holdout_episodes": 0,
                   "constraint_batch_size": 8, "demo_variant": {"appearance": "expert"}},
    })  # fmt: skip
    demos = ensure_demos(config, RunDir(tmp_path), say=lambda _: None)
    assert recorded_variant(demos.train) == demo_variant(config)
    env = env_from_config(config.env)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space, random_capacity=3 * 13)
    try:
        assert fill_random_tables(config, replay, demos.train, seed=0) == 2 * 3 * 13
        expert, agent = (replay.tables[t].arrays for t in ("random_expert", "random_agent"))
        for arrays in (expert, agent):
            assert replay.tables["random_expert"].traffic()[0] == 3 * 12
            actions = arrays["action"][: 3 * 13][arrays["kind"][: 3 * 13] == 0]
            assert np.abs(actions).max() <= 1.0 and actions.std() > 0.3  # uniform in [-1, 1]
        # Twins: the same episodes, steps, actions and every feature of the world, frame by frame ...
        for key in ("episode", "step", "action"):
            np.testing.assert_array_equal(expert[key][: 3 * 13], agent[key][: 3 * 13], err_msg=key)
        for key in ("obs.task_state", "obs.prop_offsets", "obs.pinch_site_pos", "obs.arm_joint_pos"):
            np.testing.assert_allclose(expert[key][: 3 * 13], agent[key][: 3 * 13], atol=1e-6, err_msg=key)
        # ... apart from the body's colour, the one thing that tells the settings apart.
        colours = expert["obs.body_appearance"][: 3 * 13], agent["obs.body_appearance"][: 3 * 13]
        assert len(np.unique(colours[0], axis=0)) == len(np.unique(colours[1], axis=0)) == 1
        assert not np.array_equal(colours[0][0], colours[1][0])
        # Three episodes from three reset seeds: different targets.
        starts = expert["obs.task_state"][: 3 * 13][expert["step"][: 3 * 13] == 0]
        assert len(np.unique(starts.round(5), axis=0)) == 3
        episodes = _episodes(demos.train)
        replay.add_demonstrations(episodes)
        for chunk in episode_chunks(episodes[0].observations, episodes[0].actions, episodes[0].rewards, episode=7):
            replay.insert(chunk)  # some agent data, so the learner can sample
        batch = replay.sample(16, 8).batch
        assert batch.constraint_expert is not None and batch.constraint_agent is not None
        # The evaluator's colour-effect probe draws such twins of its own.
        twins = random_twins(config, demos.train, 2, seed=5)
        assert twins.episodes == 2 and len(twins.recorded["prop_offsets"]) == len(twins.replayed["prop_offsets"]) == 26
        np.testing.assert_allclose(twins.recorded["prop_offsets"], twins.replayed["prop_offsets"], atol=1e-6)
        assert np.all(twins.recorded["body_appearance"] == 1) and np.all(twins.replayed["body_appearance"] == 0)
    finally:
        replay.close()
        env.close()


def _episodes(path: str):
    from trail.demos.loading import load_episodes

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


def test_branches_start_at_demonstration_states_and_are_twins_in_the_two_bodies(tmp_path):
    config = validate_config({
        "env": {"task": "jaco/reach", "observation": "features", "episode_length": 12,
                "variant": {"appearance": "agent"}},
        "learner": {"method": "trail", "batch_size": 16},
        "replay": {"constraint_source": "branches", "branches": 6, "branch_length": 4, "demo_episodes": 3,
                   "holdout_episodes": 0, "constraint_batch_size": 8, "demo_variant": {"appearance": "expert"}},
    })  # fmt: skip
    demos = ensure_demos(config, RunDir(tmp_path), say=lambda _: None)
    recorded = _episodes(demos.train)
    branches = demo_branches(config, demos.train, 6, seed=0)
    assert len(branches) == 6
    demo_states = np.concatenate([e.observations["prop_offsets"] for e in recorded])
    for expert, agent, actions in branches:
        steps = len(actions)
        assert 1 <= steps <= 4 and len(expert["prop_offsets"]) == len(agent["prop_offsets"]) == steps + 1
        # The branch starts where a demonstration was, in both bodies ...
        assert np.isclose(demo_states, expert["prop_offsets"][0], atol=1e-5).all(axis=1).any()
        # ... and the same random actions take both to the same states; only the colour differs.
        np.testing.assert_allclose(expert["prop_offsets"], agent["prop_offsets"], atol=1e-5)
        assert np.all(expert["body_appearance"] == 1) and np.all(agent["body_appearance"] == 0)
    starts = {tuple(e["prop_offsets"][0].round(4)) for e, _, _ in branches}
    assert len(starts) > 1  # drawn at several times and demos, not always the reset
    env = env_from_config(config.env)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space, random_capacity=6 * 5)
    try:
        frames = fill_branch_tables(config, replay, demos.train, seed=0)
        assert frames == 2 * sum(len(a) + 1 for _, _, a in branches)  # the same branches for the same seed
        replay.add_demonstrations(recorded)
        for chunk in episode_chunks(recorded[0].observations, recorded[0].actions, recorded[0].rewards, episode=7):
            replay.insert(chunk)
        batch = replay.sample(16, 8).batch
        branch_offsets = np.concatenate([e["prop_offsets"] for e, _, _ in branches])
        for row in batch.constraint_expert["prop_offsets"].numpy():
            assert np.isclose(branch_offsets, row, atol=1e-6).all(axis=1).any()
    finally:
        replay.close()
        env.close()
