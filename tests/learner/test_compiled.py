"""The learner's fast path: compiled encoders give the eager losses and updates on a fixed batch."""

from __future__ import annotations

import pytest
import torch
import torch._dynamo

from tests.learner.setups import pixel_setup, small_config
from trail.device import autocast, precision_dtype


@pytest.fixture
def compiling():
    """torch.compile on for this test (the suite's conftest turns it off)."""
    previous = torch._dynamo.config.disable  # (pytest's monkeypatch deletes a config module's key on undo)
    torch._dynamo.config.disable = False
    torch._dynamo.reset()
    yield
    torch._dynamo.config.disable = previous
    torch._dynamo.reset()


@pytest.mark.slow  # a cold inductor compile: ~80 s on 2 cores (CI runs it after the fast suite, .ci/run)
def test_compiled_learner_matches_eager_losses_and_networks_on_a_fixed_batch(compiling):
    results = {}
    for compile_ in (False, True):
        config = small_config("trail", learner={"compile": compile_})
        learner, data = pixel_setup(config)
        assert learner.compiled == compile_
        torch._dynamo.utils.counters.clear()
        batch = data.batch()
        rows = [learner.step(batch).metrics for _ in range(3)]
        priorities = learner.step(batch).priorities
        with torch.no_grad():  # what four updates made of the networks, as functions
            outputs = learner.networks.act(batch.observation), learner.discriminator(batch.observation)
        results[compile_] = rows, priorities, outputs
    (eager_rows, eager_priorities, eager_outputs), (rows, priorities, outputs) = results[False], results[True]
    for eager_row, row in zip(eager_rows, rows, strict=True):
        for key in ("discriminator_loss", "critic_loss", "policy_loss", "reward_mean"):
            assert row[key] == pytest.approx(eager_row[key], rel=1e-4, abs=1e-5), key
    torch.testing.assert_close(torch.as_tensor(priorities), torch.as_tensor(eager_priorities), rtol=1e-3, atol=1e-4)
    # (not the parameters themselves: a conv bias before an instance norm has a gradient of rounding noise,
    # which Adam turns into steps of the learning rate's size in either path)
    for output, eager_output in zip(outputs, eager_outputs, strict=True):
        torch.testing.assert_close(output, eager_output, rtol=1e-3, atol=1e-4)
    # and the encoders really ran compiled: critic, target and D graphs (D's train and reward batches)
    assert torch._dynamo.utils.counters["stats"]["unique_graphs"] >= 4


def test_precision_is_float32_on_the_cpu_unless_asked_and_autocast_is_then_a_no_op():
    cpu = torch.device("cpu")
    assert precision_dtype("auto", cpu) is None and precision_dtype("float32", cpu) is None
    assert precision_dtype("bfloat16", cpu) is torch.bfloat16
    layer = torch.nn.Linear(4, 3)
    with autocast(cpu, None):
        assert layer(torch.ones(2, 4)).dtype == torch.float32
    with autocast(cpu, torch.bfloat16):
        assert layer(torch.ones(2, 4)).dtype == torch.bfloat16
