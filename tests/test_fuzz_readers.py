"""Property-based fuzzing of every file TRAIL reads: each reader returns, or raises its module's one error type
with a one-line message, whatever the bytes.

Inputs per reader: random bytes; a valid file truncated at every length class; bit flips of a valid file; and
valid containers with wrong content (a torch zip of plain data or of a non-tensor pickle, an .npz with an array
missing or of the wrong dtype or shape, an HDF5 file with a dataset removed or retyped, JSON and YAML of the
wrong shape). The fast profile (FAST examples per reader, derandomized, so CI is repeatable) runs in the default
suite; the slow one (SLOW examples, random) runs with ``-m slow``. Every failure either profile has found is kept
in REGRESSIONS, and runs as its own case. (processes.json is written for people and for benchmarks/soak.py:
nothing in trail reads it back, so it has no reader here.)
"""

from __future__ import annotations

import dataclasses
import io
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import yaml
from hypothesis import strategies as st

from tests.fuzzing import (
    hdf5_content,
    inputs,
    json_content,
    jsonl_content,
    no_content,
    npz_bytes,
    npz_content,
    run_property,
    torch_content,
    yaml_content,
)
from tests.replay.tables import make_replay
from trail.config import ConfigError, load_config, validate_config
from trail.demos.episodes import DemoError
from trail.demos.loading import load_episodes
from trail.demos.record import record_episode
from trail.demos.store import write_dataset
from trail.envs import env_from_config
from trail.experiments.analysis import EVALUATION_KEYS, demo_score_curve, summarize_run
from trail.experiments.spec import SpecError, build_spec, config_dirs, read_spec_file
from trail.launch.rundir import RunDir, RunDirError
from trail.learner.checkpoint import (
    LEARNER_FILE,
    MANIFEST_FILE,
    CheckpointError,
    checkpoint_time,
    load_learner_state,
    save_checkpoint,
    verify_checkpoint,
)
from trail.learner.learner import Learner
from trail.replay import ReplayCheckpointError, load_replay, save_replay
from trail.telemetry.metrics import MetricsWriter, read_metrics
from trail.telemetry.plotting import PlotError, load_curve
from trail.telemetry.recording import RecordingError, check_recording, recording_stream
from trail.teleop.session import Staging

ROOT = Path(__file__).resolve().parents[1]
FAST, SLOW = 200, 5000
TASK, VARIANT = "jaco/reach", {"observation": "features", "episode_length": 6}
CONFIG = {
    "env": {"task": TASK, "observation": "features", "episode_length": 6},
    "learner": {"method": "d4pgfd", "device": "cpu", "policy_hidden_sizes": [8], "critic_hidden_sizes": [8]},
}

# ---- what a reader is ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Reader:
    """One file TRAIL reads: where it lies in a sample directory, how TRAIL reads it, the one error it may raise,
    and valid containers of it with the wrong content."""

    name: str
    file: str  # relative to the sample directory
    read: Callable[[Path], object]  # given the sample directory
    error: type[Exception]
    content: Callable[[bytes], st.SearchStrategy[bytes]]  # from the valid file's bytes


def _verify(directory: Path) -> None:
    """verify_checkpoint says why a checkpoint cannot be resumed from (it never raises): raised here as its error."""
    checkpoint = directory / "checkpoints" / "step-000000010"
    checkpoint_time(checkpoint)
    problem = verify_checkpoint(checkpoint)
    if problem is not None:
        raise CheckpointError(problem)


def _metrics(directory: Path) -> None:
    """read_metrics never raises, and what it returns is what its readers can use: an experiment report's
    summary never raises, and the curves raise only PlotError."""
    rows = read_metrics(directory / "metrics.jsonl")
    for row in rows:
        assert isinstance(row, dict) and all(isinstance(v, int | float | str | list | None) for v in row.values())
    summary = summarize_run(directory)
    for key in EVALUATION_KEYS:
        summary.curve(key)
    demo_score_curve(summary)
    load_curve(directory)


def _spec(directory: Path) -> None:
    build_spec(read_spec_file(directory / "spec.yaml"), config_dirs([directory]))


# ---- the sample run every reader reads -------------------------------------------------------------------------


