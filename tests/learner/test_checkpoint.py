"""Run checkpoints: a restored learner continues bit for bit, files are atomic and pruned, bad files refused."""

from __future__ import annotations

import os
import pickle

import pytest
import torch

from trail.learner.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from trail.learner.learner import Learner
from trail.synthetic import SyntheticPixels, pixel_spaces

from ..learner.test_learner import small_config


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
