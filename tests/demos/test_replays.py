"""Demonstrations replayed in another body: the same states frame by frame, other looks."""

from __future__ import annotations

import numpy as np

from trail.demos.record import record
from trail.demos.replays import late_frames, paired_frames
from trail.tasks import make

VARIANT = {"observation": "features", "episode_length": 12}


def test_paired_frames_are_the_recorded_states_in_the_other_body_over_the_asked_span():
    recorded = record("jaco/reach", 2, seed=3, variant={**VARIANT, "appearance": "expert"}).episodes
    env = make("jaco/reach", appearance="agent", **VARIANT)
    try:
        early = paired_frames(env, recorded, 0, 2)  # TRAIL-early's constraining frames, K = 2
        late = late_frames(env, recorded)  # frames 6.. of 13: the second half
    finally:
        env.close()
    assert early.episodes == late.episodes == 2
    assert len(early.recorded["prop_offsets"]) == len(early.replayed["prop_offsets"]) == 2 * 2
    assert len(late.recorded["prop_offsets"]) == 2 * (13 - 6)
    np.testing.assert_array_equal(early.recorded["prop_offsets"][:2], recorded[0].observations["prop_offsets"][:2])
    np.testing.assert_array_equal(late.recorded["prop_offsets"][-7:], recorded[1].observations["prop_offsets"][6:])
    for pairs in (early, late):  # the same physics, frame by frame; only the body's colour differs
        for key in ("prop_offsets", "arm_joint_pos", "task_state"):
            np.testing.assert_allclose(pairs.recorded[key], pairs.replayed[key], atol=1e-5, err_msg=key)
        assert np.all(pairs.recorded["body_appearance"] == 1.0) and np.all(pairs.replayed["body_appearance"] == 0.0)
