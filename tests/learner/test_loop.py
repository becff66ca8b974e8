"""The learner loop with actor processes: data flows in, updates go out, priorities and versions flow back."""

from __future__ import annotations

import multiprocessing

import numpy as np
import torch

from trail.actors.actor import actor_process
from trail.config import validate_config
from trail.demos.record import record_episode
from trail.envs import env_from_config
from trail.learner.learner import Learner
from trail.learner.loop import LearnerLoop
from trail.params import SharedParameters
from trail.replay import LocalReplay
from trail.replay.sampler import ReplayError, SampledBatch
from trail.synthetic import features_spaces, spurious_feature_batch


def test_two_actors_and_the_learner_loop_train_on_the_reach_task():
    config = validate_config(
        {
            "env": {"task": "jaco/reach", "observation": "features", "episode_length": 40},
            "learner": {"method": "gail", "device": "cpu", "batch_size": 32, "encoder_channels": [8, 8, 8],
                        "policy_hidden_sizes": [32], "critic_hidden_sizes": [32], "publish_period": 5},
            "discriminator": {"encoder_channels": [8, 8, 8]},
            "replay": {"capacity": 5000, "min_size": 100, "samples_per_insert": 4.0, "constraint_batch_size": 0},
            "actor": {"chunk_size": 10, "param_sync_period": 10, "early_stopping": "none"},
        }
    )  # fmt: skip
    env = env_from_config(config.env, seed=0)
    learner = Learner(config, env.observation_space, env.action_space)
    replay = LocalReplay.create(config.replay, env.observation_space, env.action_space, rate_limit_batch=32)
    variant = {"observation": "features", "episode_length": 40}
    replay.add_demonstrations(record_episode("jaco/reach", seed, variant) for seed in range(3))
    params = SharedParameters.create(learner.export_params())
    loop = LearnerLoop(config, learner, replay, params)
    before = {k: v.clone() for k, v in learner.networks.policy.state_dict().items()}
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    # Each actor runs a fixed 125 steps. The learner's 25 updates sample 600 agent rows, which the rate limit
    # (spi 4, min_size 100, error 64) allows only once 234 transitions are in: one actor alone cannot feed it,
    # however late the other starts, and 250 in all fits under the limit's ceiling (266) once it is done.
    actors = [
        context.Process(target=actor_process, args=(config, i, replay.handle, params.handle, 125, 5 + i, results))
        for i in (0, 1)
    ]
    loop.publish()  # version 2 before the actors start
    for actor in actors:
        actor.start()
    rows, storage, band = [], replay.tables["agent"], replay.rate.error
    for row in loop.run(max_steps=25, timeout=120):
        rows.append(row)
        inserted, sampled = storage.traffic()
        # Held to samples_per_insert = 4 at every update: within the error band of the offset, plus one chunk
        # each above it (a chunk is admitted once there is room for one transition, both at the same moment).
        assert 4.0 * 100 - band <= 4.0 * inserted - sampled <= 4.0 * 100 + band + 4.0 * 10 * len(actors)
    actor_rows = [results.get(timeout=120) for _ in actors]
    for actor in actors:
        actor.join(60)
    assert [a.exitcode for a in actors] == [0, 0]
    assert [row["learner_step"] for row in rows] == list(range(1, 26))
    assert all(np.isfinite(row["critic_loss"]) for row in rows) and rows[-1]["param_version"] == 8  # 2, step 1, 25 / 5
    assert sorted(row["actor_steps"] for row in actor_rows) == [125, 125]
    assert all(row["param_version"] >= 2 for row in actor_rows)
    assert max(row["param_version"] for row in actor_rows) >= 3  # picked up during the run
    after = learner.networks.policy.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    inserted, sampled = storage.traffic()
    assert sampled == 25 * 24  # agent rows only: 32 - 25% demos
    assert inserted == 250  # every step of both actors, the last chunks included
    replay.close()
    params.close()


