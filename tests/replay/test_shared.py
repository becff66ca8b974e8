"""The shared-memory backend across processes: concurrent writers, a sampling reader, and cleanup of /dev/shm."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from trail.replay import LocalReplay, episode_chunks
from trail.sections import ReplayConfig

SHAPE = (16, 16, 3)
SPACE = gym.spaces.Dict(
    {"pixels_front": gym.spaces.Box(0, 255, SHAPE, np.uint8), "code": gym.spaces.Box(0, 1e12, (1,), np.float32)}
)
ACTIONS = gym.spaces.Box(-1, 1, (2,), np.float32)
STEPS = 25


def pattern(codes: np.ndarray) -> np.ndarray:
    """The pixels a frame with this code must hold: a checksum over every byte of the frame."""
    codes = np.asarray(codes, np.int64).reshape(-1, 1)
    return ((codes * 31 + np.arange(np.prod(SHAPE))) % 251).astype(np.uint8).reshape(-1, *SHAPE)


MIN_EPISODES = 40  # per writer: 2 x 40 x 26 frames through a ring of 300, which turns over about 7 times
ENOUGH_BATCHES = 30


def _writer(handle, writer: int, enough, results) -> None:
    """Write episodes until the reader has seen enough (and at least MIN_EPISODES, so the ring turns over)."""
    replay = LocalReplay.connect(handle)
    chunks = episodes = 0
    while episodes < MIN_EPISODES or not enough.is_set():
        codes = writer * 1_000_000 + episodes * 100 + np.arange(STEPS + 1)  # exact in float32 (< 2**24)
        observations = {"pixels_front": pattern(codes), "code": codes[:, None].astype(np.float32)}
        for chunk in episode_chunks(
            observations, np.zeros((STEPS, 2), np.float32), np.zeros(STEPS, np.float32),
            episode=writer * 1_000_000 + episodes, actor=writer, chunk_size=7,
        ):  # fmt: skip
            replay.insert(chunk)
            chunks += 1
            time.sleep(0.002)  # a few env steps' worth, so the reader samples while the ring turns over
        episodes += 1
    replay.close()
    results.put((writer, episodes, chunks))


def test_two_writers_and_a_reader_never_see_torn_frames():
    # A small ring turns over many times a second: without the sampler's overwrite check this test fails.
    config = ReplayConfig(capacity=300, demo_fraction=0.0, constraint_batch_size=0, min_size=1)
    replay = LocalReplay.create(config, SPACE, ACTIONS)
    context = multiprocessing.get_context("spawn")
    results, enough = context.Queue(), context.Event()
    writers = [context.Process(target=_writer, args=(replay.handle, w, enough, results)) for w in (1, 2)]
    for process in writers:
        process.start()
    batches = 0
    seen_writers: set[int] = set()
    try:
        deadline = time.monotonic() + 600  # a hang guard: the writers stop once the reader has seen enough
        while any(p.is_alive() for p in writers):
            assert time.monotonic() < deadline, f"writers still running after {batches} batches"
            if batches >= ENOUGH_BATCHES and seen_writers == {1, 2}:
                enough.set()
            if replay.size() < 64:
                time.sleep(0.01)
                continue
            batch = replay.sample(64).batch
            for observation in (batch.observation, batch.next_observation):
                codes = observation["code"][:, 0].numpy().astype(np.int64)
                np.testing.assert_array_equal(observation["pixels_front"].numpy(), pattern(codes))
            codes = batch.observation["code"][:, 0].numpy().astype(np.int64)
            np.testing.assert_array_equal(batch.next_observation["code"][:, 0].numpy().astype(np.int64), codes + 1)
            seen_writers |= set(codes // 1_000_000)
            batches += 1
        for process in writers:
            process.join(60)
        reports = [results.get(timeout=60) for _ in writers]
        assert all(p.exitcode == 0 for p in writers)
        assert batches >= ENOUGH_BATCHES and seen_writers == {1, 2}
        assert all(episodes >= MIN_EPISODES for _, episodes, _ in reports)
        storage = replay.tables["agent"]
        total_chunks = sum(chunks for _, _, chunks in reports)
        assert storage.commits_since(0)[1] == total_chunks  # every chunk published exactly once
        replay.sampler.refresh()
        live = replay.sampler.agent
        live_episodes = np.unique(storage.arrays["episode"][live.position >= 0])
        # Everything still stored is whole and consistent: each live frame is a frame some writer wrote.
        alive = live.position >= 0
        np.testing.assert_array_equal(
            storage.arrays["obs.pixels_front"][alive], pattern(storage.arrays["obs.code"][alive, 0])
        )
        assert len(live_episodes) >= 300 // (STEPS + 1) - 2
    finally:
        for process in writers:
            process.kill() if process.is_alive() else None
        replay.close()


def _segments(names: list[str]) -> list[str]:
    return [name for name in names if Path("/dev/shm", name.lstrip("/")).exists()]


_OWNER = textwrap.dedent(
    """
    import signal, sys, time
    # A runner started in the background hands on SIGINT ignored; the owner under test is a terminal's job.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    import gymnasium as gym, numpy as np
    from trail.sections import ReplayConfig
    from trail.replay import LocalReplay
    space = gym.spaces.Dict({"pixels_front": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)})
    replay = LocalReplay.create(ReplayConfig(capacity=64), space, gym.spaces.Box(-1, 1, (2,), np.float32),
                                random_capacity=16)
    print(" ".join(h.name for h in replay.handle.tables.values()), flush=True)
    time.sleep(60)
    """
)


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["ctrl-c", "term", "kill-9"])
def test_shared_memory_is_unlinked_when_the_owner_stops(how):
    owner = subprocess.Popen([sys.executable, "-c", _OWNER], stdout=subprocess.PIPE, text=True, env=os.environ)
    try:
        names = owner.stdout.readline().split()
        assert len(names) == 3 and len(_segments(names)) == 3
        owner.send_signal(how)
        owner.wait(60)
        deadline = time.monotonic() + 120  # after kill -9 Python's resource tracker unlinks them
        while _segments(names) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _segments(names) == []
    finally:
        owner.kill()


def test_close_unlinks_and_is_idempotent():
    replay = LocalReplay.create(ReplayConfig(capacity=32), SPACE, ACTIONS)
    names = [h.name for h in replay.handle.tables.values()]
    assert _segments(names) == names
    replay.close()
    replay.close()
    assert _segments(names) == []
