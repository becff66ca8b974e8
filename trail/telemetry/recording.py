"""The run's Rerun recording: every metrics.jsonl row and media file, logged to DIR/recording.rrd.

Roles never call Rerun: they append rows to metrics.jsonl and save media (trail.telemetry.media). A `RunRecorder`
thread in the launcher follows the file and logs what appears, so the learner and actors pay only for
the rows they write anyway; the Rerun SDK batches and encodes on its own threads.
"""

from __future__ import annotations

import collections
import logging
import math
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from trail.errors import first_line
from trail.telemetry import media
from trail.telemetry.dashboard import blueprint, comparison_blueprint
from trail.telemetry.metrics import MetricsFollower, read_metrics

log = logging.getLogger(__name__)
SPAWN_PORT = 9876  # the native viewer's gRPC port, as rr.spawn's

APP_ID = "trail"
RECORDING_FILE = "recording.rrd"
TIMELINES = ("learner_step", "actor_steps", "wall", "run_time")
SCORES = "discriminator/scores"  # every mean D(s) series, so one view compares them

# Metric key -> entity path, per role. The discriminator scores are the dashboard's reason to exist.
LEARNER_SCALARS = {
    "critic_loss": "loss/critic",
    "policy_loss": "loss/policy",
    "discriminator_loss": "loss/discriminator",
    "gail_loss": "loss/gail",
    "bc_loss": "loss/bc",
    "gradient_penalty": "loss/gradient_penalty",
    "expert_score": f"{SCORES}/expert_batch",
    "agent_score": f"{SCORES}/agent_batch",
    "constraint_expert_score": f"{SCORES}/constraint_expert",
    "constraint_agent_score": f"{SCORES}/constraint_agent",
    "accuracy": "discriminator/accuracy/expert_vs_agent",
    "constraint_accuracy": "discriminator/accuracy/constraint",
    "constraint_active": "discriminator/constraint/active",
    "constraint_active_share": "discriminator/constraint/active_share",
    "constraint_logit_gap": "discriminator/constraint/logit_gap",
    "constraint_expert_logit": "discriminator/constraint/logit_expert_set",
    "constraint_agent_logit": "discriminator/constraint/logit_agent_set",
    "constraint_grad_norm": "discriminator/constraint/grad_norm",
    "constraint_auc": "discriminator/constraint/auc",
    "reward_mean": "reward/mean",
    "reward_max": "reward/max",
    "reward_step_max": "reward/step_max",
    "reward_clipped": "reward/clipped_share",
    "critic_target_clipped": "critic/target_clipped_share",
    "q_mean": "critic/q_mean",
    "updates_per_second": "throughput/learner_updates_per_s",
    "replay_size": "replay/size",
}
EVALUATOR_SCALARS = {
    "d_train_demos": f"{SCORES}/train_demos",
    "d_holdout_demos": f"{SCORES}/holdout_demos",
    "d_agent": f"{SCORES}/eval_agent",
    "d_late_demos": f"{SCORES}/late_demos",
    "d_late_demos_agent_body": f"{SCORES}/late_demos_agent_body",
    "reliance_ratio": "discriminator/reliance_ratio",
    "holdout_reliance_ratio": "discriminator/reliance_ratio/holdout",
    "late_demos_colour_effect": "discriminator/colour_effect/late_demos",
    "holdout_late_demos_colour_effect": "discriminator/colour_effect/late_holdout_demos",
    "constraint_colour_effect": "discriminator/colour_effect/constraining_frames",
    "eval_return": "eval/return",
    "eval_success": "eval/success",
}
ACTOR_SCALARS = {  # aggregates over the actors' latest rows
    "env_steps_per_s": "throughput/env_steps_per_s",
    "version_lag": "throughput/param_version_lag",
    "episodes": "actors/episodes",
    "early_stops": "actors/early_stops",
}
RATE_WINDOW_SECONDS = 30.0
# Expert-side D(s) series in greens, agent-side in reds/oranges, so "expert vs agent" reads at a glance.
SCORE_COLOURS = {
    "expert_batch": (0, 160, 60), "train_demos": (90, 200, 90), "holdout_demos": (0, 110, 200),
    "constraint_expert": (150, 220, 40), "agent_batch": (220, 40, 40), "eval_agent": (240, 130, 0),
    "constraint_agent": (200, 60, 160), "late_demos": (40, 140, 40), "late_demos_agent_body": (160, 100, 40),
}  # fmt: skip
FLUSH_SECONDS = 5.0  # a live viewer sees rows up to this late


