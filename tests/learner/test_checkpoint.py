"""Run checkpoints: a restored learner continues bit for bit, files are atomic and pruned, bad files refused."""

from __future__ import annotations

import errno
import os
import pickle
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import torch

from tests.learner.setups import small_config
from tests.replay.tables import make_replay
from trail.learner.checkpoint import (
    MANIFEST_FILE,
    CheckpointError,
    checkpoint_step,
    checkpoint_time,
    choose_checkpoint,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    newest_good_checkpoint,
    save_checkpoint,
    sweep_stale,
    verify_checkpoint,
)
from trail.learner.learner import Learner
from trail.synthetic import SyntheticPixels, pixel_spaces


def _setup(method: str):
    config = small_config(method, learner={"target_update_period": 2})
    space, action = pixel_spaces(config.env.image_size)
    data = SyntheticPixels(space, action, 32, 8, 8 if method == "trail" else 0, seed=1)
    return config, space, action, data


@pytest.mark.parametrize("method", ["trail", "bc"])
def test_a_restored_learner_continues_exactly_like_the_original(tmp_path, method):
    config, space, action, data = _setup(method)
    original = Learner(config, space, action)
    for _ in range(3):
        original.step(data.batch())
    original.export_params()
    save_checkpoint(tmp_path, {"learner": original.state_dict()})
    batches = [data.batch() for _ in range(3)]
    expected = [original.step(batch).metrics for batch in batches]

    torch.manual_seed(123)  # the restore must bring back the RNG state, whatever happened since
    restored = Learner(config, space, action)
    restored.load_state_dict(load_checkpoint(tmp_path)["learner"])
    assert (restored.steps, restored.param_version) == (3, 1)
    assert [restored.step(batch).metrics for batch in batches] == expected
    for (name, a), b in zip(original.networks.state_dict().items(), restored.networks.state_dict().values(),
                            strict=True):  # fmt: skip
        assert torch.equal(a, b), name


def test_checkpoints_are_pruned_to_the_last_k_and_a_same_step_save_replaces(tmp_path):
    for step in (10, 20, 30, 40):
        save_checkpoint(tmp_path, {"learner": {"steps": step}, "note": "periodic"}, keep=2)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-000000030", "step-000000040"]
    save_checkpoint(tmp_path, {"learner": {"steps": 40}, "note": "final"}, keep=2)
    assert load_checkpoint(latest_checkpoint(tmp_path))["note"] == "final"
    assert sorted(os.listdir(tmp_path)) == ["step-000000030", "step-000000040"]  # no temporaries left
    (tmp_path / "step-abc").mkdir()  # not one of ours, even holding a learner.pt
    (tmp_path / "step-abc" / "learner.pt").write_bytes(b"")
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-000000030", "step-000000040"]


class _Killed(BaseException):
    """What a SIGKILL midway through a removal looks like to the files: the rest never happens."""


def test_a_kill_midway_through_pruning_leaves_every_listed_checkpoint_whole(tmp_path, monkeypatch):
    replay = make_replay()
    for step in (10, 20):
        save_checkpoint(tmp_path, {"learner": {"steps": step}}, replay, keep=2)
    delete = shutil.rmtree

    def killed_after_the_replay(path, ignore_errors=False):  # rmtree removes file by file; die after the first
        if (Path(path) / "replay.npz").exists():
            (Path(path) / "replay.npz").unlink()
            raise _Killed
        delete(path, ignore_errors=ignore_errors)

    monkeypatch.setattr(shutil, "rmtree", killed_after_the_replay)
    with pytest.raises(_Killed):
        save_checkpoint(tmp_path, {"learner": {"steps": 30}}, replay, keep=2)  # pruning step-10 is killed
    monkeypatch.undo()
    replay.close()
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-000000020", "step-000000030"]
    assert all(verify_checkpoint(p) is None for p in list_checkpoints(tmp_path))
    assert [p.name for p in sweep_stale(tmp_path)] == [f".step-000000010.old-{os.getpid()}"]  # its remains
    assert sorted(os.listdir(tmp_path)) == ["step-000000020", "step-000000030"]


def test_truncated_and_non_plain_checkpoints_are_one_line_errors_naming_the_file(tmp_path):
    path = save_checkpoint(tmp_path, {"learner": {"steps": 1, "weights": torch.ones(1000)}}) / "learner.pt"
    path.write_bytes(path.read_bytes()[:500])
    with pytest.raises(CheckpointError, match="cannot be loaded") as error:
        load_checkpoint(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)

    class Arbitrary:  # an object pickled into the file: weights_only refuses to run its code
        def __reduce__(self):
            return (print, ("executed",))

    with open(path, "wb") as file:
        pickle.dump({"format": 1, "learner": Arbitrary()}, file, protocol=2)
    with pytest.raises(CheckpointError, match="cannot be loaded") as error:
        load_checkpoint(tmp_path)
    assert "weights_only" not in str(error.value)  # torch's advice to load it unsafely is never passed on
    path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="cannot be loaded") as error:
        load_checkpoint(path)
    assert "weights_only" not in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing")


