"""trail-eval on hand-built run directories: the success lines, the video, and one-line errors with exit code 2."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from trail.cli.eval import main
from trail.config import validate_config
from trail.demos.record import HOLDOUT_SEED_OFFSET, record
from trail.demos.store import dataset_ids, write_dataset
from trail.envs import env_from_config
from trail.launch.rundir import RunDir, demo_variant
from trail.learner.checkpoint import LEARNER_FILE, latest_checkpoint, save_checkpoint
from trail.learner.learner import Learner

LENGTH, STEPS = 20, 1234
SUMMARY = r"success (\d\.\d{3}) ± (\d\.\d{3}) \((\d+) episodes\), return (\d+\.\d)"


def make_run(path: Path, method: str, observation: str, *, holdout: bool) -> RunDir:
    """A run directory as the launcher leaves it: config, demos in run.json, one checkpoint at STEPS."""
    config = validate_config(
        {
            "env": {"task": "jaco/reach", "observation": observation, "image_size": 32, "episode_length": LENGTH},
            "learner": {"method": method, "device": "cpu", "encoder_channels": [8, 8, 8],
                        "policy_hidden_sizes": [32], "critic_hidden_sizes": [32]},
            "discriminator": {"encoder_channels": [8, 8, 8], "input_size": 32, "hidden_sizes": [16]},
            "replay": {"constraint_batch_size": 0},
        }
    )  # fmt: skip
    run = RunDir(path)
    run.prepare()
    run.write_config(config)
    variant = demo_variant(config)
    train_id, holdout_id = dataset_ids(config.env.task, variant)
    splits = [("train", train_id, 2, 0)] + ([("holdout", holdout_id, 2, HOLDOUT_SEED_OFFSET)] if holdout else [])
    paths = {}
    for split, dataset_id, count, seed in splits:
        episodes = record(config.env.task, count, seed=seed, variant=variant).episodes
        written = write_dataset(dataset_id, episodes, run.demos, task=config.env.task, variant=variant)
        paths[split] = str(written)
    run.write_state({"demos": paths})
    env = env_from_config(config.env)
    learner = Learner(config, env.observation_space, env.action_space)
    env.close()
    learner.steps = STEPS
    save_checkpoint(run.checkpoints, {"learner": learner.state_dict(), "config": config.model_dump(mode="json")})
    return run


@pytest.fixture(scope="module")
def pixel_run(tmp_path_factory: pytest.TempPathFactory) -> RunDir:
    return make_run(tmp_path_factory.mktemp("pixels") / "run", "gail", "pixels", holdout=True)


@pytest.fixture(scope="module")
def features_run(tmp_path_factory: pytest.TempPathFactory) -> RunDir:
    return make_run(tmp_path_factory.mktemp("features") / "run", "d4pgfd", "features", holdout=False)


def one_line_error(capsys: pytest.CaptureFixture[str], code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("trail-eval: error: ") and err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def test_prints_the_checkpoint_step_and_a_success_line_per_seed_set(pixel_run, capsys):
    assert main(["--run-dir", str(pixel_run.path), "--episodes", "3", "--seed", "40"]) == 0
    out = capsys.readouterr().out
    assert f"learner step {STEPS}, method gail" in out and "fresh seeds from 40" in out
    fresh = re.search(rf"^fresh seeds: {SUMMARY}, mean D\(s\) 0\.\d{{3}}$", out, re.M)
    holdout = re.search(rf"^holdout seeds: {SUMMARY}, mean D\(s\) 0\.\d{{3}}$", out, re.M)
    assert fresh and holdout, out
    assert fresh.group(3) == "3" and holdout.group(3) == "2"  # every held-out demo's reset seed
    p, stderr = float(fresh.group(1)), float(fresh.group(2))
    assert 0.0 <= p <= 1.0 and stderr == pytest.approx(np.sqrt(p * (1 - p) / 3), abs=1e-3)


def test_writes_a_readable_mp4_with_one_frame_per_observation(pixel_run, tmp_path, capsys):
    video = tmp_path / "agent.mp4"
    assert main(["--run-dir", str(pixel_run.path), "--episodes", "1", "--video", str(video)]) == 0
    assert f"wrote {video}: {LENGTH + 1} frames" in capsys.readouterr().out
    capture = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    assert len(frames) == LENGTH + 1 and frames[0].shape == (256, 256, 3)  # 32 px upscaled 8x
    assert (frames[0][:24, :128] > 200).all(axis=-1).any()  # the white caption in the top-left corner
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_evaluates_another_task_with_the_same_observation_space(features_run, capsys):
    assert main(["--run-dir", str(features_run.path), "--episodes", "2", "--task", "jaco/lift"]) == 0
    out = capsys.readouterr().out
    assert "task jaco/lift" in out and re.search(rf"^fresh seeds: {SUMMARY}$", out, re.M), out
    assert "holdout seeds: skipped (the run has no holdout demonstrations)" in out


def test_skips_holdout_seeds_with_a_note_when_run_json_is_missing(features_run, tmp_path, capsys):
    run = RunDir(shutil.copytree(features_run.path, tmp_path / "run"))
    run.state_file.unlink()
    assert main(["--run-dir", str(run.path), "--episodes", "1"]) == 0
    assert "holdout seeds: skipped (run directory" in capsys.readouterr().out


def test_refuses_a_task_observed_differently(features_run, capsys):
    code = main(["--run-dir", str(features_run.path), "--task", "jaco/lift_distracted"])
    one_line_error(capsys, code, "prop_offsets is (9,)", "(3,)")
    code = main(["--run-dir", str(features_run.path), "--task", "jaco/nope"])
    one_line_error(capsys, code, "unknown task 'jaco/nope'")


def test_refuses_to_overwrite_an_existing_video(pixel_run, tmp_path, capsys):
    video = tmp_path / "taken.mp4"
    video.write_bytes(b"keep me")
    code = main(["--run-dir", str(pixel_run.path), "--video", str(video)])
    one_line_error(capsys, code, "already exists")
    assert video.read_bytes() == b"keep me" and sorted(tmp_path.iterdir()) == [video]


def test_refuses_video_in_features_mode(features_run, tmp_path, capsys):
    code = main(["--run-dir", str(features_run.path), "--video", str(tmp_path / "x.mp4")])
    one_line_error(capsys, code, "--video needs camera images", "'features'")
    assert not list(tmp_path.iterdir())


def test_one_line_errors_for_a_corrupt_checkpoint_and_a_bad_override(pixel_run, tmp_path, capsys):
    run = RunDir(shutil.copytree(pixel_run.path, tmp_path / "run"))
    (latest_checkpoint(run.checkpoints) / LEARNER_FILE).write_bytes(b"\x00garbage, not a torch file")
    one_line_error(capsys, main(["--run-dir", str(run.path)]), "cannot be loaded")
    code = main(["--run-dir", str(pixel_run.path), "--set", "learner.nope=1"])
    one_line_error(capsys, code, "unknown config key 'learner.nope'")
    code = main(["--run-dir", str(pixel_run.path), "--checkpoint", str(tmp_path / "none")])
    one_line_error(capsys, code, "no checkpoint at")


def test_installed_command_reports_a_missing_run_dir_in_one_line(tmp_path):
    script = Path(sys.executable).with_name("trail-eval")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "trail.cli.eval"]
    result = subprocess.run([*command, "--run-dir", str(tmp_path / "missing")], capture_output=True, text=True)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == f"trail-eval: error: run directory {tmp_path / 'missing'} does not exist\n"
