"""The actor loop against the real env, replay and parameter source: chunks, versions, noise, stopping."""

from __future__ import annotations

import multiprocessing

import gymnasium as gym
import numpy as np
import torch

from trail.actors.actor import EPISODE_ID_STRIDE, Actor, actor_process, env_seeds
from trail.actors.early_stopping import FixedEarlyStopping
from trail.config import validate_config
from trail.envs import env_from_config
from trail.learner.learner import Learner
from trail.params import SharedParameters
from trail.replay import LocalReplay
from trail.replay.storage import FINAL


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


# ---- several envs per actor -----------------------------------------------------------------------------------
def make_envs(config, count: int, seed: int = 1):
    return [env_from_config(config.env, seed=s) for s in env_seeds(seed, count)]


def spaces(config):
    env = env_from_config(config.env, seed=0)
    return env.observation_space, env.action_space


def episodes_in(storage) -> dict[int, dict[str, np.ndarray]]:
    """Each stored episode's slots in order (its chunks may interleave with other episodes' chunks)."""
    arrays, written = storage.arrays, storage.reserved()
    result = {}
    for episode in np.unique(arrays["episode"][:written]):
        slots = np.flatnonzero(arrays["episode"][:written] == episode)
        result[int(episode)] = {key: value[slots] for key, value in arrays.items()}
    return result


def reference_actions(config, env, learner, seed: int, steps: int) -> np.ndarray:
    """The one-env actor loop as it was before batching (one episode, no AES): reset from the actor's
    Generator, then act on one frame, add noise, clip, step."""
    rng = np.random.default_rng(seed)
    observation, _ = env.reset(seed=int(rng.integers(2**31)))
    actions = []
    for _ in range(steps):
        batch = {key: torch.from_numpy(np.asarray(value))[None] for key, value in observation.items()}
        action = learner.networks.act(batch)[0].detach().numpy()
        action = np.clip(action + rng.normal(0.0, config.actor.noise_sigma, action.shape), -1, 1).astype(np.float32)
        observation, *_ = env.step(action)
        actions.append(action)
    return np.stack(actions)


def count_calls(module: torch.nn.Module, sizes: list[int]) -> None:
    """Record the batch size of every forward of `module` in `sizes`."""
    module.register_forward_hook(lambda _module, inputs, output: sizes.append(len(output)))


def test_env_seeds_keep_the_actor_seed_for_env_0_and_differ_between_envs():
    assert env_seeds(5, 1) == [5]
    seeds = env_seeds(5, 4)
    assert seeds[0] == 5 and len(set(seeds)) == 4 and seeds == env_seeds(5, 4)
    assert not set(env_seeds(6, 4)[1:]) & set(seeds)


def test_one_env_reproduces_the_unbatched_trajectory():
    config, env, learner, replay, params = setup()
    params.publish(learner.export_params())
    Actor(config, 0, env, replay, params, seed=4).run(steps=20)
    expected = reference_actions(config, env_from_config(config.env, seed=0), learner, seed=4, steps=20)
    np.testing.assert_allclose(replay.tables["agent"].arrays["action"][:20], expected, atol=1e-6)
    replay.close()
    params.close()


def test_each_env_writes_its_own_contiguous_episodes_with_unique_ids():
    config, _, learner, replay, params = setup()
    params.publish(learner.export_params())
    envs = make_envs(config, 3)
    actor = Actor(config, 2, envs, replay, params, seed=1, episode_offset=7)
    stats = actor.run(steps=3 * 30 + 5)  # one whole 30-step episode per env, then 2 + 2 + 1 steps
    assert stats.actor_steps == 95 and stats.episodes == 6 and replay.size() == 95
    base = 2 * EPISODE_ID_STRIDE + 7
    episodes = episodes_in(replay.tables["agent"])
    assert sorted(episodes) == [base + i for i in range(6)]
    lengths = {e - base: len(v["step"]) - 1 for e, v in episodes.items()}
    assert lengths == {0: 30, 1: 30, 2: 30, 3: 2, 4: 2, 5: 1}  # the budget closes every episode: none left open
    for slots in episodes.values():
        np.testing.assert_array_equal(slots["step"], np.arange(len(slots["step"])))  # each chunk's first_step
        assert list(slots["kind"]).count(FINAL) == 1 and slots["kind"][-1] == FINAL
        assert set(slots["actor"]) == {2}
    # Env 0 acts as a one-env actor with the same seed would; the others start elsewhere and draw other noise.
    first = [episodes[base + i]["action"][:30] for i in range(3)]
    np.testing.assert_allclose(first[0], reference_actions(config, envs[0], learner, seed=1, steps=30), atol=1e-5)
    assert np.abs(first[1] - first[0]).max() > 0.05 and np.abs(first[2] - first[1]).max() > 0.05
    start = [np.concatenate([v[0] for k, v in episodes[base + i].items() if k.startswith("obs.")]) for i in range(3)]
    assert not np.allclose(start[0], start[1]) and not np.allclose(start[1], start[2])  # each reset its own way
    replay.close()
    params.close()


