"""A user's own task end to end: gymnasium's Reacher-v5 from pixels (its render as the camera), demonstrations
recorded with Minari's own writer, `trail-launch` on them, a resume, and the policy exported and run without trail.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch
from gymnasium.wrappers import AddRenderObservation
from minari.data_collector import EpisodeBuffer

from tests.extras import reason
from trail.learner.checkpoint import checkpoint_step, list_checkpoints
from trail.telemetry.metrics import read_metrics

ROOT = Path(__file__).resolve().parents[2]
CI = str(ROOT / "configs" / "ci.yaml")
RENDER = {"width": 48, "height": 48}  # Reacher renders 480 x 480 unless told: small frames, a small dataset


def make_reacher(**kwargs) -> gym.Env:
    """A user's own factory, as `entry:tests.cli.test_own_task:make_reacher` names it."""
    return gym.make("Reacher-v5", **kwargs)


def reach(observation: np.ndarray) -> np.ndarray:
    """A scripted reacher: the Jacobian transpose of the two-link arm on the fingertip's offset, less damping."""
    cos, sin, velocity, offset = observation[0:2], observation[2:4], observation[6:8], observation[8:10]
    q0, q1 = np.arctan2(sin[0], cos[0]), np.arctan2(sin[1], cos[1])
    l0, l1 = 0.1, 0.11
    jacobian = np.array([[-l0 * np.sin(q0) - l1 * np.sin(q0 + q1), -l1 * np.sin(q0 + q1)],
                         [l0 * np.cos(q0) + l1 * np.cos(q0 + q1), l1 * np.cos(q0 + q1)]])  # fmt: skip
    return np.clip(jacobian.T @ (-offset) * 40.0 - 0.3 * velocity, -1.0, 1.0).astype(np.float32)


def record_demos(root: Path, episodes: int = 5) -> str:
    """`episodes` scripted episodes of pixel Reacher, written by minari.create_dataset_from_buffers."""
    env = AddRenderObservation(gym.make("Reacher-v5", render_mode="rgb_array", **RENDER), render_only=False,
                               render_key="render", obs_key="state")  # fmt: skip
    buffers = []
    for seed in range(episodes):
        observation, _ = env.reset(seed=seed)
        frames, actions, rewards, terminated, truncated = [observation], [], [], [], []
        done = False
        while not done:
            action = reach(observation["state"])
            observation, reward, term, trunc, _ = env.step(action)
            frames.append(observation)
            actions.append(action)
            rewards.append(reward)
            terminated.append(term)
            truncated.append(trunc)
            done = term or trunc
        stacked = {key: np.stack([f[key] for f in frames]) for key in frames[0]}
        buffers.append(EpisodeBuffer(seed=seed, observations=stacked, actions=np.stack(actions),
                                     rewards=np.asarray(rewards), terminations=np.asarray(terminated),
                                     truncations=np.asarray(truncated)))  # fmt: skip
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        minari.create_dataset_from_buffers("reacher/scripted-v0", buffers, env=env, algorithm_name="jacobian")
    finally:
        del os.environ["MINARI_DATASETS_PATH"]
    env.close()
    return str(root / "reacher" / "scripted-v0")


def test_the_scripted_reacher_reaches():
    env = gym.make("Reacher-v5")
    observation, _ = env.reset(seed=3)
    for _ in range(50):
        observation, *_ = env.step(reach(observation))
    assert np.linalg.norm(observation[8:10]) < 0.02  # within 2 cm of the target, from 0.1-0.2 m away


def launch(*args: str, timeout: float = 400) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "trail.cli.launch", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


def _sets(task: str, demos: str, steps: int) -> list[str]:
    values = [f"env.task={task}", "env.render_as_camera=true", f"env.kwargs={json.dumps(RENDER)}",
              f"replay.demos={demos}", f"launch.max_learner_steps={steps}", "launch.checkpoint_period=20"]  # fmt: skip
    return [arg for value in values for arg in ("--set", value)]


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> str:
    return record_demos(tmp_path_factory.mktemp("minari"))


