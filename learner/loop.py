"""The learner loop: sample through the replay client, update, send priorities back, publish parameters.

Thin by design: the math is `Learner.step`; waiting for data and pacing against the actors is the replay's
rate limiter; this loop only wires them together and reports the learner rows of metrics.jsonl.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator
from typing import Any

import torch

from trail.batch import Batch
from trail.config import Config, constraint_set_size
from trail.learner.learner import Learner
from trail.params import ParameterSource
from trail.replay.sampler import ReplayError, SampledBatch


class LearnerLoop:
    """Runs `Learner.step` on replay batches; publishes every `learner.publish_period` steps.

    With `learner.prefetch`, the next batch is sampled (and on CUDA copied to the device on a side stream)
    while the device runs the current step; its priorities then reach the replay after that next sample.
    """

    def __init__(self, config: Config, learner: Learner, replay: Any, params: ParameterSource):
        self.config, self.learner, self.replay, self.params = config, learner, replay, params
        self.constraint_size = constraint_set_size(config)
        self._origin: tuple[int, float] | None = None  # (learner step, time) of the first step() call
        self.last_batch: Batch | None = None
        device = learner.device
        mode = config.learner.prefetch
        self.prefetch = mode == "on" or (mode == "auto" and device.type == "cuda")
        self._copies = torch.cuda.Stream(device) if self.prefetch and device.type == "cuda" else None
        self._next: SampledBatch | None = None

    def publish(self) -> int:
        """Export and publish the current parameters; returns their version."""
        bundle = self.learner.export_params()
        self.params.publish(bundle)
        return int(bundle["version"])

    def step(self, timeout: float | None = None) -> dict[str, Any]:
        """One update: wait for the rate limiter, sample, step, update priorities, publish when due."""
        if self._origin is None:
            self._origin = (self.learner.steps, time.monotonic())
        sampled, self._next = self._next, None
        if sampled is None:
            sampled = self._sample(timeout)
        if self._copies is not None:  # the step's kernels wait for its batch's copy, and keep its memory alive
            compute = torch.cuda.current_stream(self.learner.device)
            compute.wait_stream(self._copies)
            _record_stream(sampled.batch, compute)
        self.last_batch = sampled.batch  # for the dashboard's constraining-set images
        pending = self.learner.launch(sampled.batch)
        if self.prefetch:
            try:
                self._next = self._sample(timeout=0.0)
            except ReplayError:  # rate-limited now: the next step waits for its own batch
                self._next = None
        result = self.learner.finish(pending)
        if result.priorities is not None:
            self.replay.update_priorities(sampled.keys, result.priorities)
        # Step 1 fixes the feature standardisation (Learner._fit_features): publish it at once, so actors stop
        # acting and scoring on raw features after one update instead of after a whole publish period.
        fitted = self.learner.steps == 1 and self.config.learner.standardize_features
        if fitted or self.learner.steps % self.config.learner.publish_period == 0:
            self.publish()
        return {
            **result.metrics,
            "time": time.time(),
            "role": "learner",
            "learner_step": self.learner.steps,
            "param_version": self.learner.param_version,
            "updates_per_second": (self.learner.steps - self._origin[0])
            / max(time.monotonic() - self._origin[1], 1e-9),
        }

    def _sample(self, timeout: float | None) -> SampledBatch:
        sampled = self.replay.sample(self.config.learner.batch_size, self.constraint_size, timeout=timeout)
        if self._copies is None:
            return sampled
        with torch.cuda.stream(self._copies):  # from the sampler's pinned buffers, asynchronously
            return dataclasses.replace(sampled, batch=sampled.batch.to(self.learner.device, non_blocking=True))

    def run(
        self, max_steps: int, should_stop: Callable[[], bool] | None = None, timeout: float | None = None
    ) -> Iterator[dict[str, Any]]:
        """Steps until `max_steps` (total) or `should_stop()`, yielding each step's metrics row."""
        if self.params.version() != self.learner.param_version or self.learner.param_version == 0:
            self.publish()  # actors wait for a version; a resumed learner republishes into fresh shared memory
        while self.learner.steps < max_steps and not (should_stop and should_stop()):
            yield self.step(timeout)


def _record_stream(batch: Batch, stream: torch.cuda.Stream) -> None:
    """Tell the caching allocator that `stream` uses the batch's tensors (they were allocated on another)."""
    for field in dataclasses.fields(batch):
        value = getattr(batch, field.name)
        for tensor in value.values() if isinstance(value, dict) else [value]:
            if isinstance(tensor, torch.Tensor):
                tensor.record_stream(stream)
