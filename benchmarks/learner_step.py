"""Updates/s of Learner.step, new path against old, and against the bare forward+backward of its networks.

* new: `Learner.step` as configured by default (`learner.compile`: inductor-compiled pixel encoders; on
  CUDA `learner.precision` auto = bf16 autocast).
* old: the path before issue 19, behind its switches: `learner.compile=false`, float32, torch's own
  `InstanceNorm2d` in place of `trail.agent.networks.instance_norm` (the same statistics through batch norm) and
  `F.interpolate(mode="area")` in place of `trail.agent.networks.area_weights` (the same resize).
* bare: only the network work of one TRAIL update, compiled like the new path: discriminator
  forward/backward/Adam on expert, agent and constraining frames, the reward forward on next frames, target
  forward, critic and policy forward/backward/Adam. The learner adds augmentation, metrics and bookkeeping.

Rounds alternate between the arms so machine noise hits them alike; rates are medians. GFLOP/s is the
FLOPs of one step (torch's FlopCounterMode: convolutions and matmuls) at the new path's rate, printed beside
this run's float32 matmul rate. `--profile` prints where each path's time goes (torch.profiler).

    python benchmarks/learner_step.py [--batch-size 256] [--image-size 64] [--device auto] [--rounds 5]
                                      [--json FILE] [--profile]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import statistics
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

import trail.agent.networks
from trail.agent import losses
from trail.agent.networks import ActorCritic, Discriminator
from trail.batch import take
from trail.config import demo_rows, validate_config
from trail.learner import Learner
from trail.synthetic import SyntheticPixels, pixel_spaces


def bare_update(nets, target, disc, optimizers, batch) -> None:
    """The network work of one TRAIL step, with nothing else."""
    critic_opt, policy_opt, disc_opt = optimizers
    sets = [take(batch.observation, batch.is_demo), take(batch.observation, ~batch.is_demo)]
    sets += [batch.constraint_expert, batch.constraint_agent]
    joined = {key: torch.cat([s[key] for s in sets]) for key in sets[0]}
    logits = disc(joined).split([next(iter(s.values())).shape[0] for s in sets])
    loss, _ = losses.trail_discriminator_loss(*logits, constraint_loss="flipped_labels")
    disc_opt.zero_grad()
    loss.backward()
    disc_opt.step()
    with torch.no_grad():
        reward = losses.imitation_reward(disc(batch.next_observation))
        next_features = target.encoder(batch.next_observation)
        next_probs = target.critic(next_features, target.policy(next_features)).softmax(-1)
    features = nets.encoder(batch.observation)
    loss, _ = losses.d4pg_critic_loss(
        nets.critic(features, batch.action), next_probs, reward, batch.discount, nets.critic.atoms
    )
    critic_opt.zero_grad()
    loss.backward()
    critic_opt.step()
    features = features.detach()
    loss, _ = losses.dpg_policy_loss(nets.critic(features, nets.policy(features)), nets.critic.atoms)
    policy_opt.zero_grad()
    loss.backward()
    policy_opt.step()


def timed(fn: Callable[[], object], steps: int, device: torch.device) -> float:
    """Updates per second of ``fn`` over ``steps`` calls."""
    synchronize(device)
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    synchronize(device)
    return steps / (time.perf_counter() - start)


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _old_to_float_images(frames: torch.Tensor, size: int | None = None) -> torch.Tensor:
    images = frames.permute(0, 3, 1, 2).float().div_(255.0)
    if size is not None and images.shape[-2:] != (size, size):
        images = torch.nn.functional.interpolate(images, size=(size, size), mode="area")
    return images


@contextlib.contextmanager
def old_kernels() -> Iterator[None]:
    """The encoders' kernels as before issue 19: torch's InstanceNorm2d module call and its area resize."""
    fast = trail.agent.networks.instance_norm, trail.agent.networks.to_float_images
    trail.agent.networks.instance_norm = lambda norm, x: norm(x)
    trail.agent.networks.to_float_images = _old_to_float_images
    try:
        yield
    finally:
        trail.agent.networks.instance_norm, trail.agent.networks.to_float_images = fast


def matmul_gflops(device: torch.device, size: int = 1024, steps: int = 20) -> float:
    """This device's float32 matmul rate: the ceiling the network FLOPs are compared with."""
    a, b = torch.rand(size, size, device=device), torch.rand(size, size, device=device)
    for _ in range(3):
        a @ b
    rate = timed(lambda: a @ b, steps, device)
    return rate * 2 * size**3 / 1e9


def step_flops(fn: Callable[[], object]) -> int:
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops()


