"""What D's agent data misses without episodes' final frames: a measurement on a run's last checkpoint (issue 29).

Only transition slots (a frame with a next one) become sampleable, so before D's uniform rows covered every
committed frame, no episode's final frame was ever shown to D as an agent example. For an episode actor early
stopping cut, that frame is the stop frame, the one whose score made AES stop it. From the checkpoint's replay
and discriminator this prints: the agent frames alive, the final frames among them and the share of those AES
cut, and D's mean score on the stop frames, on the frames just before them and on all agent frames.

Usage: python benchmarks/stop_frames.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

import numpy as np
import torch

from trail.agent.networks import discriminator_from_config
from trail.envs import env_from_config
from trail.launch.rundir import RunDir
from trail.learner.checkpoint import latest_checkpoint, load_checkpoint
from trail.replay.storage import FINAL


def measure(run_dir: Path) -> dict[str, float]:
    run = RunDir(run_dir)
    config = run.read_config()
    checkpoint = latest_checkpoint(run.checkpoints)
    if checkpoint is None:
        raise SystemExit(f"{run_dir}: no checkpoint")
    with zipfile.ZipFile(checkpoint / "replay.npz") as archive:

        def read(name: str) -> np.ndarray:
            with archive.open(f"{name}.npy") as file:
                return np.load(file)

        kind, step, episode = read("agent/data.kind"), read("agent/data.step"), read("agent/data.episode")
        alive = read("sampler/agent.position")[: len(kind)] >= 0
        env = env_from_config(config.env)
        discriminator = discriminator_from_config(config, env.observation_space)
        env.close()
        keys = [*discriminator.encoder.camera_keys, *discriminator.encoder.proprio_keys]
        observations = {key: read(f"agent/data.obs.{key}")[: len(kind)] for key in keys}
    discriminator.load_state_dict(load_checkpoint(checkpoint)["learner"]["discriminator"])
    with torch.no_grad():
        scores = torch.sigmoid(discriminator({k: torch.as_tensor(v) for k, v in observations.items()})).numpy()
    final = alive & (kind == FINAL)
    stopped = final & (step < config.env.episode_length)  # an AES cut: it ended before the time limit
    before = np.flatnonzero(stopped) - 1  # the frame before each stop frame, of the same episode
    before = before[(before >= 0) & alive[before] & (episode[before] == episode[np.flatnonzero(stopped)])]
    return {
        "learner_step": float(load_checkpoint(checkpoint)["learner"]["steps"]),
        "agent_frames": float(alive.sum()),
        "final_frames": float(final.sum()),
        "final_share": float(final.sum() / max(alive.sum(), 1)),
        "aes_cut_share_of_finals": float(stopped.sum() / max(final.sum(), 1)),
        "d_stop_frames": float(scores[stopped].mean()) if stopped.any() else float("nan"),
        "d_frames_before_stop": float(scores[before].mean()) if len(before) else float("nan"),
        "d_all_agent_frames": float(scores[alive].mean()),
    }


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.splitlines()[-1], file=sys.stderr)
        return 2
    for name in argv:
        figures = measure(Path(name))
        shown = ", ".join(f"{k} {v:.4g}" for k, v in figures.items())
        print(f"{name}: {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
