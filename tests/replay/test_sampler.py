"""Episode storage, N-step targets, FIFO eviction, constraining sets and mixed prioritized batches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tests.replay.tables import episode, make_replay
from trail.replay import ReplayError, episode_chunks


def codes(observation) -> np.ndarray:
    return observation["proprio"][..., 0].numpy().astype(int)


@pytest.mark.parametrize("chunk_size", [None, 1, 4])  # whole episodes, or chunks linked across commits
def test_next_observation_is_the_next_frame_and_never_the_next_episode(chunk_size):
    with make_replay(chunk_size) as replay:
        batch = replay.sample(512).batch
        s, s_next = codes(batch.observation), codes(batch.next_observation)
        np.testing.assert_array_equal(s_next, s + 1)  # same episode (tag), next step, including the last step
        np.testing.assert_array_equal(batch.action[:, 0].numpy().astype(int), s)
        lengths = {1: 10, 2: 7, 3: 12}
        last = s % 1000 == np.vectorize(lengths.get)(s // 1000) - 1
        assert last.any() and np.all(s_next[last] % 1000 == s[last] % 1000 + 1)
        assert replay.size() == 10 + 7 + 12
        np.testing.assert_allclose(batch.discount.numpy(), 0.9)  # truncated episodes bootstrap
        expected_reward = (s % 1000 % 3 == 0).astype(np.float32)
        np.testing.assert_array_equal(batch.env_reward[:, 0].numpy(), expected_reward)


def test_n_step_targets_by_hand():
    with make_replay(4, episodes=((5, 1),), terminated={1}, n_step=3) as replay:
        batch = replay.sample(400).batch
        s = codes(batch.observation) % 1000
        by_step = {int(t): i for i, t in enumerate(s)}
        assert sorted(by_step) == [0, 1, 2, 3, 4]
        # step 0: s_3 bootstraps after 3 rewards r0 r1 r2 = 1, 0, 0
        i = by_step[0]
        assert codes(batch.next_observation)[i] % 1000 == 3
        np.testing.assert_allclose(batch.reward_discount[i].numpy(), [1.0, 0.9, 0.81])
        np.testing.assert_allclose(batch.env_reward[i].numpy(), [1, 0, 0])
        assert batch.discount[i].item() == pytest.approx(0.9**3)
        np.testing.assert_array_equal(codes(batch.reward_observation)[i] % 1000, [1, 2, 3])
        # step 3: r3 = 1, r4 = 0, then the terminal frame s_5: no bootstrap, third reward slot masked
        i = by_step[3]
        assert codes(batch.next_observation)[i] % 1000 == 5
        np.testing.assert_allclose(batch.reward_discount[i].numpy(), [1.0, 0.9, 0.0])
        np.testing.assert_allclose(batch.env_reward[i].numpy(), [1, 0, 0])
        assert batch.discount[i].item() == 0.0
        np.testing.assert_array_equal(codes(batch.reward_observation)[i] % 1000, [4, 5, 5])


def test_truncated_episode_bootstraps_from_its_final_frame_with_n_steps():
    with make_replay(None, episodes=((4, 1),), n_step=3) as replay:
        batch = replay.sample(300).batch
        s = codes(batch.observation) % 1000
        i = int(np.flatnonzero(s == 2)[0])
        assert codes(batch.next_observation)[i] % 1000 == 4  # two steps, then the time limit
        assert batch.discount[i].item() == pytest.approx(0.9**2)


def test_fifo_eviction_drops_the_oldest_whole_data():
    # 30 frames of capacity; three 10-step episodes (11 frames each) do not fit: the first is overwritten.
    with make_replay(None, episodes=((10, 1), (10, 2), (10, 3)), capacity=30) as replay:
        batch = replay.sample(2000).batch
        tags = set(codes(batch.observation) // 1000)
        assert tags == {2, 3}
        np.testing.assert_array_equal(codes(batch.next_observation), codes(batch.observation) + 1)
        assert replay.size() == 20


def test_constraining_sets_hold_exactly_the_first_k_frames():
    with make_replay(
        3, episodes=((10, 1), (2, 2), (12, 3)), demos=((8, 7), (9, 8)), constraint_frames=4,
        constraint_batch_size=3000, demo_fraction=0.25,
    ) as replay:  # fmt: skip
        batch = replay.sample(64).batch
        agent, expert = codes(batch.constraint_agent), codes(batch.constraint_expert)
        expected_agent = {1000 + t for t in range(4)} | {2000, 2001, 2002} | {3000 + t for t in range(4)}
        assert set(agent) == expected_agent  # the 2-step episode has only 3 frames
        assert set(expert) == {7000 + t for t in range(4)} | {8000 + t for t in range(4)}
        assert batch.constraint_agent["pixels_front"].shape == (3000, 4, 4, 3)


def test_random_policy_constraining_sets_come_from_their_own_tables():
    with make_replay(
        random_capacity=40, constraint_source="random", constraint_batch_size=500, demos=((8, 7),), demo_fraction=0.25
    ) as replay:
        for table, tag in (("random_expert", 5), ("random_agent", 6)):
            obs, act, rew = episode(15, tag)
            for chunk in episode_chunks(obs, act, rew, episode=tag, chunk_size=6):
                replay.insert(chunk, table)
        batch = replay.sample(16).batch
        assert set(codes(batch.constraint_expert)) == {5000 + t for t in range(16)}  # every frame, not the first K
        assert set(codes(batch.constraint_agent)) == {6000 + t for t in range(16)}


def test_mixed_batch_has_the_demo_fraction_and_importance_weights():
    with make_replay(4, demos=((20, 7),), demo_fraction=0.25, alpha=1.0, beta=0.5) as replay:
        sampled = replay.sample(64)
        batch = sampled.batch
        assert batch.is_demo.sum().item() == 16 and not batch.is_demo[:48].any()
        assert set(codes(batch.observation)[batch.is_demo.numpy()] // 1000) == {7}
        # Make one agent transition 100x more likely, then check the weights against (N * P)^-beta / max.
        agent = sampled.keys.table == 0
        favourite = sampled.keys.slots[0]
        priorities = np.where(agent, 1.0, 0.0)
        priorities[sampled.keys.slots == favourite] = 100.0  # every row of that slot: the last write wins
        replay.update_priorities(sampled.keys, priorities)
        sampler = replay.sampler
        tree = sampler.agent.priorities
        resampled = replay.sample(4000)
        rows = resampled.keys.table == 0
        slots = resampled.keys.slots[rows]
        probability = tree.get(slots) / tree.total
        weights = (sampler.agent.size * probability) ** -0.5
        np.testing.assert_allclose(resampled.batch.weight.numpy()[rows], weights / weights.max(), rtol=1e-5)
        share = np.mean(slots == favourite)
        assert share > 0.3  # priority 100 among ~29 mostly-1 priorities (sampled rows updated, others at max)


def test_uniform_discriminator_rows_ignore_the_priorities_the_batch_follows():
    with make_replay(4, demos=((20, 7),), demo_fraction=0.25, alpha=1.0, discriminator_rows="uniform") as replay:
        sampled = replay.sample(64)
        favourite = sampled.keys.slots[0]
        priorities = np.where(sampled.keys.table == 0, 1.0, 0.0)
        priorities[sampled.keys.slots == favourite] = 100.0
        replay.update_priorities(sampled.keys, priorities)
        batch = replay.sample(4000).batch
        agent_codes = codes(batch.observation)[~batch.is_demo.numpy()]
        uniform_codes = codes(batch.discriminator_agent)
        assert len(uniform_codes) == len(agent_codes) == 3000
        favourite_code = codes(sampled.batch.observation)[0]
        assert np.mean(agent_codes == favourite_code) > 0.3
        # 32 stored frames (11 + 8 + 13), drawn uniformly: each near 1/32, the favourite included, and so is each
        # episode's final frame (an actor's early stop), which starts no transition.
        frames, counts = np.unique(uniform_codes, return_counts=True)
        assert len(counts) == 32 and np.all(np.abs(counts / 3000 - 1 / 32) < 0.015)
        assert {1010, 2007, 3012} <= set(frames.tolist()) and not {1010, 2007, 3012} & set(agent_codes.tolist())
        assert not np.isin(uniform_codes // 1000, [7]).any()  # never a demonstration
    with make_replay(4, discriminator_rows="prioritized") as replay:
        assert replay.sample(8).batch.discriminator_agent is None


def test_uniform_discriminator_rows_forget_overwritten_slots_and_survive_a_checkpoint():
    with make_replay(None, episodes=((10, 1),), capacity=15, discriminator_rows="uniform") as replay:
        obs, act, rew = episode(10, 2)
        for chunk in episode_chunks(obs, act, rew, episode=2):
            replay.insert(chunk)  # evicts episode 1 whole
        assert set(codes(replay.sample(200).batch.discriminator_agent) // 1000) == {2}
        state = replay.sampler.agent.state()
        replay.sampler.agent.uniform.load_state(np.zeros(15))  # a fresh tree, then the checkpoint's state
        replay.sampler.agent.load_state(state)
        assert sorted(set(codes(replay.sample(400).batch.discriminator_agent))) == list(range(2000, 2011))


def test_early_constraining_frames_stay_out_of_ds_ordinary_rows_expert_and_agent():
    # TRAIL-early: the first K frames of every episode are scored by the constraint term alone (paper section 4).
    settings = {"demo_fraction": 0.25, "constraint_batch_size": 8, "constraint_frames": 3, "constraint_source": "early"}
    with make_replay(4, demos=((20, 7), (9, 8)), **settings) as replay:
        batch = replay.sample(4000).batch
        agent, expert = codes(batch.discriminator_agent), codes(batch.discriminator_expert)
        assert len(agent) == 3000 and len(expert) == 1000 and set(expert // 1000) == {7, 8}
        assert (agent % 1000).min() == 3 and (expert % 1000).min() == 3  # never a step below K ...
        # ... and every other stored frame, uniformly: 32 agent frames less 3 x 3, 21 + 10 demo frames less 2 x 3.
        assert len(np.unique(agent)) == 32 - 9 and len(np.unique(expert)) == 31 - 6
        assert np.all(codes(batch.constraint_expert) % 1000 < 3) and np.all(codes(batch.constraint_agent) % 1000 < 3)
        # The RL rows are the batch's own, early frames included.
        assert (codes(batch.observation) % 1000).min() == 0
        # A batch without constraining sets (not TRAIL) keeps D's rows as before: every frame, the batch's demos.
        plain = replay.sample(4000, 0).batch
        assert plain.discriminator_expert is None and (codes(plain.discriminator_agent) % 1000).min() == 0
        state = replay.sampler.agent.state()  # the tree is rebuilt from a checkpoint's positions
        replay.sampler.agent.ordinary.load_state(np.zeros(200))
        replay.sampler.agent.load_state(state)
        assert (codes(replay.sample(400).batch.discriminator_agent) % 1000).min() == 3
    with make_replay(4, demos=((20, 7),), **{**settings, "constraint_source": "random"}) as replay:
        assert replay.sampler.agent.ordinary is None and replay.sampler.demos.ordinary is None


def test_priority_updates_for_overwritten_slots_are_ignored():
    with make_replay(None, episodes=((10, 1),), capacity=15) as replay:
        sampled = replay.sample(8)
        obs, act, rew = episode(10, 2)
        for chunk in episode_chunks(obs, act, rew, episode=2):
            replay.insert(chunk)
        replay.sampler.refresh()
        replay.update_priorities(sampled.keys, np.full(8, 50.0))  # slots now hold episode 2: not updated
        assert replay.sampler.agent.max_priority == 1.0


def test_empty_tables_give_clear_errors():
    with make_replay(episodes=()) as replay, pytest.raises(ReplayError, match="no sampleable agent transitions"):
        replay.sample(4)
    with make_replay(constraint_batch_size=4) as replay, pytest.raises(ReplayError, match="need demonstrations"):
        replay.sample(4)


def test_one_step_discount_is_zero_exactly_into_a_terminal_frame():
    with make_replay(3, episodes=((5, 1), (4, 2), (6, 3)), terminated={1, 3}) as replay:
        batch = replay.sample(600).batch
        s = codes(batch.observation)
        into_terminal = np.isin(s, [1004, 3005])  # the last steps of the terminated episodes
        assert into_terminal.any() and (s == 2003).any()  # and the truncated one's last step
        np.testing.assert_array_equal(batch.discount.numpy(), np.where(into_terminal, 0.0, np.float32(0.9)))
        np.testing.assert_array_equal(codes(batch.next_observation), s + 1)
        np.testing.assert_array_equal(batch.reward_discount.numpy(), 1.0)


def test_batch_arrays_stay_valid_until_the_sample_after_next():
    with make_replay(4, demos=((20, 7),), demo_fraction=0.25) as replay:
        first = replay.sample(64)
        kept = {name: getattr(first.batch, name).clone() for name in ("action", "discount", "weight", "is_demo")}
        kept["proprio"] = first.batch.observation["proprio"].clone()
        replay.sample(64)  # the other buffer set
        for name, value in kept.items():
            now = first.batch.observation["proprio"] if name == "proprio" else getattr(first.batch, name)
            assert torch.equal(now, value), name
        np.testing.assert_array_equal(first.batch.is_demo.numpy(), first.keys.table == 1)
        assert first.batch.is_demo.sum().item() == 16


@pytest.mark.parametrize("evict", [False, True])
def test_fresh_keys_update_priorities_exactly_as_keys_checked_slot_by_slot(evict):
    # Keys from the sampler's current state skip the per-slot check (FIFO: none evicted if the oldest is alive).
    replays = [make_replay(None, episodes=((10, 1), (10, 2)), capacity=25) for _ in range(2)]
    try:
        sampled = [replay.sample(16) for replay in replays]
        np.testing.assert_array_equal(sampled[0].keys.slots, sampled[1].keys.slots)
        assert sampled[0].keys.epoch == replays[0].sampler.epoch
        if evict:  # a third episode overwrites the first (and what follows it in the ring)
            for replay in replays:
                obs, act, rew = episode(6, 3)
                for chunk in episode_chunks(obs, act, rew, episode=3):
                    replay.insert(chunk)
                replay.sampler.refresh()
        priorities = np.arange(16, dtype=np.float64)
        replays[0].update_priorities(sampled[0].keys, priorities)
        replays[1].update_priorities(dataclasses.replace(sampled[1].keys, epoch=-1), priorities)
        trees = [replay.sampler.agent.priorities for replay in replays]
        np.testing.assert_array_equal(trees[0].priorities, trees[1].priorities)
        assert replays[0].sampler.agent.max_priority == replays[1].sampler.agent.max_priority
    finally:
        for replay in replays:
            replay.close()


def test_keys_drawn_before_a_load_are_checked_slot_by_slot():
    with make_replay(None, episodes=((10, 1),), capacity=15) as replay:
        state = {name: array.copy() for name, array in replay.sampler.state().items()}  # episode 1 only
        obs, act, rew = episode(10, 2)
        for chunk in episode_chunks(obs, act, rew, episode=2):
            replay.insert(chunk)  # overwrites episode 1
        sampled = replay.sample(8)
        assert set(codes(sampled.batch.observation) // 1000) == {2}
        replay.sampler.load_state(state)
        assert sampled.keys.epoch != replay.sampler.epoch
        replay.update_priorities(sampled.keys, np.full(8, 50.0))  # no slot holds those positions in that state
        assert replay.sampler.agent.max_priority == 1.0


def test_the_index_records_survive_a_checkpoint():
    with make_replay(3, episodes=((5, 1), (4, 2), (6, 3)), terminated={1}, n_step=3) as replay:
        replay.sample(8)
        index = replay.sampler.agent
        record, state = index.record.copy(), {name: array.copy() for name, array in index.state().items()}
        index.record[:] = -7
        index.load_state(state)
        ready = index.ready
        np.testing.assert_array_equal(index.record[ready], record[ready])
        np.testing.assert_array_equal(index.record[~ready, 0], -1)
