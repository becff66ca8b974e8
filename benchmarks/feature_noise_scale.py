"""Where candidate C4's feature-noise scale comes from (issue 40, fixed before any screening run).

The paper augments every discriminator with Gaussian pixel noise; ours adds noise of std 0.02 to [0, 1] camera
intensities (`discriminator.augment.noise_std`). D on features sees per-dimension standardised inputs, so the
same noise in those units is 0.02 over the per-pixel standard deviation of the diagnostic's camera frames
(jaco/reach, 24x24, as configs/experiments/diagnostic_pixel_d.yaml renders them) across frames: scripted-expert
and uniform-random episodes in both bodies.

Usage: python benchmarks/feature_noise_scale.py [--episodes 6]
"""

from __future__ import annotations

import argparse

import numpy as np

from trail.sections import AugmentConfig
from trail.tasks import make
from trail.tasks.experts import scripted_expert


def camera_frames(episodes: int) -> np.ndarray:
    """[N, 24, 24, 3] intensities in [0, 1]: even episodes scripted, odd ones uniformly random, in both bodies."""
    frames = []
    for appearance in ("expert", "agent"):
        env = make("jaco/reach", observation="features+pixels", image_size=24, episode_length=50, appearance=appearance)
        rng = np.random.default_rng(0)
        for seed in range(episodes):
            observation, _ = env.reset(seed=seed)
            policy = scripted_expert(env, seed=seed) if seed % 2 == 0 else None
            frames.append(observation["pixels_front"])
            done = False
            while not done:
                action = policy(observation) if policy else rng.uniform(-1.0, 1.0, env.action_space.shape)
                observation, _, terminated, truncated, _ = env.step(np.clip(action, -1.0, 1.0).astype(np.float32))
                frames.append(observation["pixels_front"])
                done = terminated or truncated
        env.close()
    return np.stack(frames).astype(np.float64) / 255.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6, help="per body (default 6)")
    args = parser.parse_args()
    frames = camera_frames(args.episodes)
    per_pixel = frames.std(axis=0).mean()
    noise = AugmentConfig().noise_std
    print(f"{len(frames)} frames; mean per-pixel std across frames {per_pixel:.4f}; pixel noise std {noise}")
    print(f"the same noise on standardised features: std {noise / per_pixel:.3f}")


if __name__ == "__main__":
    main()
