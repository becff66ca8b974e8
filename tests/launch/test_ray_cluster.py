"""The Ray backend's handles in one local Ray: chunks through the replay owner from "another node", shared
memory on the owner's node, parameters through the object store, and events."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.extras import reason
from tests.replay.tables import ACTIONS, SPACE, episode
from trail.config import load_config
from trail.replay.client import episode_chunks

ray = pytest.importorskip("ray", reason=reason("ray"))
from trail.launch.ray_cluster import (  # noqa: E402
    Flags,
    ParameterServer,
    RayEvent,
    RayParametersHandle,
    RayReplayHandle,
    RemoteReplay,
    ReplayOwner,
)


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


def _owner():
    config = load_config(None, ["replay.capacity=500", "replay.min_size=100", "learner.batch_size=8",
                                "actor.chunk_size=10"])  # fmt: skip
    return ReplayOwner.remote(config, (SPACE, ACTIONS), 0)


def test_chunks_from_another_node_go_through_the_owner_into_the_shared_table(local_ray):
    owner = _owner()
    local, node = ray.get([owner.handle.remote(), owner.node.remote()])
    elsewhere = RayReplayHandle(local, "a-node-that-is-not-this-one", owner).connect()
    assert isinstance(elsewhere, RemoteReplay)
    observations, actions, rewards = episode(25, tag=7)
    for chunk in episode_chunks(observations, actions, rewards, episode=3, chunk_size=10):
        elsewhere.insert(chunk)
    here = RayReplayHandle(local, node, owner).connect()  # the owner's node: attached to the shared memory
    inserted, sampled = here.tables["agent"].traffic()
    assert (inserted, sampled) == (25, 0)
    batch = here.sampler.sample(8, constraint_size=0)  # below min_size: past the rate limiter
    codes = batch.batch.observation["proprio"][:, 0].numpy()
    assert np.all((codes >= 7000) & (codes < 7025))  # the frames the remote actor sent
    here.close()
    ray.get(owner.close.remote())


def test_parameters_travel_through_the_object_store(local_ray):
    handle = RayParametersHandle(ParameterServer.remote())
    learner, actor = handle.connect(), handle.connect()
    assert actor.fetch() is None and actor.version() == 0
    weights = {"w": torch.arange(6.0).reshape(2, 3)}
    learner.publish({"version": 3, "learner_step": 40, "policy": weights, "discriminator": None})
    assert actor.version() == 3
    bundle = actor.fetch(newer_than=2)
    assert bundle["version"] == 3 and bundle["discriminator"] is None
    assert torch.equal(bundle["policy"]["w"], weights["w"])
    bundle["policy"]["w"] += 1  # the fetched tensors are the actor's own copies
    assert torch.equal(actor.fetch()["policy"]["w"], weights["w"])
    assert actor.fetch(newer_than=3) is None


def test_events_are_shared_and_stay_set(local_ray):
    flags = Flags.remote()
    mine, theirs = RayEvent(flags, "stop"), RayEvent(flags, "stop")
    assert not theirs.is_set() and not theirs.wait(0.3)
    mine.set()
    assert theirs.wait(2.0) and theirs.is_set()
    assert not RayEvent(flags, "done").is_set()
