"""Sample-to-insert rate limiting: the pure rule, and a writer and a sampler held to the ratio together."""

from __future__ import annotations

import contextlib
import threading
import time

import pytest

from tests.replay.tables import ACTIONS, SPACE, episode
from trail.replay import LocalReplay, ReplayError, episode_chunks
from trail.replay.rate import SampleToInsertRatio
from trail.sections import ReplayConfig


def test_the_rule_keeps_the_difference_within_the_error_band():
    rate = SampleToInsertRatio(samples_per_insert=4.0, min_size=10, error=8.0)
    assert not rate.can_sample(9, 0, 1) and rate.can_insert(9, 0, 100)  # nothing is sampled before min_size
    # At min_size, diff = 40 = offset: the learner may take 8 samples of slack, actors 2 inserts (8 / 4).
    assert rate.can_sample(10, 0, 8) and not rate.can_sample(10, 0, 9)
    assert rate.can_insert(10, 0, 2) and not rate.can_insert(10, 0, 3)
    assert rate.can_insert(12, 8, 2)  # the learner took its samples: actors may go on
    lenient = SampleToInsertRatio.from_tolerance(32.0, 1000, 0.1, 256)
    assert lenient.error == pytest.approx(3200.0)
    assert SampleToInsertRatio.from_tolerance(32.0, 10, 0.1, 256).error == 512.0  # at least two batches


def test_a_writer_and_a_sampler_settle_on_the_ratio():
    config = ReplayConfig(
        capacity=5000, min_size=50, samples_per_insert=4.0, samples_per_insert_tolerance=0.2, constraint_batch_size=0
    )
    replay = LocalReplay.create(config, SPACE, ACTIONS, rate_limit_batch=8)
    with pytest.raises(ReplayError, match=r"waited 0\.2 s"):  # nothing inserted: a sample has to wait
        replay.sample(8, timeout=0.2)
    stop = threading.Event()

    def write() -> None:
        tag = 1
        while not stop.is_set():
            obs, act, rew = episode(10, tag)
            for chunk in episode_chunks(obs, act, rew, episode=tag, chunk_size=5):
                try:
                    replay.insert(chunk, timeout=0.5)
                except ReplayError:
                    if stop.is_set():
                        return
            tag += 1

    writer = threading.Thread(target=write)
    writer.start()
    batches = 60  # each one waits for the writer whenever the ratio says so; the timeout is a hang guard
    for _ in range(batches):
        replay.sample(8, timeout=120.0)
    stop.set()
    writer.join(60)
    inserted, sampled = replay.tables["agent"].traffic()
    assert sampled == 8 * batches
    error = replay.rate.error
    assert abs(4.0 * inserted - sampled - 4.0 * 50) <= error + 4.0 * 5  # within the band, up to one chunk
    replay.close()


def test_whole_chunk_inserts_and_batch_samples_never_deadlock():
    # min_size 200, 32 samples per insert, 50-transition chunks: a band of two batches alone (640 either side)
    # is narrower than one chunk's 1600 samples, so both sides could end up waiting for each other.
    for chunk, batch in ((50, 32), (25, 256), (200, 64)):
        rate = SampleToInsertRatio.from_tolerance(32.0, 200, 0.1, batch, chunk)
        inserted = sampled = 0
        for _ in range(2000):
            can_insert = rate.can_insert(inserted, sampled, chunk)
            can_sample = rate.can_sample(inserted, sampled, batch)
            assert can_insert or can_sample, (chunk, batch, inserted, sampled)
            if can_sample:
                sampled += batch
            else:
                inserted += chunk
        assert sampled > 0 and abs(32.0 * inserted - sampled - 32.0 * 200) <= rate.error + 32.0 * chunk


def test_a_writer_of_long_chunks_is_not_starved_by_one_of_short_chunks():
    # One actor whose episodes AES cuts short (5-transition chunks) and one writing whole 40-transition chunks:
    # both must keep inserting while the learner samples (measured: the long-chunk actor stalled for minutes).
    config = ReplayConfig(
        capacity=20000, min_size=50, samples_per_insert=8.0, samples_per_insert_tolerance=0.1, constraint_batch_size=0
    )
    replay = LocalReplay.create(config, SPACE, ACTIONS, rate_limit_batch=8)
    stop = threading.Event()
    inserted = {5: 0, 40: 0}

    def write(size: int) -> None:
        tag = size * 100_000
        while not stop.is_set():
            obs, act, rew = episode(size, tag)
            try:
                replay.insert(episode_chunks(obs, act, rew, episode=tag, chunk_size=size)[0], timeout=0.2)
                inserted[size] += 1
            except ReplayError:
                pass
            tag += 1

    writers = [threading.Thread(target=write, args=(size,)) for size in inserted]
    for writer in writers:
        writer.start()
    deadline = time.monotonic() + 300.0  # a hang guard: a starved writer never gets its 10 inserts
    while min(inserted.values()) < 10 and time.monotonic() < deadline:
        with contextlib.suppress(ReplayError):
            replay.sample(8, timeout=0.2)
    stop.set()
    for writer in writers:
        writer.join(60)
    replay.close()
    assert inserted[40] >= 10 and inserted[5] >= 10, inserted