def _write_recording(path: Path) -> None:
    stream = recording_stream()
    stream.set_sinks(rr.FileSink(str(path)))
    for step in range(3):
        stream.set_time("learner_step", sequence=step)
        stream.log("learner/loss", rr.Scalars(float(step)))
    stream.flush()
    stream.disconnect()


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, object]]:
    """A directory holding one valid copy of every file (as TRAIL writes them), and the replay to restore into."""
    root = tmp_path_factory.mktemp("sample")
    config = validate_config(CONFIG)
    run = RunDir(root)
    run.write_config(config)
    env = env_from_config(config.env)
    learner = Learner(config, env.observation_space, env.action_space)
    env.close()
    learner.steps = 10
    save_checkpoint(run.checkpoints, {"learner": learner.state_dict()})
    episode = record_episode(TASK, 0, VARIANT)
    train = write_dataset("trail/fuzz/expert-v0", [episode], root / "datasets", task=TASK, variant=VARIANT)
    shutil.copytree(train, root / "dataset")
    end = {"reason": "done", "complete": True, "learner_step": 10}
    run.write_state({"demos": {"train": str(root / "dataset"), "holdout": None}, "wall_seconds": 12.0,
                     "starts": {"learner": 1}, "end": end})  # fmt: skip
    with MetricsWriter(run.metrics_file) as writer:
        for step in (0, 10):
            writer.write({"time": 1.7e9 + step, "role": "learner", "learner_step": step, "actor_steps": 4 * step})
            writer.write({"time": 1.7e9 + step, "role": "evaluator", "learner_step": step, "eval_return": 1.5,
                          "eval_success": 0.5, "stop_steps": [3, 4]})  # fmt: skip
    shutil.copy(ROOT / "configs" / "experiments" / "diagnostic_calibration.yaml", root / "spec.yaml")
    Staging(root, "trail/fuzz/teleop-v0").save("train", 0, episode)
    _write_recording(root / "recording.rrd")
    replay = make_replay(demos=((6, 7), (8, 8)), demo_fraction=0.25, constraint_batch_size=4, constraint_frames=3)
    replay.sample(8)
    save_replay(replay, root / "replay.npz")
    yield root, replay
    replay.close()


def _data_file(name: str) -> str:
    return f"dataset/data/{name}"


READERS = [
    Reader("learner.pt", f"checkpoints/step-000000010/{LEARNER_FILE}", lambda d: load_learner_state(d / "checkpoints"),
           CheckpointError, torch_content),
    Reader("manifest.json", f"checkpoints/step-000000010/{MANIFEST_FILE}", _verify, CheckpointError, json_content),
    Reader("replay.npz", "replay.npz", None, ReplayCheckpointError, npz_content),  # read: needs the replay
    Reader("run.json", "run.json", lambda d: RunDir(d).demo_paths(), RunDirError, json_content),
    Reader("config.yaml", "config.yaml", lambda d: load_config(d / "config.yaml"), ConfigError, yaml_content),
    Reader("experiment spec", "spec.yaml", _spec, SpecError, yaml_content),
    Reader("metrics.jsonl", "metrics.jsonl", _metrics, PlotError, jsonl_content),
    Reader("Minari HDF5", _data_file("main_data.hdf5"), lambda d: load_episodes(d / "dataset"), DemoError,
           hdf5_content),
    Reader("Minari metadata", _data_file("metadata.json"), lambda d: load_episodes(d / "dataset"),
           DemoError, json_content),
    Reader("teleop staging", ".trail-teleop/trail--fuzz--teleop-v0/train/episode-00000.npz",
           lambda d: Staging(d, "trail/fuzz/teleop-v0").load("train"), DemoError, npz_content),
    Reader(".rrd", "recording.rrd", lambda d: check_recording(d / "recording.rrd"), RecordingError, no_content),
]  # fmt: skip
BY_NAME = {reader.name: reader for reader in READERS}


def _with_config(valid: bytes, config: object) -> bytes:
    """The valid spec with its first method's config replaced."""
    data = yaml.safe_load(valid)
    data["methods"][next(iter(data["methods"]))]["config"] = config
    return yaml.safe_dump(data).encode()


# A list of nine lists, each nine aliases of the one before: 9 ** 9 strings in 360 bytes, whose repr needs gigabytes.
BOMB = ("[" + ", ".join(f"&{n} [{', '.join([f'*{p}' if p else 'x'] * 9)}]"
                        for p, n in zip(["", *"abcdefgh"], "abcdefghi", strict=False)) + "]").encode()  # fmt: skip