class Recording:
    """Logs metrics rows (and the media they name) of one run to a Rerun recording stream.

    `path` maps an entity path to where it is logged: the identity for a run's own recording, a run-name
    suffix when several runs share one comparison recording.
    """

    def __init__(self, stream: rr.RecordingStream, run_dir: str | Path, path: Callable[[str], str] = str,
                 media: bool = True, max_rows_per_second: float | None = None) -> None:  # fmt: skip
        self.stream, self.run_dir, self.path, self.media = stream, Path(run_dir), path, media
        # Rate limit per process (row time, not arrival time): a fast GPU learner logs hundreds of rows a
        # second, which the plots do not need. Evaluator rows and rows with media are always kept.
        self.min_interval = 0.0 if not max_rows_per_second else 1.0 / max_rows_per_second
        self.kept: dict[tuple[Any, Any], float] = {}
        self.dropped = 0
        self.actors: dict[int, dict[str, Any]] = {}
        self.totals: collections.deque[tuple[float, int]] = collections.deque()
        self.learner_step = self.actor_steps = 0
        self.origin: float | None = None
        self.said_no_holdout = False
        for name, colour in SCORE_COLOURS.items():
            style = rr.SeriesLines(colors=[colour], names=[name.replace("_", " ")])
            self.stream.log(self.path(f"{SCORES}/{name}"), style, static=True)

    def log_rows(self, rows: Iterable[dict[str, Any]]) -> None:
        for row in rows:
            try:
                self.log_row(row)
            except (OSError, ValueError, KeyError, TypeError) as error:  # one bad row must not end the recording
                log.warning("recording skipped a %s row: %s", row.get("role"), error)

    def log_row(self, row: dict[str, Any]) -> None:
        role, when = row.get("role"), float(row["time"])
        if role != "evaluator" and not row.get("media") and self.min_interval > 0:
            source = (role, row.get("actor_id"))
            if when - self.kept.get(source, -math.inf) < self.min_interval:
                self.dropped += 1
                return
            self.kept[source] = when
        self.origin = when if self.origin is None else self.origin
        if role == "actor":
            scalars = self._actor_scalars(row, when)
            table = ACTOR_SCALARS
        else:
            scalars, table = row, LEARNER_SCALARS if role == "learner" else EVALUATOR_SCALARS
            if role == "learner":
                self.actor_steps = int(row.get("actor_steps", self.actor_steps))
        if role != "actor" and row.get("learner_step") is not None:
            self.learner_step = int(row["learner_step"])
        self._set_time(when)
        for key, entity in table.items():
            value = scalars.get(key)
            if isinstance(value, int | float) and not isinstance(value, bool):
                self.stream.log(self.path(entity), rr.Scalars(float(value)))
        no_holdout = row.get("d_train_demos") is not None and row.get("d_holdout_demos") is None
        if role == "evaluator" and no_holdout and not self.said_no_holdout:  # a user's dataset may have none
            self.said_no_holdout = True
            self.stream.log(self.path(f"{SCORES}/holdout_demos"), rr.TextLog("no holdout"))
        if self.media and row.get("media"):
            self._log_media(row["media"])

    def _set_time(self, when: float) -> None:
        assert self.origin is not None
        self.stream.set_time("learner_step", sequence=self.learner_step)
        self.stream.set_time("actor_steps", sequence=self.actor_steps)
        self.stream.set_time("wall", timestamp=when)
        self.stream.set_time("run_time", duration=max(0.0, when - self.origin))

    def _actor_scalars(self, row: dict[str, Any], when: float) -> dict[str, float]:
        self.actors[int(row["actor_id"])] = row
        total = sum(int(r.get("actor_steps", 0)) for r in self.actors.values())
        self.actor_steps = max(self.actor_steps, total)
        self.totals.append((when, total))
        while len(self.totals) > 2 and when - self.totals[0][0] > RATE_WINDOW_SECONDS:
            self.totals.popleft()
        first_time, first_total = self.totals[0]
        scalars: dict[str, float] = {
            "version_lag": max(float(r.get("version_lag", 0)) for r in self.actors.values()),
            "episodes": float(sum(r.get("episodes", 0) for r in self.actors.values())),
            "early_stops": float(sum(r.get("early_stops", 0) for r in self.actors.values())),
        }
        if when > first_time:
            scalars["env_steps_per_s"] = (total - first_total) / (when - first_time)
        return scalars

    def _log_media(self, relative: str) -> None:
        arrays = media.load_media(self.run_dir, relative)
        for entity, image in media_images(arrays, relative).items():
            self.stream.log(self.path(entity), _image(image))
        if str(arrays.get("kind", "")) == media.EVAL_EPISODE:
            scores = arrays.get("scores")
            if scores is not None and len(scores):
                self.stream.log(self.path("eval/episode/d_score"), rr.BarChart(scores.astype(np.float32)))
            self.stream.log(self.path("eval/episode/reward"), rr.BarChart(arrays["rewards"].astype(np.float32)))


