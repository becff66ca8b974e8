"""The experiment tests' shared demonstrations: 3 scripted jaco/reach episodes from features, recorded once."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def demos(tmp_path_factory) -> str:
    from trail.demos.record import record
    from trail.demos.store import write_dataset

    root = tmp_path_factory.mktemp("demos")
    variant = {"observation": "features", "episode_length": 30}
    recording = record("jaco/reach", 3, variant=variant)
    write_dataset("trail/jaco-reach/expert-v0", recording.episodes, root, task="jaco/reach", variant=variant)
    return str(root / "trail/jaco-reach/expert-v0")