# Inputs that made a reader fail before it was fixed, kept as cases of their own: (reader, how to make them).
REGRESSIONS: list[tuple[str, str, Callable[[bytes], bytes]]] = [
    # found by the probe: torch's weights-only unpickler raised IndexError on a legacy pickle opcode (0x85)
    ("learner.pt", "a legacy pickle opcode first", lambda valid: b"\x85" + bytes(range(99))),
    # found by the fuzz (fast profile)
    ("config.yaml", "a section that is text", lambda valid: b"env: ."),
    ("teleop staging", "actions of no dimension", lambda valid: npz_bytes(
        {**dict(np.load(io.BytesIO(valid))), "actions": np.array(0, np.uint8)})),
    # found reading the readers for this fuzz: each raised something other than its error before
    ("config.yaml", "bytes that are not UTF-8", lambda valid: b"env: \xff\xfe"),
    ("config.yaml", "nested 5,000 deep", lambda valid: b"[" * 5000 + b"]" * 5000),
    ("run.json", "nested 5,000 deep", lambda valid: b"[" * 5000 + b"]" * 5000),
    ("run.json", "demos of the wrong shape", lambda valid: b'{"demos": ["a"]}'),
    ("metrics.jsonl", "a metric that is text", lambda valid: b'{"time": 1, "role": "evaluator", "eval_return": "x"}\n'),
    ("metrics.jsonl", "numbers past a float", lambda valid: b'{"time": 1, "role": "learner", "learner_step": 1e999}\n'
     + b'{"time": 2, "role": "evaluator", "learner_step": ' + b"9" * 400 + b', "eval_return": 1}\n'),
    ("manifest.json", "files of the wrong shape", lambda valid: b'{"files": {"learner.pt": 5}, "time": 1}'),
    ("teleop staging", "an episode without actions", lambda valid: npz_bytes({"rewards": np.zeros(3)})),
    # found by the fuzz (slow profile): a list where a number belongs reached int() and float()
    ("metrics.jsonl", "a list for a learner step", lambda valid: b'{"time": 0, "role": "learner", "learner_step": [],'
     b' "actor_steps": 0}\n{"time": 1, "role": "evaluator", "eval_return": 1}\n'),
    ("metrics.jsonl", "a list for a metric", lambda valid: b'{"time": 0, "role": "evaluator", "eval_return": []}\n'),
    # found reading the report's summary for it: a null or a missing key where int() wanted a number
    ("metrics.jsonl", "nulls in an actor row", lambda valid: b'{"time": 0, "role": "actor", "actor_id": null,'
     b' "actor_steps": null, "episodes": null, "stop_steps": null}\n{"time": 1, "role": "learner", "learner_step":'
     b' null}\n{"time": 2, "role": "evaluator", "eval_return": 1, "eval_success": 0}\n'),
    ("metrics.jsonl", "stop steps that are a number", lambda valid: b'{"time": 0, "role": "actor", "stop_steps": 5}\n'
     b'{"time": 1, "role": "evaluator", "eval_return": 1}\n'),
    # found by the fuzz (slow profile): a method's config looked up as a file named str() of a mapping, over 255 bytes
    ("experiment spec", "a method config that is a long mapping", lambda valid: _with_config(valid, {"a" * 300: 1})),
    ("experiment spec", "a method config name past 255 bytes", lambda valid: _with_config(valid, "b" * 300)),
    ("experiment spec", "a method list holding a list", lambda valid: yaml.safe_dump(
        {**yaml.safe_load(valid), "methods": [[]]}).encode()),
    # found reading the spec's reader for it: keys of two types did not sort, and a YAML date has no JSON
    ("experiment spec", "keys of two types", lambda valid: valid + b"\n1: 2\nzz: 3\n"),
    ("experiment spec", "a date in its config sections", lambda valid: valid + b"\nset: {env: {task: 2020-01-01}}\n"),
    # found by the fuzz (slow profile): a seed count built as a tuple until the OOM killer ended the run; found with
    # it: YAML aliases that expand a small file past memory
    ("experiment spec", "ten billion seeds", lambda valid: valid + b"\nseeds: 10000000000\n"),
    ("experiment spec", "aliases that expand past memory", lambda valid: valid + b"\ndescription: " + BOMB + b"\n"),
    ("config.yaml", "aliases that expand past memory", lambda valid: b"env: {task: " + BOMB + b"}\n"),
]  # fmt: skip


# ---- the property ----------------------------------------------------------------------------------------------


def _check(reader: Reader, sample: tuple[Path, object], data: bytes) -> None:
    """`reader` on `data` in place of its valid file returns, or raises only its error, in one line."""
    root, replay = sample
    path = root / reader.file
    valid = path.read_bytes()
    path.write_bytes(data)
    try:
        if reader.read is None:
            load_replay(replay, path)
        else:
            reader.read(root)
    except reader.error as error:
        text = str(error)
        assert text and "\n" not in text and "Traceback" not in text, text
    finally:
        path.write_bytes(valid)


def _fuzz(reader: Reader, sample: tuple[Path, object], examples: int, derandomize: bool) -> None:
    valid = (sample[0] / reader.file).read_bytes()
    strategy = inputs(valid, reader.content(valid))
    run_property(lambda data: _check(reader, sample, data), strategy, examples, derandomize)


@pytest.mark.parametrize("reader", READERS, ids=[r.name for r in READERS])
def test_every_reader_refuses_fuzzed_files_in_one_line(reader, sample):
    _fuzz(reader, sample, FAST, derandomize=True)


@pytest.mark.slow
@pytest.mark.parametrize("reader", READERS, ids=[r.name for r in READERS])
def test_every_reader_refuses_fuzzed_files_in_one_line_slow(reader, sample):
    _fuzz(reader, sample, SLOW, derandomize=False)


@pytest.mark.parametrize(("name", "what", "make"), REGRESSIONS, ids=[f"{n}: {w}" for n, w, _ in REGRESSIONS])
def test_inputs_that_once_escaped_are_refused_in_one_line(name, what, make, sample):
    reader = BY_NAME[name]
    _check(reader, sample, make((sample[0] / reader.file).read_bytes()))


def test_the_valid_files_read_back(sample):
    # The property is vacuous if the sample itself is refused: every reader takes its valid file.
    root, replay = sample
    for reader in READERS:
        if reader.read is None:
            load_replay(replay, root / reader.file)
        else:
            reader.read(root)
    assert len(load_episodes(root / "dataset")) == 1 and len(Staging(root, "trail/fuzz/teleop-v0").load("train")) == 1
    assert read_metrics(root / "metrics.jsonl")[1]["stop_steps"] == [3, 4]