def test_a_damaged_newest_checkpoint_is_passed_over_for_the_newest_that_verifies(tmp_path):
    for step in (10, 20, 30):
        save_checkpoint(tmp_path, {"learner": {"steps": step, "weights": torch.full((100,), float(step))}})
    newest = tmp_path / "step-000000030" / "learner.pt"
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, one bit pattern changed: only the checksum sees it
    newest.write_bytes(bytes(data))
    (tmp_path / "step-000000020" / "learner.pt").write_bytes(b"")  # truncated
    said: list[str] = []
    assert newest_good_checkpoint(tmp_path, said.append) == tmp_path / "step-000000010"
    assert "SHA-256" in said[0] and "step-000000030" in said[0] and "0 bytes" in said[1]
    assert verify_checkpoint(tmp_path / "step-000000010") is None
    (tmp_path / "step-000000010" / "learner.pt").unlink()
    assert newest_good_checkpoint(tmp_path) is None


def test_a_checkpoint_without_a_manifest_verifies_by_loading(tmp_path):
    path = save_checkpoint(tmp_path, {"learner": {"steps": 5}})
    (path / MANIFEST_FILE).unlink()  # as written before manifests existed
    assert verify_checkpoint(path) is None and checkpoint_time(path) == (path / "learner.pt").stat().st_mtime
    (path / "learner.pt").write_bytes(b"garbage")
    assert "cannot be loaded" in verify_checkpoint(path)


def test_the_manifest_records_when_the_save_began(tmp_path):
    before = time.time()
    path = save_checkpoint(tmp_path, {"learner": {"steps": 5}})
    assert before <= checkpoint_time(path) <= time.time()


def test_stale_staging_directories_of_dead_writers_are_swept_and_live_ones_kept(tmp_path):
    child = subprocess.Popen(["sleep", "30"])
    try:
        gone = tmp_path / ".step-000000040.tmp-999999999"
        retired = tmp_path / ".step-000000020.old-999999998"
        live = tmp_path / f".step-000000060.tmp-{child.pid}"
        for directory in (gone, retired, live):
            directory.mkdir()
            (directory / "learner.pt").write_bytes(b"partial")
        (tmp_path / "notes").mkdir()
        assert sorted(sweep_stale(tmp_path)) == sorted([gone, retired])
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, "notes"])
    finally:
        child.kill()
        child.wait()


def test_a_full_disk_is_one_line_leaving_no_partial_directory_and_the_previous_checkpoint(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, {"learner": {"steps": 10}})

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full)
    with pytest.raises(CheckpointError) as error:
        save_checkpoint(tmp_path, {"learner": {"steps": 20}})
    message = str(error.value)
    assert "step-000000020" in message and "no space left" in message and "step-000000010" in message
    assert "\n" not in message and os.listdir(tmp_path) == ["step-000000010"]


def test_torch_s_runtime_error_on_a_full_disk_is_the_same_one_line_and_other_errors_pass(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, {"learner": {"steps": 10}})

    def zip_writer_failed(*args, **kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:664] . PytorchStreamWriter failed writing file")

    monkeypatch.setattr(torch, "save", zip_writer_failed)
    free = {"bytes": 1 << 20}
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda path: real(path)._replace(free=free["bytes"]))
    with pytest.raises(CheckpointError, match="step-000000020: no space left on the device"):
        save_checkpoint(tmp_path, {"learner": {"steps": 20}})
    free["bytes"] = 1 << 40  # room enough: not a full disk, so torch's own error is not renamed
    with pytest.raises(RuntimeError, match="PytorchStreamWriter"):
        save_checkpoint(tmp_path, {"learner": {"steps": 20}})
    assert os.listdir(tmp_path) == ["step-000000010"]


def test_a_commands_checkpoint_is_a_kept_step_a_directory_a_file_or_the_newest(tmp_path):
    for step in (10, 20, 30):
        save_checkpoint(tmp_path, {"learner": {"steps": step}}, keep=3)
    kept = {checkpoint_step(path): path / "learner.pt" for path in list_checkpoints(tmp_path)}
    newest, middle = kept[30], kept[20]
    assert choose_checkpoint(tmp_path, None) == newest
    assert choose_checkpoint(tmp_path, "20") == middle  # a learner step of a kept checkpoint
    assert choose_checkpoint(tmp_path, str(middle.parent)) == middle
    assert choose_checkpoint(tmp_path, str(middle)) == middle
    with pytest.raises(CheckpointError, match=r"^--checkpoint 25: no checkpoint at that .* \(kept: 10, 20, 30\)$"):
        choose_checkpoint(tmp_path, "25")
