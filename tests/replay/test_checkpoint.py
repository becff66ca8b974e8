"""Replay checkpoints restore contents and sampler state exactly; bad files are refused, old ones survive."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.replay.tables import episode, make_replay
from trail.replay import ReplayCheckpointError, episode_chunks, load_replay, save_replay

DEMOS = ((6, 7), (8, 8))


def _samples(replay, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for _ in range(count):
        sampled = replay.sample(32)
        out.append((sampled.batch.observation["proprio"].clone(), sampled.batch.weight.clone()))
        replay.update_priorities(sampled.keys, np.abs(sampled.batch.observation["proprio"][:, 0].numpy()) % 7)
    return out


def test_restore_continues_exactly(tmp_path):
    settings = {"demos": DEMOS, "demo_fraction": 0.25, "constraint_batch_size": 4, "constraint_frames": 3}
    original = make_replay(**settings)
    _samples(original, 3)
    path = save_replay(original, tmp_path / "replay.npz")
    expected = _samples(original, 4)
    restored = make_replay(episodes=(), **settings)  # same config and demos, empty agent table
    load_replay(restored, path)
    assert restored.size() == original.size()
    for (obs_a, w_a), (obs_b, w_b) in zip(expected, _samples(restored, 4), strict=True):
        torch.testing.assert_close(obs_a, obs_b)
        torch.testing.assert_close(w_a, w_b)
    obs, act, rew = episode(5, 9)  # and writers can go on appending after a restore
    for chunk in episode_chunks(obs, act, rew, episode=9):
        restored.insert(chunk)
    assert restored.size() == original.size() + 5
    original.close()
    restored.close()


def test_bad_files_give_one_line_errors_and_keep_the_last_checkpoint(tmp_path, monkeypatch):
    replay = make_replay()
    replay.sample(8)
    path = save_replay(replay, tmp_path / "replay.npz")
    good = path.read_bytes()

    def explode(*args, **kwargs):
        raise KeyboardInterrupt  # the process is stopped in the middle of writing

    monkeypatch.setattr(np, "savez", explode)
    with pytest.raises(KeyboardInterrupt):
        save_replay(replay, path)
    monkeypatch.undo()
    assert path.read_bytes() == good and sorted(p.name for p in tmp_path.iterdir()) == ["replay.npz"]

    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good[: len(good) // 2])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a checkpoint")
    for bad in (truncated, garbage, tmp_path / "missing.npz"):
        with pytest.raises(ReplayCheckpointError) as error:
            load_replay(make_replay(episodes=()), bad)
        assert str(bad) in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(ReplayCheckpointError, match="capacity 200, expected 50"):
        load_replay(make_replay(episodes=(), capacity=50), path)
    replay.close()
