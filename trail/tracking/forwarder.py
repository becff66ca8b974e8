"""Send a run's metrics.jsonl to the trackers its config chooses, live from the launcher or afterwards.

One writer per run, whatever the backend: roles only append rows to metrics.jsonl, which stays the record, and
a `TrackingForwarder` process beside the launcher follows it, so actors on other nodes need no tracker client and a
tracker that is down costs no data. ``<run dir>/tracking.json`` keeps, per tracker, what it writes to, its run's
id and the time of the last row it was sent of each series; a resume, or ``trail-track``, continues the same
tracker run from there. A resume that rewound rows a tracker had been sent makes TensorBoard purge them.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing
import threading
from collections.abc import Callable, Iterable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from trail.errors import first_line
from trail.sections import TrackingConfig
from trail.telemetry.metrics import MetricsFollower
from trail.tracking.points import Point, point_of

log = logging.getLogger(__name__)
STATE_FILE = "tracking.json"
CURVES_FILE = "curves.png"  # under <run dir>/tracking/: the run's evaluation success, drawn as trail-plot does
VIDEOS_DIR = "videos"  # under <run dir>/tracking/: <series>-<step>.gif, each recorded evaluation episode whole
VIDEO_SIDE = 128  # a video's frames are upscaled to this short side, for its captions (D(s), step, reward)
POLL_SECONDS = 2.0
TRACKERS = ("tensorboard", "mlflow", "wandb")  # each also the name of its pip extra


class Tracker(Protocol):
    name: str
    target: str  # where it writes: a directory, a tracking URI, a W&B mode

    def send(self, points: list[Point]) -> None: ...
    def image(self, point: Point, name: str, image: np.ndarray) -> None: ...
    def video(self, point: Point, name: str, gif: Path) -> None: ...
    def artifact(self, path: Path, step: int) -> None: ...
    def flush(self) -> None: ...
    def state(self) -> dict[str, Any]: ...
    def close(self, complete: bool) -> None: ...


def chosen(tracking: TrackingConfig) -> dict[str, str]:
    """The trackers a run's ``tracking`` section chooses, each with its target."""
    targets = {"tensorboard": "tensorboard" if tracking.tensorboard else None, "mlflow": tracking.mlflow,
               "wandb": tracking.wandb}  # fmt: skip
    return {name: target for name, target in targets.items() if target}


def open_tracker(name: str, target: str, run_dir: Path, config: dict[str, Any], project: str,
                 previous: dict[str, Any] | None, purge: dict[str, int]) -> Tracker:  # fmt: skip
    """A tracker of `name` continuing `previous` (its tracking.json entry) or starting a run of its own."""
    if name == "tensorboard":
        from trail.tracking.tensorboard import TensorBoardTracker

        return TensorBoardTracker(run_dir, config, previous, purge)
    if name == "mlflow":
        from trail.tracking.mlflow import MlflowTracker

        return MlflowTracker(run_dir, config, target, project, previous)
    if name == "wandb":
        from trail.tracking.wandb import WandbTracker

        return WandbTracker(run_dir, config, target, project, previous)
    raise ValueError(f"tracker {name!r}: expected one of {', '.join(TRACKERS)}")