MONTAGE_SIDE = 128  # tiles are upscaled to this side so captions stay legible
JPEG_QUALITY = 90  # montages are stored as JPEG: a tenth of the raw RGB


def _image(image: np.ndarray) -> Any:
    return rr.Image(image).compress(jpeg_quality=JPEG_QUALITY)


def montage(rows: list[np.ndarray], captions: list[str]) -> np.ndarray:
    """Tiles rows of uint8 [n, H, W, 3] images into one image, the captions written on the first row."""
    import cv2

    lines = []
    for r, images in enumerate(rows):
        tiles = [cv2.resize(image, (MONTAGE_SIDE, MONTAGE_SIDE), interpolation=cv2.INTER_NEAREST) for image in images]
        if r == 0:
            for tile, caption in zip(tiles, captions, strict=False):
                cv2.putText(tile, caption, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
        lines.append(np.concatenate(tiles, axis=1) if tiles else np.zeros((MONTAGE_SIDE, 1, 3), np.uint8))
    return np.ascontiguousarray(np.concatenate(lines, axis=0))


def media_images(arrays: dict[str, np.ndarray], relative: str) -> dict[str, np.ndarray]:
    """The images of a media file's arrays (`media.load_media`), by entity path: an evaluation episode's frames
    captioned with D(s) over their saliency, or each constraining set's frames with their scores."""
    kind = str(arrays.get("kind", ""))
    if kind == media.EVAL_EPISODE:
        frames, scores, index = arrays["frames"], arrays.get("scores"), arrays["frame_index"]
        captions = [f"t={t}" + (f" D={scores[t]:.2f}" if scores is not None and len(scores) else "") for t in index]
        rows = [frames]
        if "saliency" in arrays:
            rows.append(saliency_overlay(frames, arrays["saliency"]))
        return {"eval/episode/frames": montage(rows, captions)}
    if kind == media.CONSTRAINT_SETS:
        sides = {side: (arrays[f"{side}_frames"], arrays[f"{side}_scores"]) for side in ("expert", "agent")}
        return {f"constraint/{side}": montage([frames], [f"D={s:.2f}" for s in scores])
                for side, (frames, scores) in sides.items()}  # fmt: skip
    raise ValueError(f"media {relative}: unknown kind {kind!r}, expected one of {media.KINDS}")


def saliency_overlay(frames: np.ndarray, saliency: np.ndarray) -> np.ndarray:
    """Frames dimmed, with |dD/dpixel| (normalised per frame) in red-yellow on top: what D looks at."""
    import cv2

    out = []
    for frame, heat in zip(frames, saliency, strict=True):
        heat = cv2.resize(heat.astype(np.float32), frame.shape[1::-1], interpolation=cv2.INTER_LINEAR)
        heat = heat / max(float(heat.max()), 1e-12)
        colour = np.stack([heat, heat**2, np.zeros_like(heat)], -1) * 255.0
        out.append((0.4 * frame + 0.6 * colour).clip(0, 255).astype(np.uint8))
    return np.stack(out)


def recording_stream(recording_id: str | None = None) -> rr.RecordingStream:
    """A fresh (non-global) recording stream of the trail application, batching FLUSH_SECONDS of logging per
    chunk: rows arrive a few at a time, and Rerun's default 0.2 s tick made the file 6x larger (chunk headers)."""
    config = rr.ChunkBatcherConfig(flush_tick=FLUSH_SECONDS)
    return rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=config)


def grpc_url(address: str) -> str:
    """The gRPC url of the Rerun viewer at HOST:PORT."""
    return f"rerun+http://{address}/proxy"


def parse_stream(spec: str) -> str | None:
    """`off` -> None, `spawn` -> `spawn`, `connect=ADDR` -> the gRPC url; ValueError naming the bad value."""
    if spec == "off":
        return None
    if spec == "spawn":
        return spec
    if spec.startswith("connect=") and len(spec) > len("connect="):
        address = spec.removeprefix("connect=")
        return address if "://" in address else grpc_url(address)
    raise ValueError(f"rerun stream {spec!r}: expected off, spawn or connect=HOST:PORT")