def test_one_batched_policy_and_discriminator_forward_per_step_for_all_envs():
    config, _, learner, replay, params = setup("gail", early_stopping="fixed", fixed_stop_step=100)
    params.publish(learner.export_params())
    actor = Actor(config, 0, make_envs(config, 3), replay, params, seed=1)
    acted, scored = [], []
    count_calls(actor.networks.networks.policy, acted)
    count_calls(actor.networks.discriminator, scored)
    actor.run(steps=3 * 10 + 2)
    assert acted == [3] * 10 + [2] and scored == [3] * 10 + [2]
    replay.close()
    params.close()


def test_several_envs_are_reproducible_from_the_actor_seed():
    config, _, learner, _, params = setup()
    params.publish(learner.export_params())
    actions = []
    for _ in range(2):
        replay = LocalReplay.create(config.replay, *spaces(config))
        Actor(config, 0, make_envs(config, 2), replay, params, seed=3).run(steps=2 * 12)
        actions.append(replay.tables["agent"].arrays["action"][: replay.tables["agent"].reserved()].copy())
        replay.close()
    np.testing.assert_array_equal(actions[0], actions[1])
    params.close()


def test_an_env_whose_episode_ends_early_restarts_while_the_others_go_on():
    config, _, learner, replay, params = setup("gail", early_stopping="fixed", fixed_stop_step=100)
    params.publish(learner.export_params())
    envs = make_envs(config, 3)
    envs[2] = gym.wrappers.TimeLimit(envs[2], max_episode_steps=10)  # env 2's episodes end (truncated) at 10
    rows: list[dict] = []
    actor = Actor(config, 0, envs, replay, params, seed=1, report=rows.append)
    actor.slots[1].stopping = FixedEarlyStopping(4)  # env 1: AES ends its episodes after 4 steps
    stats = actor.run(steps=3 * 20)
    lengths = {e: len(v["step"]) - 1 for e, v in episodes_in(replay.tables["agent"]).items()}
    # Ids in order of starting: envs 0, 1, 2 at step 1; env 1 again at steps 5, 9, 13, 17; env 2 at 11.
    assert lengths == {0: 20, 1: 4, 2: 10, 3: 4, 4: 4, 5: 10, 6: 4, 7: 4}
    assert stats.episodes == 8 and stats.early_stops == 5 and rows[-1]["stop_steps"] == [4] * 5
    assert stats.actor_steps == 60 and replay.size() == 60
    replay.close()
    params.close()


def test_an_actor_that_has_used_its_episode_ids_stops_starting_episodes(monkeypatch):
    import trail.actors.actor as actor_module

    monkeypatch.setattr(actor_module, "EPISODES_PER_START", 4)
    config, _, learner, replay, params = setup("gail", early_stopping="fixed", fixed_stop_step=5)
    params.publish(learner.export_params())
    actor = Actor(config, 1, make_envs(config, 2), replay, params, seed=1)
    stats = actor.run(steps=100)  # episodes of 5 steps: ids 0..3 in 10 rounds, then none left for a fifth
    assert actor.ids_exhausted and stats.actor_steps == 20 and stats.episodes == 4
    assert sorted(episodes_in(replay.tables["agent"])) == [EPISODE_ID_STRIDE + i for i in range(4)]
    replay.close()
    params.close()


def test_actor_process_steps_envs_per_actor_envs():
    config, _, learner, replay, params = setup(envs_per_actor=2)
    params.publish(learner.export_params())
    results = multiprocessing.get_context("spawn").Queue()
    actor_process(config, 1, replay.handle, params.handle, 30, 10, results)
    row = results.get(timeout=10)
    assert row["actor_steps"] == 30 and row["episodes"] == 2  # 15 steps in each env, both closed by the budget
    assert sorted(episodes_in(replay.tables["agent"])) == [EPISODE_ID_STRIDE, EPISODE_ID_STRIDE + 1]
    replay.close()
    params.close()
