"""The actor loop against the real env, replay and parameter source: chunks, versions, noise, stopping."""

from __future__ import annotations

import multiprocessing

import numpy as np
import torch

from trail.actors.actor import EPISODE_ID_STRIDE, Actor, actor_process
from trail.config import validate_config
from trail.learner.learner import Learner
from trail.params import SharedParameters
from trail.replay import LocalReplay
from trail.tasks.factory import env_from_config


def setup(method: str = "d4pgfd", **actor):
    config = validate_config(
        {
            "env": {"task": "jaco/reach", "observation": "features", "episode_length": 30},
            "learner": {"method": method, "device": "cpu", "encoder_channels": [8, 8, 8],
                        "policy_hidden_sizes": [32], "critic_hidden_sizes": [32]},
            "discriminator": {"encoder_channels": [8, 8, 8]},
            "replay": {"capacity": 2000, "constraint_batch_size": 0},
            "actor": {"chunk_size": 8, "param_sync_period": 20, "early_stopping": "none", **actor},
        }
    )  # fmt: skip
    env = env_from_config(config.env, seed=0)
    learner = Learner(config, env.observation_space, env.action_space)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space)
    params = SharedParameters.create(learner.export_params())
    return config, env, learner, replay, params


def test_actor_writes_whole_episodes_in_chunks_with_the_acting_version():
    config, env, learner, replay, params = setup()
    params.publish(learner.export_params())  # version 2
    actor = Actor(config, 3, env, replay, params, seed=1)
    stats = actor.run(steps=45)
    assert stats.actor_steps == 45 and stats.param_version == 2 and stats.episodes == 2  # 30 + 15 (budget)
    arrays = replay.tables["agent"].arrays
    written = replay.tables["agent"].reserved()
    assert written == 31 + 16  # every transition's frame once, plus each episode's final frame
    np.testing.assert_array_equal(arrays["episode"][:written] // EPISODE_ID_STRIDE, 3)
    np.testing.assert_array_equal(arrays["step"][:31], np.arange(31))
    assert set(arrays["version"][:written]) == {2} and replay.tables["agent"].commits_since(0)[1] == 4 + 2
    assert replay.size() == 45
    batch = replay.sample(64).batch
    np.testing.assert_allclose(batch.discount.numpy(), 0.99, rtol=1e-6)  # time limits bootstrap
    replay.close()
    params.close()


def test_actor_picks_up_new_parameters_every_sync_period_and_records_the_lag():
    config, env, learner, replay, params = setup()
    params.publish(learner.export_params())
    actor = Actor(config, 0, env, replay, params, seed=1)
    actor.run(steps=10)
    params.publish(learner.export_params())  # version 3, mid-episode
    actor.run(steps=15)  # a sync happens at 20 steps
    versions = replay.tables["agent"].arrays["version"][: replay.tables["agent"].reserved()]
    assert actor.stats.param_version == 3 and actor.stats.version_lag == 0
    assert list(versions[:20]) == [2] * 20 and 3 in set(versions)
    replay.close()
    params.close()


def test_noise_free_actions_are_the_policy_and_noise_changes_them():
    config, env, learner, replay, params = setup(noise_sigma=0.0)
    params.publish(learner.export_params())
    actor = Actor(config, 0, env, replay, params, seed=1)
    actor.run(steps=5)
    storage = replay.tables["agent"]
    first = {k[4:]: torch.from_numpy(v[:1].copy()) for k, v in storage.arrays.items() if k.startswith("obs.")}
    expected = learner.networks.act(first)[0].detach().numpy().clip(-1, 1)
    np.testing.assert_allclose(storage.arrays["action"][0], expected, atol=1e-6)
    noisy = Actor(setup(noise_sigma=0.3)[0], 1, env, replay, params, seed=1)
    noisy.run(steps=5)
    assert np.abs(storage.arrays["action"][6] - noisy.networks.act(
        {k[4:]: v[6] for k, v in storage.arrays.items() if k.startswith("obs.")}
    )).max() > 0.05  # fmt: skip
    replay.close()
    params.close()


def test_fixed_early_stopping_ends_episodes_and_they_still_bootstrap():
    config, env, learner, replay, params = setup("gail", early_stopping="fixed", fixed_stop_step=7)
    params.publish(learner.export_params())
    actor = Actor(config, 0, env, replay, params, seed=2)
    stats = actor.run(steps=21)
    assert stats.episodes == 3 and stats.early_stops == 3
    storage = replay.tables["agent"]
    np.testing.assert_array_equal(storage.arrays["step"][:24], np.tile(np.arange(8), 3))
    assert not storage.arrays["terminated"][:24].any()
    replay.close()
    params.close()


def test_actor_rows_report_the_aes_stop_steps_since_the_previous_row():
    config, env, learner, replay, params = setup("gail", early_stopping="fixed", fixed_stop_step=5)
    params.publish(learner.export_params())
    rows: list[dict] = []
    actor = Actor(config, 0, env, replay, params, seed=2, report=rows.append)
    actor.run(steps=10)
    actor.run(steps=5)
    assert [row["stop_steps"] for row in rows] == [[5, 5], [5]]  # each row holds only its own stops
    assert rows[-1]["early_stops"] == 3
    replay.close()
    params.close()


def test_two_actor_processes_fill_one_replay():
    config, _, learner, replay, params = setup()
    params.publish(learner.export_params())
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    processes = [
        context.Process(target=actor_process, args=(config, i, replay.handle, params.handle, 40, 10 + i, results))
        for i in (0, 1)
    ]
    for process in processes:
        process.start()
    rows = sorted((results.get(timeout=120) for _ in processes), key=lambda row: row["actor_id"])
    for process in processes:
        process.join(30)
    assert [p.exitcode for p in processes] == [0, 0]
    assert [row["actor_steps"] for row in rows] == [40, 40] and all(row["param_version"] == 2 for row in rows)
    assert rows[0]["role"] == "actor" and "time" in rows[0]
    assert replay.size() == 80
    actors = set(replay.tables["agent"].arrays["actor"][: replay.tables["agent"].reserved()])
    assert actors == {0, 1}
    replay.close()
    params.close()