def profile(name: str, fn: Callable[[], object], device: torch.device, rows: int = 12) -> None:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    with torch_profile(activities=activities) as prof:
        for _ in range(2):
            fn()
        synchronize(device)
    print(f"--- where {name}'s time goes (2 steps) ---")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows, max_name_column_width=48))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=3, help="updates per timed round")
    parser.add_argument("--no-compile", action="store_true", help="the new path without torch.compile")
    parser.add_argument("--profile", action="store_true", help="print torch.profiler tables for new and old")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures here")
    args = parser.parse_args()

    def make_config(**learner: object):
        return validate_config(
            {
                "env": {"image_size": args.image_size},
                "learner": {"method": "trail", "device": args.device, "batch_size": args.batch_size, **learner},
            }
        )

    config = make_config(compile=not args.no_compile)
    space, action = pixel_spaces(args.image_size)
    learner = Learner(config, space, action)
    old = Learner(make_config(compile=False, precision="float32"), space, action)
    device = learner.device
    data = SyntheticPixels(space, action, args.batch_size, demo_rows(config), config.replay.constraint_batch_size)
    batch = data.batch().to(device)

    dcfg, lcfg = config.discriminator, config.learner
    nets = ActorCritic(space, action.shape[0], lcfg.encoder_channels).to(device)
    target = copy.deepcopy(nets).requires_grad_(False)
    disc = Discriminator(space, dcfg.encoder_channels, dcfg.hidden_sizes, dcfg.input_size).to(device)
    if learner.compiled:
        for encoder in (nets.encoder, target.encoder, disc.encoder):
            assert encoder.pixels is not None
            encoder.pixels.compile(dynamic=False)
    optimizers = (
        torch.optim.Adam([*nets.encoder.parameters(), *nets.critic.parameters()], lcfg.learning_rate),
        torch.optim.Adam(nets.policy.parameters(), lcfg.learning_rate),
        torch.optim.Adam(disc.parameters(), dcfg.learning_rate),
    )

    def new_fn() -> None:
        learner.step(batch)

    def old_fn() -> None:
        with old_kernels():
            old.step(batch)

    def bare_fn() -> None:
        with learner.autocast():
            bare_update(nets, target, disc, optimizers, batch)

    load = os.getloadavg()[0]
    start = time.perf_counter()
    new_fn(), new_fn()  # warm-up: compilation, allocator, cuDNN autotuning, Adam state
    warmup = time.perf_counter() - start
    old_fn(), bare_fn(), bare_fn()
    rates: dict[str, list[float]] = {"new": [], "old": [], "bare": []}
    for _ in range(args.rounds):
        for name, fn in (("new", new_fn), ("old", old_fn), ("bare", bare_fn)):
            rates[name].append(timed(fn, args.steps, device))
    new_rate, old_rate, bare_rate = (statistics.median(rates[name]) for name in ("new", "old", "bare"))
    flops = step_flops(old_fn)  # FlopCounterMode sees eager ops; the compiled step does the same convolutions
    matmul = matmul_gflops(device)
    memory = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}, load {load:.2f}")
    precision = str(learner.precision or "float32")
    print(f"batch {args.batch_size} x {args.image_size}x{args.image_size}x3, method trail, paper networks; "
          f"compile {learner.compiled} (first 2 steps {warmup:.1f} s), precision {precision}")  # fmt: skip
    print(f"Learner.step new  {new_rate:8.3f} updates/s  ({new_rate * args.batch_size:8.1f} transitions/s)")
    print(f"Learner.step old  {old_rate:8.3f} updates/s")
    print(f"bare fwd+bwd      {bare_rate:8.3f} updates/s")
    print(f"speedup new / old = {new_rate / old_rate:.3f}  (goal >= 2)")
    print(f"ratio new / bare = {new_rate / bare_rate:.3f}  (goal >= 0.8)")
    print(f"{flops / 1e9:.1f} GFLOP a step: {flops * new_rate / 1e9:.1f} GFLOP/s new, "
          f"{flops * old_rate / 1e9:.1f} old; matmul {matmul:.1f} GFLOP/s")  # fmt: skip
    print(f"GPU memory: {memory:.2f} GiB peak allocated" if memory is not None else f"GPU memory: none ({device})")
    if args.profile:
        profile("new", new_fn, device)
        profile("old", old_fn, device)
    if args.json:
        figures = {
            "updates_per_s": new_rate, "baseline_updates_per_s": old_rate, "speedup": new_rate / old_rate,
            "bare_updates_per_s": bare_rate, "ratio_to_bare": new_rate / bare_rate,
            "gflops_per_s": flops * new_rate / 1e9, "matmul_gflops_per_s": matmul, "gflop_per_step": flops / 1e9,
            "device": str(device), "compiled": learner.compiled, "precision": precision,
            "batch_size": args.batch_size, "image_size": args.image_size, "threads": torch.get_num_threads(),
            "warmup_s": warmup, "gpu_memory_gib": memory, "load_average": load, "rounds": rates,
        }  # fmt: skip
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
