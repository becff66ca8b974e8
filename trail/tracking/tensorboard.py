"""The TensorBoard tracker: one event-file directory per series under <run dir>/tensorboard.

Each series (learner, evaluator, actor-<id>) is its own TensorBoard run, so the actors overlay on one chart per
metric; tags are ``<role>/<metrics.jsonl name>``. A resume that rewound rows TensorBoard had been sent opens that
series' writer with ``purge_step``, so TensorBoard hides the superseded points.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from trail.tracking.points import Point, flat_config

DIRECTORY = "tensorboard"
FLUSH_SECONDS = 2


class TensorBoardTracker:
    name = "tensorboard"

    def __init__(self, run_dir: Path, config: dict[str, Any], previous: dict[str, Any] | None,
                 purge: dict[str, int]) -> None:  # fmt: skip
        from torch.utils.tensorboard import SummaryWriter  # ImportError without the tensorboard package

        self.root, self.purge, self._writer_class = Path(run_dir) / DIRECTORY, purge, SummaryWriter
        self.target = "tensorboard"  # always <run dir>/tensorboard
        self.writers: dict[str, Any] = {}
        if previous is None:  # the run's hyperparameters, once: a resume continues the same runs
            self._hyperparameters(config)
        for series in purge:  # now, not at the series' next row: a series may write none again
            self._writer(series)

    def _writer(self, series: str) -> Any:
        if series not in self.writers:
            self.writers[series] = self._writer_class(str(self.root / series), purge_step=self.purge.get(series),
                                                      flush_secs=FLUSH_SECONDS)  # fmt: skip
        return self.writers[series]

    def _hyperparameters(self, config: dict[str, Any]) -> None:
        from torch.utils.tensorboard.summary import hparams

        writer = self._writer("learner")
        text = "```yaml\n" + yaml.safe_dump(config, sort_keys=False) + "```"
        writer.add_text("config", text, global_step=0)
        flat = {key: ("null" if value is None else value) for key, value in flat_config(config).items()}
        for summary in hparams(flat, {}):  # the HParams dashboard's table: the run's config as columns
            writer.file_writer.add_summary(summary)

    def send(self, points: list[Point]) -> None:
        for point in points:
            writer = self._writer(point.series)
            for key, value in point.values.items():
                writer.add_scalar(f"{point.role}/{key}", value, global_step=point.step, walltime=point.time)

    def image(self, point: Point, name: str, image: np.ndarray) -> None:
        self._writer(point.series).add_image(f"{point.role}/{name}", image, global_step=point.step,
                                             walltime=point.time, dataformats="HWC")  # fmt: skip

    def video(self, point: Point, name: str, gif: Path) -> None:
        """An animated GIF as an image summary (what SummaryWriter.add_video writes), without moviepy."""
        from PIL import Image
        from tensorboard.compat.proto.summary_pb2 import Summary

        with Image.open(gif) as opened:
            width, height = opened.size
        image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=gif.read_bytes())
        summary = Summary(value=[Summary.Value(tag=f"{point.role}/{name}", image=image)])
        self._writer(point.series).file_writer.add_summary(summary, point.step, point.time)

    def artifact(self, path: Path, step: int) -> None:
        import cv2

        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is not None:  # only images are TensorBoard's: the curves PNG
            self._writer("learner").add_image(path.stem, image[..., ::-1].copy(), global_step=step,
                                              dataformats="HWC")  # fmt: skip

    def flush(self) -> None:
        for writer in self.writers.values():
            writer.flush()

    def state(self) -> dict[str, Any]:
        return {}

    def close(self, complete: bool) -> None:
        for writer in self.writers.values():
            writer.close()