class _SyntheticReplay:
    """Hands out synthetic feature batches (the loop's replay client, without actors)."""

    def __init__(self) -> None:
        self.generator = torch.Generator().manual_seed(0)

    def sample(self, batch_size: int, constraint_size: int, timeout: float | None = None) -> SampledBatch:
        batch = spurious_feature_batch(batch_size, batch_size // 4, constraint_size, self.generator)
        batch.observation["features"].mul_(40.0).add_(5.0)  # raw scale: a force sensor's newtons
        return SampledBatch(batch, keys=None)

    def update_priorities(self, keys: object, priorities: np.ndarray) -> None:
        return None


def test_the_first_update_publishes_the_fitted_feature_standardisation():
    config = validate_config(
        {"learner": {"method": "gail", "device": "cpu", "batch_size": 32, "policy_hidden_sizes": [16],
                     "critic_hidden_sizes": [16], "publish_period": 10}, "replay": {"constraint_batch_size": 0}}
    )  # fmt: skip
    observation_space, action_space = features_spaces(8)
    learner = Learner(config, observation_space, action_space)
    params = SharedParameters.create(learner.export_params())
    try:
        template = learner.export_params()  # before any update: the standardisation is the identity
        assert torch.equal(template["encoder"]["feature_std"], torch.ones(8))
        loop = LearnerLoop(config, learner, _SyntheticReplay(), params)
        rows = loop.run(max_steps=3)
        next(rows)  # publishes the unfitted parameters for the actors to start with, then takes step 1
        fitted = params.fetch()
        assert fitted is not None and fitted["learner_step"] == 1
        std = fitted["encoder"]["feature_std"]
        assert std[3:].min() > 10.0  # the noise features' scale (x40), not the initial 1
        assert torch.equal(fitted["discriminator"]["encoder.feature_std"], std)
        list(rows)
        assert params.fetch(newer_than=fitted["version"]) is None  # steps 2 and 3: not due
    finally:
        params.close()


class _CountingReplay(_SyntheticReplay):
    """Numbers its batches (keys = the sample's index), logs every call, and is rate-limited on cue."""

    def __init__(self, refuse: set[int]) -> None:
        super().__init__()
        self.calls: list[tuple] = []
        self.batches: list[tuple[int, object]] = []
        self.refuse, self.samples = refuse, 0

    def sample(self, batch_size: int, constraint_size: int, timeout: float | None = None) -> SampledBatch:
        if self.samples in self.refuse and timeout == 0.0:
            self.refuse.discard(self.samples)
            self.calls.append(("refused", self.samples))
            raise ReplayError("rate-limited")
        sampled = super().sample(batch_size, constraint_size, timeout)
        self.calls.append(("sample", self.samples))
        self.batches.append((self.samples, sampled.batch))
        self.samples += 1
        return SampledBatch(sampled.batch, keys=self.samples - 1)

    def update_priorities(self, keys: object, priorities: np.ndarray) -> None:
        self.calls.append(("priorities", keys))


def test_prefetch_samples_the_next_batch_while_a_step_runs_and_each_batch_is_stepped_once_in_order(monkeypatch):
    config = validate_config(
        {"learner": {"method": "d4pgfd", "device": "cpu", "batch_size": 16, "policy_hidden_sizes": [16],
                     "critic_hidden_sizes": [16], "prefetch": "on"}, "replay": {"constraint_batch_size": 0}}
    )  # fmt: skip
    learner = Learner(config, *features_spaces(8))
    assert not LearnerLoop(validate_config({"learner": {"device": "cpu"}}), learner, None, None).prefetch  # auto
    replay = _CountingReplay(refuse={3})  # the prefetch after step 3 finds the replay rate-limited
    stepped: list[int] = []
    launch = learner.launch

    def spy(batch):
        stepped.append(next(n for n, b in replay.batches if b is batch))
        return launch(batch)

    monkeypatch.setattr(learner, "launch", spy)
    params = SharedParameters.create(learner.export_params())
    try:
        rows = list(LearnerLoop(config, learner, replay, params).run(max_steps=5))
    finally:
        params.close()
    assert [row["learner_step"] for row in rows] == [1, 2, 3, 4, 5]
    assert stepped == [0, 1, 2, 3, 4]  # every sampled batch stepped once, in order; none lost to the refusal
    # Batch k+1 is sampled before step k's priorities go back; after a refusal the step waits for its own.
    assert replay.calls == [
        ("sample", 0), ("sample", 1), ("priorities", 0), ("sample", 2), ("priorities", 1), ("refused", 3),
        ("priorities", 2), ("sample", 3), ("sample", 4), ("priorities", 3), ("sample", 5), ("priorities", 4),
    ]  # fmt: skip