@pytest.fixture(scope="module")
def trained(demos, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess, subprocess.CompletedProcess]:
    """gym:Reacher-v5 on the CI config to 40 learner steps, then resumed to 60: (run, first, resumed)."""
    run = tmp_path_factory.mktemp("reacher") / "run"
    first = launch("--config", CI, "--run-dir", str(run), *_sets("gym:Reacher-v5", demos, 40))
    resumed = launch("--resume", str(run), "--set", "launch.max_learner_steps=60") if first.returncode == 0 else first
    return run, first, resumed


def test_a_gym_env_and_a_minari_dataset_train_checkpoint_and_resume(trained):
    run, first, resumed = trained
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    rows = read_metrics(run / "metrics.jsonl")
    steps = [r["learner_step"] for r in rows if r["role"] == "learner"]
    assert steps[-1] == 60 and min(s for s in steps if s > 40) <= 45  # continued from its step-40 checkpoint
    evaluations = [r for r in rows if r["role"] == "evaluator"]
    assert evaluations and all(r["eval_success"] is None for r in evaluations)  # Reacher gives no success
    assert all(np.isfinite(r["eval_return"]) and 0.0 <= r["d_train_demos"] <= 1.0 for r in evaluations)
    assert all(r["d_holdout_demos"] is None for r in evaluations)  # no holdout: optional for a user's dataset
    assert "returns only" in (run / "logs" / "evaluator.log").read_text()
    assert list_checkpoints(run / "checkpoints")
    config = (run / "config.yaml").read_text()
    assert "episode_length: 50" in config and "constraint_frames: 2" in config  # Reacher's own 50 steps


@pytest.mark.slow  # in .ci/run's slow step: the fast suite stays under 10 min on 2 cores
def test_an_entry_point_factory_in_a_test_module_trains_too(demos, tmp_path):
    run = tmp_path / "run"
    done = launch("--config", CI, "--run-dir", str(run), *_sets("entry:tests.cli.test_own_task:make_reacher", demos,
                                                                   20))  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    learner = [r for r in read_metrics(run / "metrics.jsonl") if r["role"] == "learner"]
    assert learner[-1]["learner_step"] == 20 and list_checkpoints(run / "checkpoints")


def test_a_dataset_that_does_not_match_the_env_is_refused_before_anything_is_written(demos, tmp_path):
    run = tmp_path / "run"
    sets = _sets("gym:Reacher-v5", demos, 10)
    sets[sets.index("env.render_as_camera=true")] = "env.render_as_camera=false"
    done = launch("--config", CI, "--run-dir", str(run), *sets, timeout=120)
    assert done.returncode == 2 and not run.exists()
    line = done.stderr.strip()
    assert "\n" not in line and "does not match the env's observations" in line and "render" in line, line


EXPORT_CHECK = r"""
import sys
sys.modules["trail"] = None  # the exported file loads without trail
import numpy as np
observations = dict(np.load(sys.argv[2]))
if sys.argv[1] == "torchscript":
    import torch
    with torch.no_grad():
        actions = torch.jit.load(sys.argv[3])({k: torch.from_numpy(v) for k, v in observations.items()}).numpy()
else:
    import onnxruntime
    session = onnxruntime.InferenceSession(sys.argv[3])
    actions = session.run(["action"], {i.name: observations[i.name] for i in session.get_inputs()})[0]
np.save(sys.argv[4], actions)
"""


