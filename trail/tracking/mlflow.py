"""The MLflow tracker: one MLflow run per TRAIL run, through MlflowClient (no global active run).

Metric keys are ``<series>/<metrics.jsonl name>`` (``actor-0/episodes``) at the series' own step and the row's
time. ``local`` is a SQLite store at <run dir>/mlflow/mlflow.db with its artifacts beside it; the run's id is kept
in tracking.json, so a resume logs into the same MLflow run. MLflow keeps every point it was sent: after a
rewind, the redone steps' new values sit beside the superseded ones at the same steps.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from trail.tracking.points import Point, flat_config, run_name

DIRECTORY = "mlflow"
_BATCH = {"metrics": 1000, "params": 100}  # MLflow's limits per log_batch request
_PARAM_CHARS = 6000


def store(run_dir: Path, target: str) -> tuple[str, str | None]:
    """The tracking URI and (for ``local``) the artifact location of `target`."""
    if target != "local":
        return target, None
    root = Path(run_dir) / DIRECTORY
    root.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{root / 'mlflow.db'}", (root / "artifacts").as_uri()


class MlflowTracker:
    name = "mlflow"

    def __init__(self, run_dir: Path, config: dict[str, Any], target: str, project: str,
                 previous: dict[str, Any] | None) -> None:  # fmt: skip
        # A server that is down answers at once, not after MLflow's default 7 retries with backoff (minutes).
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
        from mlflow.entities import Param
        from mlflow.tracking import MlflowClient

        uri, artifacts = store(run_dir, target)
        self.target, self.client = target, MlflowClient(tracking_uri=uri)
        if previous is not None and previous.get("run_id"):
            self.run_id = str(previous["run_id"])
            self.client.update_run(self.run_id, status="RUNNING")
            return
        experiment = self.client.get_experiment_by_name(project)
        experiment_id = (experiment.experiment_id if experiment is not None
                         else self.client.create_experiment(project, artifact_location=artifacts))  # fmt: skip
        tags = {"trail.run_dir": str(run_dir), "trail.task": str(config.get("env", {}).get("task"))}
        self.run_id = self.client.create_run(experiment_id, run_name=run_name(run_dir), tags=tags).info.run_id
        params = [Param(key, str(value)[:_PARAM_CHARS]) for key, value in flat_config(config).items()]
        for start in range(0, len(params), _BATCH["params"]):
            self.client.log_batch(self.run_id, params=params[start : start + _BATCH["params"]])
        config_file = Path(run_dir) / "config.yaml"
        if config_file.is_file():
            self.client.log_artifact(self.run_id, str(config_file))

    def send(self, points: list[Point]) -> None:
        from mlflow.entities import Metric

        metrics = [Metric(f"{point.series}/{key}", value, int(point.time * 1000), point.step)
                   for point in points for key, value in point.values.items()]  # fmt: skip
        for start in range(0, len(metrics), _BATCH["metrics"]):
            self.client.log_batch(self.run_id, metrics=metrics[start : start + _BATCH["metrics"]], synchronous=True)

    def image(self, point: Point, name: str, image: np.ndarray) -> None:
        self.client.log_image(self.run_id, image, key=f"{point.series}/{name}", step=point.step,
                              timestamp=int(point.time * 1000), synchronous=True)  # fmt: skip

    def video(self, point: Point, name: str, gif: Path) -> None:
        self.client.log_artifact(self.run_id, str(gif), artifact_path=f"{name}/{point.series}")

    def artifact(self, path: Path, step: int) -> None:
        self.client.log_artifact(self.run_id, str(path))

    def flush(self) -> None:
        pass  # every call above is synchronous

    def state(self) -> dict[str, Any]:
        return {"run_id": self.run_id}

    def close(self, complete: bool) -> None:
        self.client.set_terminated(self.run_id, status="FINISHED" if complete else "KILLED")
