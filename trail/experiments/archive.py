"""The experiment archive: a small JSON summary of every finished run, meant to be committed with the code.

``results/<spec name>/`` holds the matrix (``experiment.yaml``) and ``runs/<task>/<method>/seed<k>.json``: what a
report needs of a run (its evaluation curve, final and best success, the reliance ratio, the constraint's and the
reward's state, AES stops, sampled learner rows), never checkpoints or replay. A record is known by its run's
config digest: a rerun of the matrix skips the runs the archive holds at the same digest, and
``trail-experiment --report`` rebuilds the tables and figures from the archive alone, on any clone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

from trail.config import Config
from trail.experiments.analysis import ExpertProgress, Reliance, RunSummary, appearance_reliance, expert_progress
from trail.experiments.spec import RunSpec
from trail.launch.rundir import RunDir, RunDirError

FORMAT = 1
RUNS = "runs"
# Config keys that do not change what a run measures: its wall-clock safety (the budget is learner steps, and a
# run the safety stops is incomplete), where its demonstration datasets sit (replay.demo_* and env decide what
# they hold), and the Rerun recording and the trackers (what is drawn or copied, not what is learnt).
_UNMEASURED = {("launch", "max_wall_seconds"), ("launch", "start_seconds"), ("replay", "demos"),
               ("replay", "holdout_demos")}  # fmt: skip
_UNMEASURED_SECTIONS = {"rerun", "tracking"}
# Bumped when TRAIL's constraining sets change meaning under an unchanged config (2: issue 40's paired random-policy
# sets, early frames out of D's ordinary rows), so a TRAIL record made before is not taken for a run of now.
TRAIL_SETS_VERSION = 2
# Keys added after runs were archived, at the value that runs as before they existed: left out of the digest
# while they hold it, so an archived run's digest stays what it was; any other value is another measurement.
_ADDED_AT = {("discriminator", "feature_noise"): 0.0, ("discriminator", "additive"): False,
             ("replay", "branches"): 50, ("replay", "branch_length"): 10}  # fmt: skip


# Where a run's roles run (this machine's processes, or Ray workers of a cluster) and on how many threads do not
# change what it measures: these keys count at their local defaults, so a cell of trail-experiment --backend ray
# is the local run's record.
_WHERE_IT_RUNS = {("launch", "backend"): "local", ("launch", "ray_address"): None, ("launch", "ray_dashboard"): False,
                  ("launch", "actor_cpus"): 1.0, ("launch", "learner_cpus"): 1.0,
                  ("learner", "threads"): None}  # fmt: skip


def config_digest(config: Config) -> str:
    """SHA-256 (hex, 16 characters) of the resolved config less the keys that do not change the measurement."""
    data = config.model_dump(mode="json")
    for (section, key), local in _WHERE_IT_RUNS.items():
        data[section][key] = local

    def kept_key(section: str, key: str, value: object) -> bool:
        return (section, key) not in _UNMEASURED and not (
            (section, key) in _ADDED_AT and _ADDED_AT[section, key] == value
        )

    kept: dict[str, object] = {section: {key: value for key, value in values.items() if kept_key(section, key, value)}
                               for section, values in data.items() if section not in _UNMEASURED_SECTIONS}  # fmt: skip
    if data["learner"]["method"] == "trail":  # what TRAIL's constraining sets hold changed with the same config
        kept["constraining_sets"] = TRAIL_SETS_VERSION
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class RunRecord:
    """One archived run: what identifies it and its summary (with the reliance at its last checkpoint)."""

    task: str
    method: str
    seed: int
    config_digest: str
    summary: RunSummary
    reliance: Reliance | None
    progress: ExpertProgress | None  # how far the run's demonstrations get in their first frames
    end: dict[str, Any]  # run.json's end: reason, learner step, code
    wall_seconds: float
    commit: str | None  # the code that ran it, when it ran from a git checkout
    archived: str  # when, and on what machine
    holdout_reliance: Reliance | None = None  # the same on held-out demonstrations (records since issue 40)

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["summary"]["path"] = None  # where it ran is not part of the record
        data["summary"]["stop_step_counts"] = {str(k): v for k, v in self.summary.stop_step_counts.items()}
        return {"format": FORMAT, **data}


def record_from_json(data: dict[str, Any], path: Path) -> RunRecord:
    """A record read back; its summary's path is the record's file."""
    if data.get("format") != FORMAT:
        raise ValueError(f"{path}: archive format {data.get('format')!r}: expected {FORMAT}")
    summary = dict(data["summary"])
    summary |= {"path": path, "evaluations": tuple(summary["evaluations"]),
                "learner_curve": tuple(summary["learner_curve"]),
                "stop_step_counts": {int(k): int(v) for k, v in summary["stop_step_counts"].items()}}  # fmt: skip
    reliance, progress, holdout = data.get("reliance"), data.get("progress"), data.get("holdout_reliance")
    if progress is not None:
        progress = ExpertProgress(progress["episodes"], {int(k): v for k, v in progress["approach_at"].items()},
                                  progress["first_success_step"])  # fmt: skip
    return RunRecord(
        task=data["task"], method=data["method"], seed=int(data["seed"]), config_digest=data["config_digest"],
        summary=RunSummary(**summary), reliance=None if reliance is None else Reliance(**reliance),
        progress=progress, end=data["end"], wall_seconds=float(data["wall_seconds"]), commit=data.get("commit"),
        archived=data["archived"], holdout_reliance=None if holdout is None else Reliance(**holdout),
    )  # fmt: skip


class Archive:
    """The records of one matrix under `root`: `runs/<task>/<method>/seed<k>.json`."""

    def __init__(self, root: Path):
        self.root = root

    def path(self, run: RunSpec) -> Path:
        return self.root / RUNS / run.task / run.method.name / f"seed{run.seed}.json"

    def get(self, run: RunSpec, digest: str | None = None) -> RunRecord | None:
        """The record of `run`, if the archive holds one (at `digest`, when given)."""
        path = self.path(run)
        if not path.is_file():
            return None
        record = record_from_json(json.loads(path.read_text()), path)
        return record if digest is None or record.config_digest == digest else None

    def records(self, task: str, method: str) -> dict[int, RunRecord]:
        """Every seed's record of one arm, by seed (whatever seeds a spec that reads it runs)."""
        found = {}
        for path in sorted((self.root / RUNS / task / method).glob("seed*.json")):
            if path.stem[len("seed") :].isdigit():
                record = record_from_json(json.loads(path.read_text()), path)
                found[record.seed] = record
        return found

    def put(self, record: RunRecord, run: RunSpec) -> Path:
        """Write `record` as `run`'s (atomically: a staging file, then a rename)."""
        path = self.path(run)
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        staging.write_text(json.dumps(record.to_json(), indent=1) + "\n")
        os.replace(staging, path)
        return path


