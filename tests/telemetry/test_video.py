"""Episode frames as video: captions that say D(s), the step and the reward; a GIF of every frame at its rate."""

from __future__ import annotations

import numpy as np
from PIL import Image

from trail.telemetry.video import caption, captioned, write_gif


def test_a_caption_names_the_score_the_step_and_the_reward_that_led_to_the_frame():
    scores, rewards = [0.25, 0.5, 0.75], [1.0, 0.0]
    assert caption(scores, rewards, 0) == "D=0.25  step 0"
    assert caption(scores, rewards, 1, episode=2) == "D=0.50  step 1  r=1  ep 2"
    assert caption([], rewards, 2) == "step 2  r=0"  # an episode D did not score (BC, a D-free run)


def test_frames_are_upscaled_by_nearest_neighbour_under_a_dark_caption_band():
    frames = np.random.default_rng(0).integers(0, 255, (3, 16, 24, 3), dtype=np.uint8)
    out = list(captioned(frames, [0.1, 0.2, 0.3], [0.0, 1.0], side=64))
    assert [image.shape for image in out] == [(64, 96, 3)] * 3
    # below the band each source pixel becomes a 4 x 4 block, untouched
    np.testing.assert_array_equal(out[1][32:], frames[1].repeat(4, 0).repeat(4, 1)[32:])
    band, dimmed = out[0][:24], frames[0].repeat(4, 0).repeat(4, 1)[:24] // 3
    text = (band != dimmed).any(-1)
    assert 0 < text.mean() < 0.5  # the caption's pixels, on a band otherwise dimmed to a third
    assert list(captioned([], [], [], side=64)) == []


def test_a_gif_holds_every_frame_at_the_episode_rate_and_replaces_nothing_half_written(tmp_path):
    frames = [np.full((8, 8, 3), value, np.uint8) for value in (0, 120, 250)]
    path = write_gif(tmp_path / "videos" / "evaluator-000000040.gif", frames, fps=20)
    with Image.open(path) as gif:
        assert gif.n_frames == 3 and gif.size == (8, 8) and gif.info["duration"] == 50 and gif.info["loop"] == 0
        gif.seek(2)
        assert np.asarray(gif.convert("RGB"))[0, 0].tolist() == [250, 250, 250]
    assert sorted(p.name for p in path.parent.iterdir()) == ["evaluator-000000040.gif"]  # no staging file left