class RunRecorder:
    """Follows a run's metrics.jsonl in a thread, logging it to DIR/recording.rrd and an optional live viewer.

    It starts from the first row, so a resumed run's recording is rebuilt whole from its history.
    """

    def __init__(self, run_dir: str | Path, stream: str = "off", poll_seconds: float = 0.5,
                 max_rows_per_second: float | None = None) -> None:  # fmt: skip
        self.run_dir = Path(run_dir)
        target = parse_stream(stream)
        self.stream = recording_stream(str(uuid.uuid5(uuid.NAMESPACE_URL, str(self.run_dir.resolve()))))
        sinks: list[Any] = [rr.FileSink(str(self.run_dir / RECORDING_FILE))]
        if target == "spawn":
            sinks.append(rr.GrpcSink(spawn_viewer()))
        elif target is not None:
            sinks.append(rr.GrpcSink(target))
        self.stream.set_sinks(*sinks, default_blueprint=blueprint())
        self.recording = Recording(self.stream, self.run_dir, max_rows_per_second=max_rows_per_second)
        self.follower = MetricsFollower(self.run_dir / "metrics.jsonl")
        self.poll_seconds = poll_seconds
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="run-recorder", daemon=True)

    def start(self) -> RunRecorder:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.poll_seconds):
            self.recording.log_rows(self.follower.new_rows())

    def close(self) -> None:
        """Log what is left, flush, and close the file (again: nothing)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.recording.log_rows(self.follower.new_rows())
        self.stream.flush()
        self.stream.disconnect()


def write_comparison(runs: dict[str, Path], path: str | Path) -> None:
    """One recording of several runs' scalars (entities `<entity>/<run name>`) with the comparison blueprint."""
    stream = recording_stream()
    stream.set_sinks(rr.FileSink(str(path)), default_blueprint=comparison_blueprint())
    for name, run_dir in runs.items():
        recording = Recording(stream, run_dir, path=lambda entity, name=name: f"{entity}/{name}", media=False)
        recording.log_rows(read_metrics(run_dir / "metrics.jsonl"))
    stream.flush()
    stream.disconnect()


class RecordingError(ValueError):
    """A file handed to the dashboard that is not a Rerun recording; the message is one line."""


def check_recording(path: str | Path) -> None:
    """RecordingError unless `path` is an .rrd holding a recording. A truncated one (a run still writing, or
    killed) passes: the viewer shows it up to its last whole message."""
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": a recording still being written has none yet
            stores = RrdReader(str(path)).recordings()
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as error:  # Rust errors come as RuntimeError, and a Rust panic as a BaseException
        raise RecordingError(f"{path} is not a Rerun recording ({first_line(error)})") from None
    if not stores:
        raise RecordingError(f"{path} holds no recording: expected the recording.rrd a run writes")


def entity_paths(recording: str | Path) -> set[str]:
    """The data entity paths of an .rrd file (blueprint entities left out), from `rerun rrd print`."""
    command = [rerun_executable(), "rrd", "print", str(recording)]
    output = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    paths = {match.group(1) for match in re.finditer(r" - (/[^ ]*) - data columns", output)}
    blueprint_roots = ("/view/", "/container/", "/viewport", "/time_panel", "/blueprint_panel", "/selection_panel",
                       "/top_panel", "/__properties")  # fmt: skip
    return {path for path in paths if not path.startswith(blueprint_roots)}


def local_viewer_command(*arguments: str, port: int) -> list[str]:
    """The `rerun` command with its gRPC server on 127.0.0.1:`port` only: the CLI's default, like `rr.spawn`'s,
    listens on every interface, so anyone on the network could read the run."""
    return [rerun_executable(), *arguments, "--port", str(port), "--bind", "127.0.0.1"]


def spawn_command(port: int = SPAWN_PORT) -> list[str]:
    """The native viewer `--rerun spawn` starts, on localhost."""
    return [*local_viewer_command(port=port), "--memory-limit", "75%"]


def spawn_viewer(port: int = SPAWN_PORT, timeout: float = 10.0) -> str:
    """Start the native viewer of `spawn_command`, unless one already listens on the port, and return its gRPC
    url once it accepts connections (or, if it exits or never listens, after saying so in the log)."""
    if not _accepts(port):
        process = subprocess.Popen(spawn_command(port), start_new_session=True, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)  # fmt: skip
        deadline = time.monotonic() + timeout
        while not _accepts(port):
            if process.poll() is not None or time.monotonic() > deadline:
                log.warning("the Rerun viewer did not listen on 127.0.0.1:%d (exit code %s); recording to the file "
                            "only", port, process.poll())  # fmt: skip
                break
            time.sleep(0.05)
    return grpc_url(f"127.0.0.1:{port}")


def _accepts(port: int) -> bool:
    with socket.socket() as probe:
        probe.settimeout(0.5)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def rerun_executable() -> str:
    """The `rerun` CLI of the installed rerun-sdk (beside this Python, else on PATH)."""
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("no rerun command: expected the one rerun-sdk installs (pip install rerun-sdk)")
    return found