def record_run(run: RunSpec, summary: RunSummary) -> RunRecord:
    """Make `run`'s record from its directory: the summary given, the reliance at its last checkpoint (the one
    costly part: the demonstrations replayed in the agent's body), its demos' progress, its end and digest."""
    rundir = RunDir(run.path)
    config = rundir.read_config()
    state = rundir.read_state()
    try:
        progress = expert_progress(rundir.demo_paths().train)
    except (RunDirError, OSError, ValueError, KeyError):
        progress = None
    return RunRecord(
        task=run.task, method=run.method.name, seed=run.seed, config_digest=config_digest(config), summary=summary,
        reliance=appearance_reliance(run.path), progress=progress, end=dict(state.get("end") or {}),
        wall_seconds=float(state.get("wall_seconds", 0.0)), commit=_commit(),
        archived=f"{time.strftime('%Y-%m-%d %H:%M %Z')} on {platform.node() or 'this machine'} "
        f"({os.cpu_count()} CPU cores)",
        holdout_reliance=appearance_reliance(run.path, split="holdout"),
    )  # fmt: skip


def _commit() -> str | None:
    """The HEAD commit of the checkout trail runs from (`+dirty` with uncommitted changes), None outside one."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, text=True, capture_output=True, timeout=10)
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, text=True,
                                capture_output=True, timeout=10)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0 or not head.stdout.strip():
        return None
    return head.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
