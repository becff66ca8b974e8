"""The shared parameter source: whole bundles across processes, versions, and a real learner's export."""

from __future__ import annotations

import multiprocessing
import time
from pathlib import Path

import torch

from trail.params import ParameterSource, SharedParameters


def _bundle(version: int) -> dict:
    fill = float(version)
    return {
        "version": version,
        "learner_step": 10 * version,
        "encoder": {"w": torch.full((64, 33), fill), "steps": torch.tensor(version, dtype=torch.int64)},
        "policy": {"b": torch.full((7,), fill)},
        "discriminator": None,
    }


def _reader(handle, wanted: int, results) -> None:
    source = SharedParameters.connect(handle)
    seen, torn, last = 0, 0, 0
    deadline = time.monotonic() + 600  # a hang guard
    while seen < wanted and time.monotonic() < deadline:
        bundle = source.fetch(newer_than=last)
        if bundle is None:
            continue
        version = bundle["version"]
        values = {bundle["encoder"]["w"].unique().tolist()[0], bundle["policy"]["b"].unique().tolist()[0]}
        torn += len(bundle["encoder"]["w"].unique()) != 1 or values != {float(version)}
        torn += int(bundle["encoder"]["steps"]) != version or bundle["learner_step"] != 10 * version
        seen, last = seen + 1, version
    source.close()
    results.put((seen, torn, last))


def test_readers_in_other_processes_always_get_whole_bundles():
    source = SharedParameters.create(_bundle(0))
    assert isinstance(source, ParameterSource) and source.fetch() is None  # nothing published yet
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    readers = [context.Process(target=_reader, args=(source.handle, 50, results)) for _ in range(2)]
    for reader in readers:
        reader.start()
    version = 0
    deadline = time.monotonic() + 600  # a hang guard
    while any(r.is_alive() for r in readers) and time.monotonic() < deadline:  # publish until both have seen 50
        version += 1
        source.publish(_bundle(version))
    reports = [results.get(timeout=120) for _ in readers]
    for reader in readers:
        reader.join(60)
    assert all(seen == 50 and torn == 0 and 0 < last <= version for seen, torn, last in reports)
    assert source.version() == version
    latest = source.fetch(newer_than=version - 1)
    assert latest["version"] == version and latest["discriminator"] is None
    assert source.fetch(newer_than=version) is None
    name = source.handle.name
    source.close()
    source.close()
    assert not Path("/dev/shm", name).exists()


def test_a_learners_export_round_trips(tmp_path):
    from tests.learner.setups import pixel_setup, small_config

    learner, _ = pixel_setup(small_config("trail"))
    exported = learner.export_params()
    with SharedParameters.create(exported) as source:
        source.publish(exported)
        fetched = source.fetch()
        assert fetched["version"] == exported["version"] == 1
        for module in ("encoder", "policy", "discriminator"):
            assert fetched[module].keys() == exported[module].keys()
            for name, tensor in exported[module].items():
                torch.testing.assert_close(fetched[module][name], tensor)
