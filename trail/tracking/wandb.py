"""The Weights & Biases tracker: one W&B run per TRAIL run, its id kept in tracking.json so a resume continues it.

Keys are ``<series>/<metrics.jsonl name>``, each series plotted against its own step (``define_metric``).
``offline`` writes under <run dir>/wandb, for ``wandb sync``; ``online`` needs an API key (WANDB_API_KEY or
``wandb login``): without one the tracker is refused at start rather than prompting.
"""

from __future__ import annotations

import netrc
import os
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from trail.tracking.points import Point, run_name

DIRECTORY = "wandb"


def has_api_key() -> bool:
    """Whether W&B has a key to log in with: WANDB_API_KEY, or a netrc entry for its host."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    host = urlparse(os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")).hostname or "api.wandb.ai"
    try:
        return netrc.netrc().authenticators(host) is not None
    except (OSError, netrc.NetrcParseError):
        return False


class WandbTracker:
    name = "wandb"

    def __init__(self, run_dir: Path, config: dict[str, Any], mode: str, project: str,
                 previous: dict[str, Any] | None) -> None:  # fmt: skip
        if mode == "online" and not has_api_key():
            raise RuntimeError("no W&B API key: expected WANDB_API_KEY or `wandb login` (or tracking.wandb=offline)")
        import wandb

        self.target, self._wandb = mode, wandb
        run_id = str(previous["id"]) if previous is not None and previous.get("id") else None  # None: W&B makes one
        # console off: W&B would otherwise capture the launcher's own stdout and stderr
        settings = wandb.Settings(console="off", silent=True, x_disable_stats=True, init_timeout=60)
        self.run = wandb.init(project=project, name=run_name(run_dir), id=run_id, resume="allow", mode=mode,
                              dir=str(run_dir), config=config, settings=settings, reinit="create_new")  # fmt: skip
        self.defined: set[str] = set()

    def _axis(self, point: Point) -> dict[str, int]:
        axis = f"{point.series}/{point.step_key}"
        if point.series not in self.defined:
            self.defined.add(point.series)
            self.run.define_metric(axis)
            self.run.define_metric(f"{point.series}/*", step_metric=axis)
        return {axis: point.step}

    def send(self, points: list[Point]) -> None:
        for point in points:
            values = {f"{point.series}/{key}": value for key, value in point.values.items()}
            self.run.log({**values, **self._axis(point)})

    def image(self, point: Point, name: str, image: np.ndarray) -> None:
        self.run.log({f"{point.series}/{name}": self._wandb.Image(image), **self._axis(point)})

    def video(self, point: Point, name: str, gif: Path) -> None:
        self.run.log({f"{point.series}/{name}": self._wandb.Video(str(gif), format="gif"), **self._axis(point)})

    def artifact(self, path: Path, step: int) -> None:
        self.run.log({path.stem: self._wandb.Image(str(path))})

    def flush(self) -> None:
        pass  # W&B's own service process writes and uploads what it is given

    def state(self) -> dict[str, Any]:
        return {"id": self.run.id}

    def close(self, complete: bool) -> None:
        self.run.finish(exit_code=0 if complete else 1)
