"""The numbers behind docs/scaling.md: what one parameter version and one chunk cost on the Ray backend, and
what 32 and 128 actors would ask of the one learner and replay.

Measured here, in a private local Ray: the default (paper) config's parameter bundle (policy + D for the
actors) and its `ray.put` + fetch through the `ParameterServer`; one default 50-step pixel chunk sent to the
`ReplayOwner` by `RemoteReplay` (the path of an actor on another node), against the same chunk inserted into
shared memory. Then the model: N actors at `--actor-rate` env steps/s each need N x rate x frame bytes/s into
the replay, `samples_per_insert` x N x rate / agent rows per batch learner updates/s, and (each actor fetching
every version it sees) N x bundle bytes per published version.

    python benchmarks/scaling_model.py [--actor-rate 95] [--learner-rate 1.0] [--repeats 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from trail.launch import use_local_ray_environment

use_local_ray_environment()
import ray  # noqa: E402

from trail.actors.actor import ActingNetworks  # noqa: E402
from trail.config import load_config  # noqa: E402
from trail.envs import env_from_config  # noqa: E402
from trail.launch.ray_cluster import ParameterServer, RayParametersHandle, RemoteReplay, ReplayOwner  # noqa: E402
from trail.replay.client import episode_chunks  # noqa: E402


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--actor-rate", type=float, default=95.0, help="env steps/s of one actor on its own core")
    parser.add_argument("--learner-rate", type=float, default=1.0, help="measured learner updates/s (batch 256)")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    config = load_config(None, ["replay.capacity=2000", "replay.min_size=1000"])
    env = env_from_config(config.env, seed=0)
    spaces = (env.observation_space, env.action_space)
    observation, _ = env.reset(seed=0)
    env.close()
    frame = sum(v.nbytes for v in observation.values()) + 4 * spaces[1].shape[0] + 4
    bundle = ActingNetworks(config, *spaces).bundle(version=1)
    size = sum(t.numel() * t.element_size() for v in bundle.values() if isinstance(v, dict) for t in v.values())

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        handle = RayParametersHandle(ParameterServer.remote())
        learner, actor = handle.connect(), handle.connect()
        version = iter(range(2, 10**6))

        def publish_and_fetch() -> None:
            v = next(version)
            learner.publish({**bundle, "version": v})
            assert actor.fetch(newer_than=v - 1)["version"] == v

        publish_and_fetch()
        parameter_s = timed(publish_and_fetch, args.repeats)
        owner = ReplayOwner.remote(config, spaces, 0)
        remote = RemoteReplay(owner)
        steps = config.actor.chunk_size
        observations = {k: np.repeat(v[None], steps + 1, 0) for k, v in observation.items()}
        actions = np.zeros((steps, spaces[1].shape[0]), np.float32)
        chunk = episode_chunks(observations, actions, np.zeros(steps, np.float32), episode=1, chunk_size=steps)[0]
        remote.insert(chunk)
        chunk_s = timed(lambda: remote.insert(chunk), min(args.repeats, 15))  # 15 x 50 stays under min_size
        ray.get(owner.close.remote())
    finally:
        ray.shutdown()

    cfg = config
    agent_rows = cfg.learner.batch_size - round(cfg.learner.batch_size * cfg.replay.demo_fraction)
    print(f"{cfg.env.task} {cfg.env.image_size}x{cfg.env.image_size}, method {cfg.learner.method}, batch "
          f"{cfg.learner.batch_size} ({agent_rows} agent rows), samples_per_insert {cfg.replay.samples_per_insert:g},"
          f" publish every {cfg.learner.publish_period} updates, actors sync every {cfg.actor.param_sync_period} "
          "steps")  # fmt: skip
    print(f"parameter bundle (policy + D): {size / 1e6:.2f} MB; ray.put + fetch of one version "
          f"{parameter_s * 1e3:.1f} ms")  # fmt: skip
    print(
        f"one transition: {frame / 1e3:.1f} kB; a {steps}-step chunk through the ReplayOwner {chunk_s * 1e3:.1f} "
        f"ms ({steps * frame / chunk_s / 1e6:.0f} MB/s, {steps / chunk_s:.0f} transitions/s through the owner)"
    )
    print(
        "| actors | env steps/s wanted | into the replay | updates/s for samples_per_insert | versions/s at "
        f"{args.learner_rate:g} updates/s | parameter bytes/s out |"
    )
    for n in (1, 2, 32, 128):
        wanted = n * args.actor_rate
        updates = cfg.replay.samples_per_insert * wanted / agent_rows
        versions = args.learner_rate / cfg.learner.publish_period
        fetch_rate = min(versions, args.actor_rate / cfg.actor.param_sync_period)
        print(f"| {n} | {wanted:.0f} | {wanted * frame / 1e6:.1f} MB/s | {updates:.1f} | {versions:.3f} | "
              f"{n * fetch_rate * size / 1e6:.2f} MB/s |")  # fmt: skip
    held = args.learner_rate * agent_rows / cfg.replay.samples_per_insert
    print(f"the learner at {args.learner_rate:g} updates/s admits {held:.1f} env steps/s in all (rate limiter)")


if __name__ == "__main__":
    main()
