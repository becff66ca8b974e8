"""An episode's frames as a video: upscaled and captioned with D(s), the step and the reward (trail-eval's MP4),
and written as an animated GIF (the trackers' evaluation videos, which every browser plays)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

VIDEO_FPS = 20  # the Jaco and Sawyer tasks' control rate (tasks/env.py's render_fps)
_BAND = 24  # the dark band under a caption, in pixels of the upscaled frame


def caption(scores: Sequence[float], rewards: Sequence[float], t: int, episode: int | None = None) -> str:
    """Frame `t`'s caption: D(s) when the episode was scored, the step, the reward that led to it, the episode."""
    parts = [f"D={scores[t]:.2f}"] if len(scores) else []
    parts.append(f"step {t}")
    if t > 0:
        parts.append(f"r={rewards[t - 1]:g}")
    if episode is not None:
        parts.append(f"ep {episode}")
    return "  ".join(parts)


def upscaled_size(height: int, width: int, side: int) -> tuple[int, int]:
    """(width, height) of a frame upscaled until its short side is at least `side` (never downscaled)."""
    scale = max(1.0, side / min(height, width))
    return round(width * scale), round(height * scale)


def captioned(frames: Sequence[np.ndarray], scores: Sequence[float], rewards: Sequence[float], side: int,
              episode: int | None = None) -> Iterator[np.ndarray]:  # fmt: skip
    """The frames (RGB uint8) upscaled by nearest neighbour until their short side is at least `side`, each with
    its caption on a dark band."""
    import cv2

    if not len(frames):
        return
    size = upscaled_size(*frames[0].shape[:2], side)
    font = 0.5 if min(size) >= 256 else 0.35  # the caption fits a 128-pixel frame
    for t, frame in enumerate(frames):
        image = cv2.resize(np.ascontiguousarray(frame), size, interpolation=cv2.INTER_NEAREST)
        image[:_BAND] //= 3  # keeps the caption legible on any scene
        text = caption(scores, rewards, t, episode)
        cv2.putText(image, text, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, font, (255, 255, 255), 1, cv2.LINE_AA)
        yield image


def write_gif(path: str | Path, frames: Sequence[np.ndarray], fps: float = VIDEO_FPS) -> Path:
    """Write RGB frames as a looping GIF at `fps`, atomically (a hidden temporary name, then renamed)."""
    from PIL import Image

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = target.with_name(f".{target.stem}.tmp-{os.getpid()}{target.suffix}")
    images = [Image.fromarray(np.asarray(frame, np.uint8)) for frame in frames]
    try:
        images[0].save(staging, format="GIF", save_all=True, append_images=images[1:], loop=0,
                       duration=max(round(1000 / fps), 20))  # fmt: skip
        os.replace(staging, target)
    except BaseException:
        staging.unlink(missing_ok=True)
        raise
    return target