def read_state(run_dir: Path) -> dict[str, Any]:
    """tracking.json's trackers (empty for a run that has none, or a file that cannot be read)."""
    try:
        state = json.loads((Path(run_dir) / STATE_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return state if isinstance(state, dict) else {}


def _unavailable(name: str, error: BaseException) -> str:
    if isinstance(error, ImportError):
        cause = f"its package is not installed (pip install -c requirements/constraints.txt -e '.[{name}]')"
    else:
        cause = f"it cannot be reached or opened ({first_line(error)})"
    return f"tracking: {name} is off for this run: {cause}; metrics.jsonl keeps every row for trail-track"


class Sender:
    """Sends the rows of one run to its trackers, each from the last row it was sent of each series."""

    def __init__(self, run_dir: str | Path, config: dict[str, Any], targets: dict[str, str], project: str,
                 say: Callable[[str], None], rows: list[dict[str, Any]]) -> None:  # fmt: skip
        """`rows`: the run's rows as they are now (its metrics.jsonl, read once by the caller, who sends them
        next), against which what each tracker was sent before is checked."""
        from trail.launch.rundir import RunDir

        self.run = RunDir(Path(run_dir))
        self.say, self.state = say, read_state(self.run.path)
        self.trackers: dict[str, Tracker] = {}
        self.sent: dict[str, dict[str, float]] = {}
        self.last_step = 0
        points = [point for point in map(point_of, rows) if point is not None]
        for name, target in targets.items():
            previous = self.state.get(name)
            if not isinstance(previous, dict) or previous.get("target") != target:
                previous = None  # another target is another tracker run, sent every row
            sent = {k: float(v) for k, v in (previous or {}).get("sent", {}).items() if isinstance(v, int | float)}
            purge = rewound(points, sent)
            try:
                self.trackers[name] = open_tracker(name, target, self.run.path, config, project, previous, purge)
            except Exception as error:  # a tracker's failures are its own: the run goes on without it
                self.say(_unavailable(name, error))
                continue
            self.sent[name] = sent
        self._save()

    def send(self, rows: Iterable[dict[str, Any]]) -> int:
        """Send each tracker the rows it has not been sent; returns the most any tracker took."""
        points = [point for point in map(point_of, rows) if point is not None]
        if not points:
            return 0
        most, decoded = 0, {}  # each media file read once, whatever the trackers
        self.last_step = max([self.last_step, *(p.step for p in points if p.step_key == "learner_step")])
        for name, tracker in list(self.trackers.items()):
            sent = self.sent[name]
            new = [point for point in points if point.time > sent.get(point.series, -math.inf)]
            try:
                tracker.send(new)
                for point in new:
                    if point.media is not None:
                        self._media(tracker, point, decoded)
                tracker.flush()
            except Exception as error:
                self._drop(name, error)
                continue
            for point in new:
                sent[point.series] = max(sent.get(point.series, -math.inf), point.time)
            most = max(most, len(new))
        self._save()
        return most

    def _media(self, tracker: Tracker, point: Point, decoded: dict[str, Any]) -> None:
        """Send a media row's images (and video) to `tracker`; `decoded` keeps each file's arrays and images for
        the next tracker of the same `send` (None: the file could not be read)."""
        from trail.telemetry.media import load_media
        from trail.telemetry.recording import media_images

        relative = str(point.media)
        if relative not in decoded:
            try:
                arrays = load_media(self.run.path, relative)
                decoded[relative] = (arrays, media_images(arrays, relative))
            except (OSError, ValueError, KeyError) as error:  # a media file gone or damaged: the scalars still go
                log.warning("tracking skipped media %s: %s", point.media, error)
                decoded[relative] = None
        if decoded[relative] is None:
            return
        arrays, images = decoded[relative]
        for entity, image in images.items():
            tracker.image(point, entity.replace("/", "_"), image)
        if "video" in arrays:
            tracker.video(point, "eval_episode_video", self._video(point, arrays))

    def _video(self, point: Point, arrays: dict[str, np.ndarray]) -> Path:
        """The episode's GIF, written once for every tracker (and again only if it is gone)."""
        from trail.telemetry.video import captioned, write_gif

        gif = self.run.path / "tracking" / VIDEOS_DIR / f"{point.series}-{point.step:09d}.gif"
        if not gif.is_file():
            frames = captioned(arrays["video"], arrays["scores"], arrays["rewards"], VIDEO_SIDE)
            write_gif(gif, list(frames), float(arrays["fps"]))
        return gif

    def _drop(self, name: str, error: BaseException) -> None:
        rest = f"trail-track {self.run.path} --to {name} sends the rest"
        self.say(f"tracking: {name} failed ({first_line(error)}): it is sent no more rows "
                 f"in this run; metrics.jsonl keeps them ({rest})")  # fmt: skip
        self.trackers.pop(name)

    def finish(self, complete: bool) -> None:
        """The run's curves as an artifact, then each tracker closed (finished, or killed when incomplete)."""
        curves = self._curves()
        for name, tracker in list(self.trackers.items()):
            try:
                if curves is not None:
                    tracker.artifact(curves, self.last_step)
                tracker.close(complete)
            except Exception as error:
                self._drop(name, error)
        self.trackers.clear()
        self._save()

    def _curves(self) -> Path | None:
        from trail.launch.rundir import RunDirError
        from trail.telemetry.plotting import PlotError, load_curve, plot_curves

        try:
            curve = load_curve(self.run.path, "eval_success")
            out = self.run.path / "tracking" / CURVES_FILE
            out.parent.mkdir(exist_ok=True)
            plot_curves([curve], out, metric="eval_success")
        except (PlotError, RunDirError, OSError, ValueError) as error:  # no evaluation yet: no curves
            log.info("tracking: no curves PNG: %s", error)
            return None
        return out

    def _save(self) -> None:
        from trail.launch.rundir import write_atomic

        for name, tracker in self.trackers.items():
            self.state[name] = {"target": tracker.target, **tracker.state(), "sent": self.sent[name]}
        write_atomic(self.run.path / STATE_FILE, json.dumps(self.state, indent=1, sort_keys=True) + "\n")


def rewound(points: list[Point], sent: dict[str, float]) -> dict[str, int]:
    """Per series whose last row sent is no longer in the file (a resume moved it to metrics.superseded.jsonl):
    the first step after those of its rows still there that were sent, from which the points sent are stale.

    Rows a resumed run writes come after every row sent before it (their times are later), so the rows of a series
    at or before its time in `sent` are exactly those that were sent and kept."""
    kept: dict[str, list[Point]] = {series: [] for series in sent}
    for point in points:
        if point.series in sent and point.time <= sent[point.series]:
            kept[point.series].append(point)
    return {series: max((p.step for p in old), default=-1) + 1 for series, old in kept.items()
            if not any(p.time == sent[series] for p in old)}  # fmt: skip


def forward(run_dir: Path, config: Any, poll_seconds: float, control: Connection, messages: Connection) -> None:
    """The tracking process: send metrics.jsonl's rows as they come until the launcher sends whether the run is
    complete (or is gone), then the rest, and close the trackers."""
    from trail.launch.lifeline import become_role

    become_role()  # Ctrl-C is the launcher's; a killed launcher ends this process too
    follower, say = MetricsFollower(run_dir / "metrics.jsonl"), messages.send
    try:
        rows = follower.new_rows()  # the file so far: read once, for the resume check and to send
        sender = Sender(run_dir, config.model_dump(mode="json"), chosen(config.tracking), config.tracking.project,
                        say, rows)  # fmt: skip
        while True:
            sender.send(rows)
            if control.poll(poll_seconds):
                break
            rows = follower.new_rows()
        sender.send(follower.new_rows())
        sender.finish(_said_complete(control))
    except Exception as error:  # never the run's end: metrics.jsonl has every row for trail-track
        say(f"tracking stopped: {first_line(error)}")


def _said_complete(control: Connection) -> bool:
    """Whether the launcher said its run is complete (not if it closed its end without a word)."""
    try:
        return bool(control.recv())
    except EOFError:
        return False


class TrackingForwarder:
    """Follows a run's metrics.jsonl in a process of its own and sends each new row to the run's trackers.

    A process, not a thread: the trackers' packages (W&B, MLflow with SQLAlchemy and Alembic, TensorBoard) import
    and run their own threads there, never beside the launcher's, and a tracker that crashes takes only itself."""

    def __init__(self, run_dir: str | Path, config: Any, say: Callable[[str], None],
                 poll_seconds: float = POLL_SECONDS) -> None:  # fmt: skip
        self.say, self.run_dir = say, Path(run_dir)
        context = multiprocessing.get_context("spawn")
        child_control, self._control = context.Pipe(duplex=False)
        self._messages, child_messages = context.Pipe(duplex=False)
        args = (self.run_dir, config, poll_seconds, child_control, child_messages)
        self.process = context.Process(target=forward, args=args, name="tracking", daemon=True)
        self._child_ends = (child_control, child_messages)
        self._relay = threading.Thread(target=self._relay_messages, name="tracking-messages", daemon=True)
        self._closed = False

    def start(self) -> TrackingForwarder:
        self.process.start()
        for end in self._child_ends:  # the child's now: its messages end when it exits
            end.close()
        self._relay.start()
        return self

    def _relay_messages(self) -> None:
        while True:
            try:
                message = self._messages.recv()
            except (EOFError, OSError):
                return
            self.say(message)

    def close(self, complete: bool = False) -> None:
        """Send what is left and close the trackers (again: nothing)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError):  # the process is gone already: its exit code says how
            self._control.send(complete)
        self.process.join()
        self._relay.join()
        self._control.close()
        self._messages.close()
        if self.process.exitcode != 0:
            rest = f"trail-track {self.run_dir} --to <tracker> sends the rest"
            self.say(f"tracking stopped: its process exited with code {self.process.exitcode}; metrics.jsonl keeps "
                     f"every row ({rest})")  # fmt: skip
