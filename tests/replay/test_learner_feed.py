"""The real data path: Jaco env rollouts and scripted-expert demos through the replay into `Learner.step`."""

from __future__ import annotations

import numpy as np
import torch

from trail.config import validate_config
from trail.demos.record import record_episode
from trail.demos.store import dataset_ids, write_dataset
from trail.learner.learner import Learner
from trail.replay import LocalReplay, episode_chunks
from trail.tasks import make

VARIANT = {"image_size": 24, "episode_length": 30}


def test_env_episodes_and_demos_train_the_learner_and_priorities_flow_back(tmp_path):
    config = validate_config(
        {
            "env": {"image_size": 24},
            "learner": {"method": "trail", "device": "cpu", "batch_size": 16, "encoder_channels": [8, 8, 8],
                        "policy_hidden_sizes": [32], "critic_hidden_sizes": [32]},
            "discriminator": {"encoder_channels": [8, 8, 8], "input_size": 24},
            "replay": {"capacity": 500, "n_step": 2, "constraint_batch_size": 8, "demo_fraction": 0.25},
        }
    )  # fmt: skip
    env = make("jaco/lift", **VARIANT)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space, discount=0.99)
    rng = np.random.default_rng(0)
    for episode_id in range(2):  # agent: random actions
        obs, _ = env.reset(seed=episode_id)
        frames, actions, rewards = [obs], [], []
        for _ in range(30):
            actions.append(rng.uniform(-1, 1, 9).astype(np.float32))
            obs, reward, _, _, _ = env.step(actions[-1])
            frames.append(obs)
            rewards.append(reward)
        observations = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
        for chunk in episode_chunks(observations, np.stack(actions), np.array(rewards, np.float32),
                                    episode=episode_id, chunk_size=8, version=3):  # fmt: skip
            replay.insert(chunk)
    # Demonstrations take the real path: scripted expert -> Minari dataset on disk -> demo table.
    train_id, _ = dataset_ids("jaco/lift", VARIANT)
    demos = [record_episode("jaco/lift", seed, VARIANT) for seed in (10, 11)]
    write_dataset(train_id, demos, tmp_path, task="jaco/lift", variant=VARIANT)
    assert replay.add_demonstrations_from([str(tmp_path / train_id)]) == 2
    learner = Learner(config, env.observation_space, env.action_space)
    sampled = replay.sample(config.learner.batch_size)
    batch = sampled.batch
    assert (
        batch.observation["pixels_front"].shape == (16, 24, 24, 3)
        and batch.observation["pixels_front"].dtype == torch.uint8
    )
    assert batch.reward_observation["arm_joint_pos"].shape == (16, 2, 6)
    assert batch.constraint_expert["pixels_front"].shape == (8, 24, 24, 3) and int(batch.is_demo.sum()) == 4
    demo_frames = np.concatenate([d.observations["pixels_front"] for d in demos])
    first_demo_row = batch.observation["pixels_front"][batch.is_demo][0].numpy()
    assert any(np.array_equal(first_demo_row, frame) for frame in demo_frames)  # lossless through Minari
    before = replay.sampler.agent.priorities.total
    result = learner.step(batch)
    assert all(np.isfinite(v) for v in result.metrics.values())
    assert result.priorities.shape == (16,)
    replay.update_priorities(sampled.keys, result.priorities)
    assert replay.sampler.agent.priorities.total != before
    replay.close()
