"""Env steps/s of one batched actor with E envs against a bare loop of the same E envs doing `env.step` alone.

Pixel `jaco/lift` (64x64 `front` camera), the trail method and its actor: one batched policy forward,
N(0, sigma^2) noise per env, one batched AES discriminator forward per step, chunks inserted into an
unthrottled replay (no learner: parameters published once). All in this process with
`torch.set_num_threads(1)`, as in an actor process. For each E of `--envs`, the actor (`Actor.run` for a
`--window` of seconds) and the bare loop (the same E env objects: uniform random actions, `env.reset` when an
episode ends) alternate round by round, the order reversed every other round; the E values take turns too.
Rates are medians over rounds; the ratio is actor / bare (goal >= 0.7 at the chosen E,
`actor.envs_per_actor`), with the median of adjacent-round ratios beside it. The actor's step is split
into act (policy), score (AES), env (step and reset) and insert, in ms per env step.

    MUJOCO_GL=egl python benchmarks/actor_step.py [--envs 1 2 4 8] [--rounds 6] [--window 3] [--json FILE]
        [--set actor.envs_per_actor=4] [--set K=V]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trail.actors.actor import ActingNetworks, Actor
from trail.config import load_config
from trail.envs import env_from_config
from trail.params import SharedParameters
from trail.replay.client import LocalReplay

DEFAULTS = ("replay.capacity=20000",)
PARTS = ("act", "score", "env", "insert")


class Clock:
    """Wall time per part of the methods it wraps, counted only while `on`."""

    def __init__(self) -> None:
        self.totals, self.on = dict.fromkeys(PARTS, 0.0), False

    def wrap(self, obj: Any, name: str, part: str) -> None:
        fn: Callable[..., Any] = getattr(obj, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            if not self.on:
                return fn(*args, **kwargs)
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.totals[part] += time.perf_counter() - start

        setattr(obj, name, timed)


def bare_round(envs: list[Any], rng: np.random.Generator, window: float) -> tuple[int, float]:
    """(env steps, seconds) of stepping every env with random actions for `window` seconds."""
    shape = envs[0].action_space.shape
    for env in envs:
        env.reset(seed=int(rng.integers(2**31)))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < window:
        for env in envs:
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, shape).astype(np.float32))
            if terminated or truncated:
                env.reset(seed=int(rng.integers(2**31)))
        steps += len(envs)
    return steps, time.perf_counter() - start


def actor_round(actor: Actor, clock: Clock, window: float) -> tuple[int, float]:
    before, end = actor.stats.actor_steps, time.monotonic() + window
    clock.on, start = True, time.perf_counter()
    actor.run(None, lambda: time.monotonic() >= end)
    clock.on = False
    return actor.stats.actor_steps - before, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 2, 4, 8], help="envs per actor to time")
    parser.add_argument("--rounds", type=int, default=6, help="rounds per E, each one actor and one bare window")
    parser.add_argument("--window", type=float, default=3.0, help="seconds per timed window")
    parser.add_argument("--warmup", type=int, default=20, help="actor steps per env before the first round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()

    torch.set_num_threads(1)  # as in an actor process
    overrides = [*DEFAULTS, *args.overrides]
    config = load_config(None, overrides)
    chosen = config.actor.envs_per_actor
    counts = sorted({*args.envs, chosen})
    load = os.getloadavg()[0]
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load {load:.2f}, torch"
          f" {torch.__version__}, 1 thread; {config.env.task} {config.env.observation} {config.env.image_size}x"
          f"{config.env.image_size}, method {config.learner.method}, AES {config.actor.early_stopping};"
          f" E = {counts} (chosen {chosen}); overrides {' '.join(overrides)}")  # fmt: skip
    pool = [env_from_config(config.env, seed=args.seed + j) for j in range(max(counts))]
    spaces = (pool[0].observation_space, pool[0].action_space)
    replay = LocalReplay.create(config.replay, *spaces, discount=config.learner.discount, seed=args.seed)
    template = ActingNetworks(config, *spaces).bundle(version=1)
    params = SharedParameters.create(template)
    params.publish(template)  # once: no learner
    rng = np.random.default_rng(args.seed)
    actors, clocks = {}, {}
    try:
        for count in counts:
            envs = pool[:count]
            actor = Actor(config, count, envs, replay, params, args.seed)
            actor.run(args.warmup * count)
            clock = Clock()
            clock.wrap(actor.networks, "act_batch", "act")
            clock.wrap(actor.networks, "score_batch", "score")
            clock.wrap(replay, "insert", "insert")
            for env in envs:
                clock.wrap(env, "step", "env")
                clock.wrap(env, "reset", "env")
            actors[count], clocks[count] = actor, clock
        rates: dict[int, dict[str, list[float]]] = {n: {"actor": [], "bare": []} for n in counts}
        steps, seconds_in = {n: 0 for n in counts}, {n: 0.0 for n in counts}
        for r in range(args.rounds):
            for count in counts if r % 2 == 0 else counts[::-1]:
                for name in ("actor", "bare") if r % 2 == 0 else ("bare", "actor"):
                    if name == "actor":
                        done, seconds = actor_round(actors[count], clocks[count], args.window)
                        steps[count] += done
                        seconds_in[count] += seconds
                    else:
                        done, seconds = bare_round(pool[:count], rng, args.window)
                    rates[count][name].append(done / seconds)
    finally:
        for env in pool:
            env.close()
        replay.close()
        params.close()

    table = {}
    print(f"{'E':>3} {'actor':>8} {'bare':>8} {'ratio':>6} {'paired':>6}   actor ms per env step")
    for count in counts:
        actor_rate, bare_rate = (statistics.median(rates[count][k]) for k in ("actor", "bare"))
        paired = statistics.median(a / b for a, b in zip(rates[count]["actor"], rates[count]["bare"], strict=True))
        split = {k: v * 1e3 / steps[count] for k, v in clocks[count].totals.items()}
        split["other"] = seconds_in[count] * 1e3 / steps[count] - sum(split.values())
        table[count] = {"actor_env_steps_per_s": actor_rate, "bare_env_steps_per_s": bare_rate,
                        "ratio": actor_rate / bare_rate, "paired_ratio": paired, "ms_per_env_step": split,
                        "actor_rounds": rates[count]["actor"], "bare_rounds": rates[count]["bare"]}  # fmt: skip
        shown = " ".join(f"{k} {v:.2f}" for k, v in split.items())
        print(f"{count:>3} {actor_rate:8.1f} {bare_rate:8.1f} {actor_rate / bare_rate:6.3f} {paired:6.3f}   {shown}")
    best = table[chosen]
    print(f"chosen E = {chosen}: actor {best['actor_env_steps_per_s']:.1f} env steps/s, bare"
          f" {best['bare_env_steps_per_s']:.1f}: ratio {best['ratio']:.3f}  (goal >= 0.7); load now"
          f" {os.getloadavg()[0]:.2f}")  # fmt: skip
    if args.json is not None:
        record = {
            "envs_per_actor": chosen,
            "actor_env_steps_per_s": best["actor_env_steps_per_s"],
            "bare_env_steps_per_s": best["bare_env_steps_per_s"],
            "ratio": best["ratio"],
            "per_envs": {str(n): row for n, row in table.items()},
            "load_average": load,
            "load_average_end": os.getloadavg()[0],
            "date": time.strftime("%Y-%m-%d"),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
            "torch": torch.__version__,
            "task": config.env.task,
            "image_size": config.env.image_size,
            "method": config.learner.method,
            "rounds": args.rounds,
            "window_s": args.window,
            "overrides": overrides,
        }
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