def _live_and_exported(run: Path, tmp_path: Path, name: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """The live policy's actions on 17 frames of the user's env and the exported file's on the same frames as the
    env itself returns them (its keys, float64 state, 48 x 48 render), loaded by its own runtime."""
    from trail.actors.actor import ActingNetworks
    from trail.cli.export import main as export_main
    from trail.envs import env_from_config
    from trail.export import user_env
    from trail.launch.rundir import RunDir
    from trail.learner.checkpoint import load_checkpoint

    out = tmp_path / name
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert export_main(["--run-dir", str(run), "--checkpoint", "40", "--out", str(out)]) == 0
    assert not [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]  # torch's, silenced
    config = RunDir(run).read_config()
    env = env_from_config(config.env)
    inner = user_env(env)
    raw_env, rng = inner.env, np.random.default_rng(0)
    frames = [raw_env.reset(seed=3)[0]]
    while len(frames) < 17:
        frames.append(raw_env.step(rng.uniform(-1.0, 1.0, 2).astype(np.float32))[0])
    raw = {key: np.stack([frame[key] for frame in frames]) for key in frames[0]}
    mapped = inner.map.stacked(raw)  # what the actors feed the networks
    networks = ActingNetworks(config, env.observation_space, env.action_space)
    [kept] = [path for path in list_checkpoints(run / "checkpoints") if checkpoint_step(path) == 40]
    networks.networks.load_state_dict(load_checkpoint(kept)["learner"]["networks"])
    with torch.no_grad():
        live = networks.networks.act({k: torch.from_numpy(v) for k, v in mapped.items()}).numpy()
    env.close()
    np.savez(tmp_path / "obs.npz", **raw)
    kind = "torchscript" if name.endswith(".pt") else "onnx"
    check = subprocess.run([sys.executable, "-c", EXPORT_CHECK, kind, str(tmp_path / "obs.npz"), str(out),
                            str(tmp_path / "actions.npy")], capture_output=True, text=True, timeout=120,
                           cwd=tmp_path)  # fmt: skip
    assert check.returncode == 0, check.stderr[-3000:]
    return live, np.load(tmp_path / "actions.npy"), json.loads(out.with_name(f"{name}.json").read_text())


def test_the_torchscript_export_acts_on_the_envs_own_observations_without_trail(trained, tmp_path):
    from trail.cli.export import main as export_main

    run = trained[0]
    live, exported, sidecar = _live_and_exported(run, tmp_path, "policy.pt")
    assert exported.shape == live.shape == (17, 2) and np.ptp(live, axis=0).min() > 0  # the frames move the policy
    np.testing.assert_allclose(exported, live, atol=1e-5)
    assert sidecar["learner_step"] == 40 and sidecar["task"] == "gym:Reacher-v5" and sidecar["kind"] == "torchscript"
    assert sidecar["input"] == "dict" and sidecar["image_size"] == 32
    assert sidecar["observations"] == {
        "state": {"shape": [10], "dtype": "float64"},
        "render": {"shape": [48, 48, 3], "dtype": "uint8"},
    }  # the env's own
    assert sidecar["trail_observations"]["pixels_render"] == {"shape": [32, 32, 3], "dtype": "uint8"}
    assert sidecar["action"]["low"] == [-1.0, -1.0] and len(sidecar["config_digest"]) == 16
    before = (tmp_path / "policy.pt").read_bytes()
    assert export_main(["--run-dir", str(run), "--out", str(tmp_path / "policy.pt")]) == 2  # not overwritten
    assert (tmp_path / "policy.pt").read_bytes() == before


def test_the_onnx_export_acts_on_the_envs_own_observations_in_onnxruntime(trained, tmp_path):
    pytest.importorskip("onnxruntime", reason=reason("onnx"))
    live, exported, sidecar = _live_and_exported(trained[0], tmp_path, "policy.onnx")
    np.testing.assert_allclose(exported, live, atol=1e-5)
    assert sidecar["kind"] == "onnx"


def test_trail_eval_steps_the_users_env_and_writes_its_video(trained, tmp_path):
    run = trained[0]
    video = tmp_path / "reacher.mp4"
    done = subprocess.run([sys.executable, "-m", "trail.cli.eval", "--run-dir", str(run), "--episodes", "2",
                           "--video", str(video)], cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "fresh seeds: no success signal (2 episodes)" in done.stdout and video.stat().st_size > 1000
    assert "holdout seeds: skipped (the run has no holdout demonstrations)" in done.stdout
