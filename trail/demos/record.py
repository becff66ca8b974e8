"""Scripted-expert demonstrations recorded in worker processes: the first successful episodes over a seed range.

`trail-demos` keeps only successful episodes (`trail-teleop` keeps what its operator kept); the result depends on
the first seed only, never on how many workers record it.
"""

from __future__ import annotations

import concurrent.futures
import concurrent.futures.process
import contextlib
import dataclasses
import functools
import json
import multiprocessing
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from trail.demos.episodes import DemoError, Episode, EpisodeSteps
from trail.envs import make_task
from trail.tasks.env import ManipulationEnv
from trail.tasks.experts import scripted_expert

HOLDOUT_SEED_OFFSET = 1_000_000  # holdout episodes start at seed + this, so they never share a train seed

ProgressCallback = Callable[[int, int], None]  # (episodes attempted, successful episodes kept)


@dataclasses.dataclass
class Recording:
    """The successful episodes of a `record` call and how many seeds it took to get them."""

    episodes: list[Episode]
    attempts: int

    @property
    def discarded(self) -> int:
        return self.attempts - len(self.episodes)

    @property
    def success_rate(self) -> float:
        return len(self.episodes) / max(self.attempts, 1)


@functools.lru_cache(maxsize=4)
def _env(task: str, variant_json: str) -> ManipulationEnv:
    """One env per process and variant: episodes reset it with their seed, so reuse changes nothing."""
    return make_task(task, **json.loads(variant_json))


def record_episode(task: str, seed: int, variant: Mapping[str, Any] | None = None) -> Episode:
    """Reset `task` with `seed` and run its scripted expert (seeded with `seed` too) until the env truncates."""
    env = _env(task, json.dumps(dict(variant or {}), sort_keys=True))
    try:
        observation, info = env.reset(seed=seed)
        initial_poses = {name: list(pose) for name, pose in env.unwrapped.initial_poses.items()}
        expert = scripted_expert(env, seed=seed)
        steps = EpisodeSteps(observation, info)
        terminated = truncated = False
        while not (terminated or truncated):
            action = expert(observation)
            step = env.step(action)
            steps.add(action, step)
            observation, _, terminated, truncated, _ = step
    except Exception as error:
        raise DemoError(f"{task} episode with seed {seed}: {type(error).__name__}: {error}") from error
    return steps.episode(seed, initial_poses)


def _record_in_worker(job: tuple[str, int, dict[str, Any]]) -> Episode:
    return record_episode(*job)


@contextlib.contextmanager
def _episodes(task: str, seeds: range, variant: dict[str, Any], workers: int) -> Iterator[Iterator[Episode]]:
    """Episodes of `seeds` in seed order; with workers > 1 from a process pool, stopped when the caller is done."""
    if workers <= 1:
        yield (record_episode(task, seed, variant) for seed in seeds)
        return
    # spawn, not fork: MuJoCo's GL contexts must never be copied into a child. A worker that dies raises
    # BrokenProcessPool here instead of hanging; leaving early cancels the episodes not yet started.
    context = multiprocessing.get_context("spawn")
    pool = concurrent.futures.ProcessPoolExecutor(min(workers, len(seeds)), mp_context=context)
    try:
        yield pool.map(_record_in_worker, [(task, seed, variant) for seed in seeds])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def record(
    task: str,
    episodes: int,
    *,
    seed: int = 0,
    workers: int = 1,
    variant: Mapping[str, Any] | None = None,
    progress: ProgressCallback | None = None,
    max_attempts: int | None = None,
) -> Recording:
    """The first `episodes` successful expert episodes over seeds `seed, seed + 1, ...`, recorded by `workers`.

    Failed episodes are discarded; after `max_attempts` seeds (default 3 * episodes + 10) without enough
    successes it raises `DemoError`. The result depends on `seed` only, never on `workers`.
    """
    if episodes < 1:
        raise DemoError(f"episodes={episodes}: expected at least 1")
    variant = dict(variant or {})
    limit = max_attempts if max_attempts is not None else 3 * episodes + 10
    kept: list[Episode] = []
    attempts = 0
    try:
        with _episodes(task, range(seed, seed + limit), variant, workers) as results:
            for episode in results:
                attempts += 1
                if episode.success:
                    kept.append(episode)
                if progress is not None:
                    progress(attempts, len(kept))
                if len(kept) == episodes:
                    return Recording(kept, attempts)
    except concurrent.futures.process.BrokenProcessPool as error:
        raise DemoError(f"a process recording {task} died after {attempts} episodes (workers={workers})") from error
    raise DemoError(
        f"the scripted expert of {task} solved {len(kept)} of {attempts} episodes (seeds {seed}..{seed + limit - 1}); "
        f"{episodes} were asked for"
    )
