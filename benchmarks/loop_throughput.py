"""Env steps/s of 1 vs 2 actor processes, and learner updates/s of the loop with 2 actors vs bare Learner.step.

Pixel `jaco/lift` (64x64 `front` camera by default), the trail method and its actors (policy, noise, AES),
each stepping `actor.envs_per_actor` envs with batched forwards (`--set actor.envs_per_actor=E`).

* actors: two `spawn`ed actor processes (`torch.set_num_threads(1)`, like `actor_process`) on one unthrottled
  replay, parameters published once, no learner sampling. After the first parameter sync and a warm-up, each
  round the main process gives the actors that take part one absolute window on the system-wide monotonic
  clock; each runs `Actor.run(None, should_stop=<window over>)` and reports its steps and times. A round's
  rate is the sum of steps over the wall span of the overlapped runs (first start to last return). Rounds
  go 1, 2, 2, 1, 1, ... actors in the same processes (the idle one blocks on a queue); medians, and the median
  of the ratios of adjacent rounds. Each actor also times its policy (`act`), AES (`score`), env and insert
  (ms per env step).
* learner: a rate-limited replay (`rate_limit_batch=learner.batch_size`) with expert demos, two
  `actor_process`es, `LearnerLoop.step` in this process, for each `--spi` (samples_per_insert). Rounds of
  `--steps` updates alternate with rounds of bare `Learner.step` on one batch sampled from the same replay,
  the actors frozen by SIGSTOP meanwhile (no CPU; those rounds touch no shared lock); medians. min_size is
  500: at 200, a 50-step chunk at samples_per_insert 32 does not fit the limiter's slack and the loop stalls.

    [OMP_WAIT_POLICY=passive] python benchmarks/loop_throughput.py [--image-size 64] [--spi 32 1] [--set K=V]
        [--skip-learner] [--json FILE]

`--json` writes `one_actor`, `two_actors` (env steps/s), `scaling_ratio` (two / one), `load_average` (at the
start), the paired ratio, `envs_per_actor`, the per-actor splits and the learner figures.

With `--backend ray` it instead times whole `trail-launch` runs on the Ray backend against the local one
(`backend_compare.py`):

    python benchmarks/loop_throughput.py --backend ray [--runs 2] [--actors 2] [--set K=V]
"""

from __future__ import annotations

import argparse
import copy
import json
import multiprocessing
import os
import platform
import signal
import statistics
import time
from pathlib import Path
from typing import Any

import torch

from trail.actors.actor import Actor, actor_process, env_seeds
from trail.config import Config, constraint_set_size, load_config
from trail.demos.record import record
from trail.envs import env_from_config
from trail.learner.learner import Learner
from trail.learner.loop import LearnerLoop
from trail.params import SharedParameters
from trail.replay.client import LocalReplay

DEFAULTS = ("learner.batch_size=64", "replay.min_size=500", "replay.capacity=20000")
PARTS = ("act", "score", "env", "insert")


def clock(obj: Any, name: str, totals: dict[str, float], part: str) -> None:
    """Replace ``obj.name`` by a wrapper that adds its wall time to ``totals[part]``."""
    fn = getattr(obj, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[part] += time.perf_counter() - start

    setattr(obj, name, timed)


def timed_actor(config: Config, actor_id: int, replay_handle: Any, params_handle: Any, seed: int, warmup: int,
                commands: Any, results: Any) -> None:  # fmt: skip
    """An actor process that runs `Actor.run` in the windows it is given: (start, end) monotonic times, None: exit."""
    torch.set_num_threads(1)
    replay, params = LocalReplay.connect(replay_handle), SharedParameters.connect(params_handle)
    envs = [env_from_config(config.env, seed=s) for s in env_seeds(seed, config.actor.envs_per_actor)]
    try:
        actor = Actor(config, actor_id, envs, replay, params, seed)
        actor.sync(wait=True)
        actor.run(warmup * len(envs))
        parts = dict.fromkeys(PARTS, 0.0)
        networks = actor.networks
        timed = [(networks, "act_batch", "act"), (networks, "score_batch", "score"), (replay, "insert", "insert")]
        timed += [(env, method, "env") for env in envs for method in ("step", "reset")]
        for obj, name, part in timed:
            clock(obj, name, parts, part)
        results.put(None)  # ready
        while (command := commands.get()) is not None:
            start_at, end_at = command
            time.sleep(max(0.0, start_at - time.monotonic()))
            before, spent, steps = dict(parts), time.process_time(), actor.stats.actor_steps
            start = time.monotonic()
            actor.run(None, lambda end_at=end_at: time.monotonic() >= end_at)
            end = time.monotonic()
            results.put({"actor": actor_id, "steps": actor.stats.actor_steps - steps, "start": start, "end": end,
                         "wall": end - start,
                         "cpu": time.process_time() - spent, **{k: parts[k] - before[k] for k in PARTS}})  # fmt: skip
    finally:
        for env in envs:
            env.close()
        replay.close()
        params.close()


def actor_rounds(config: Config, spaces: tuple[Any, Any], template: dict[str, Any], args: argparse.Namespace):
    """[rows of each round, in order]: rounds 1, 2, 2, 1, 1, 2, ... actors, from two processes, unthrottled replay."""
    context = multiprocessing.get_context("spawn")
    replay = LocalReplay.create(config.replay, *spaces, discount=config.learner.discount, seed=args.seed)
    params = SharedParameters.create(template)
    processes: list[Any] = []
    try:
        params.publish(template)  # once: the learner stays idle
        results, commands = context.Queue(), [context.Queue() for _ in range(2)]
        handles = (replay.handle, params.handle)
        processes = [
            context.Process(
                target=timed_actor,
                args=(config, i, *handles, args.seed + 1 + i, args.warmup, commands[i], results),
                daemon=True,
            )
            for i in range(2)
        ]
        for process in processes:
            process.start()
        for _ in processes:
            results.get(timeout=300)
        rounds: list[list[dict[str, Any]]] = []
        for r in range(args.rounds):
            actors = 1 + (r % 4 in (1, 2))  # neither count always goes first; rounds 2k, 2k+1 are a pair
            start = time.monotonic() + 0.2
            for queue in commands[:actors]:
                queue.put((start, start + args.window))
            rounds.append([results.get(timeout=args.window + 120) for _ in range(actors)])
        for queue in commands:
            queue.put(None)
        for process in processes:
            process.join(60)
        return rounds
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
                process.join()
        params.close()
        replay.close()


def total_rate(rows: list[dict[str, Any]]) -> float:
    """Env steps/s of one round: all actors' steps over the wall span of their overlapped runs."""
    return sum(row["steps"] for row in rows) / (max(row["end"] for row in rows) - min(row["start"] for row in rows))


def print_actors(rounds: list[list[dict[str, Any]]]) -> dict[str, Any]:
    """Print the actor figures; return them for `--json`."""
    by_count = {n: [rows for rows in rounds if len(rows) == n] for n in (1, 2)}
    rates = {n: statistics.median(total_rate(rows) for rows in by_count[n]) for n in (1, 2)}
    cores, per_cpu, splits = {}, {}, {}  # CPU the actors got (cores), env steps per actor CPU-second, ms/step
    for n in (1, 2):
        spread = ", ".join(f"{total_rate(rows):.1f}" for rows in by_count[n])
        print(f"{n} actor{'s' if n > 1 else ' '}  {rates[n]:7.1f} env steps/s   rounds: {spread}")
        for actor in range(n):
            rows = [row for rows in by_count[n] for row in rows if row["actor"] == actor]
            steps, wall, cpu = (sum(r[k] for r in rows) for k in ("steps", "wall", "cpu"))
            parts = {k: sum(r[k] for r in rows) * 1e3 / steps for k in PARTS}
            shown = " ".join(f"{k} {v:.2f}" for k, v in parts.items())
            other = wall * 1e3 / steps - sum(parts.values())
            splits[f"{n}/{actor}"] = {**parts, "other": other, "steps_per_s": steps / wall}
            print(f"    actor {actor}: {steps / wall:6.1f} steps/s, {wall * 1e3 / steps:.2f} ms/step ({shown},"
                  f" other {other:.2f}), {steps / cpu:.1f} steps/cpu-s, cpu/wall {cpu / wall:.2f}")  # fmt: skip
        rows = [row for rows in by_count[n] for row in rows]
        cpu = sum(r["cpu"] for r in rows)
        cores[n] = cpu / sum(r["wall"] for r in rows) * n
        per_cpu[n] = sum(r["steps"] for r in rows) / cpu
    pairs = zip(rounds[0::2], rounds[1::2], strict=False)
    paired = statistics.median(total_rate(b) / total_rate(a) if len(b) == 2 else total_rate(a) / total_rate(b)
                               for a, b in pairs)  # fmt: skip
    print(f"ratio 2 actors / 1 actor = {rates[2] / rates[1]:.3f} ({paired:.3f} median of adjacent-round ratios)"
          "  (goal >= 1.7)")  # fmt: skip
    print(f"  the actors got {cores[1]:.2f} core alone, {cores[2]:.2f} together; steps per actor CPU-second"
          f" {per_cpu[1]:.1f} alone, {per_cpu[2]:.1f} together: 2 x {per_cpu[2] / per_cpu[1]:.3f} ="
          f" {2 * per_cpu[2] / per_cpu[1]:.2f} with a free core each")  # fmt: skip
    spreads = {str(n): [total_rate(rows) for rows in by_count[n]] for n in (1, 2)}
    return {"one_actor": rates[1], "two_actors": rates[2], "scaling_ratio": rates[2] / rates[1],
            "paired_scaling_ratio": paired, "rounds": spreads, "cores": cores, "steps_per_cpu_s": per_cpu,
            "ms_per_env_step": splits}  # fmt: skip


def learner_rounds(config: Config, learner: Learner, spaces: tuple[Any, Any], demos: list[Any],
                   args: argparse.Namespace) -> dict[str, float]:  # fmt: skip
    """LearnerLoop.step with two rate-limited actor processes, alternated with bare Learner.step (actors frozen)."""
    context = multiprocessing.get_context("spawn")
    batch_size, timeout = config.learner.batch_size, args.timeout
    replay = LocalReplay.create(config.replay, *spaces, discount=config.learner.discount, seed=args.seed,
                                rate_limit_batch=batch_size)  # fmt: skip
    params, processes, stop, frozen = None, [], context.Event(), False

    def freeze(on: bool) -> None:  # SIGSTOP: the actors take no CPU at all (bare rounds touch no shared lock)
        nonlocal frozen
        for process in processes:
            os.kill(process.pid, signal.SIGSTOP if on else signal.SIGCONT)
        frozen = on

    try:
        replay.add_demonstrations(demos)
        params = SharedParameters.create(learner.export_params())
        loop = LearnerLoop(config, learner, replay, params)
        loop.publish()
        waited = {"sample": 0.0}
        clock(replay, "sample", waited, "sample")
        results = context.Queue()
        handles = (replay.handle, params.handle)
        processes = [
            context.Process(
                target=actor_process, args=(config, i, *handles, None, args.seed + 1 + i, results, stop), daemon=True
            )
            for i in range(2)
        ]
        begun = time.monotonic()
        for process in processes:
            process.start()
        for _ in range(args.warmup_updates):  # the first waits for min_size inserts
            loop.step(timeout)
        print(f"  first {args.warmup_updates} updates after {time.monotonic() - begun:.1f} s (spawn, min_size fill)")
        batch = copy.deepcopy(replay.sampler.sample(batch_size, constraint_set_size(config)).batch)
        storage, rates, totals = (
            replay.tables["agent"],
            {"loop": [], "bare": []},
            dict.fromkeys(("span", "inserted", "sampled", "sample"), 0.0),
        )
        for r in range(args.rounds_learner):
            for name in ("loop", "bare") if r % 2 == 0 else ("bare", "loop"):
                freeze(name == "bare")
                traffic, waited["sample"], start = storage.traffic(), 0.0, time.perf_counter()
                for _ in range(args.steps):
                    if name == "loop":
                        loop.step(timeout)
                    else:
                        learner.step(batch)
                span = time.perf_counter() - start
                rates[name].append(args.steps / span)
                if name == "loop":
                    inserted, sampled = (now - then for now, then in zip(storage.traffic(), traffic, strict=True))
                    for key, value in zip(totals, (span, inserted, sampled, waited["sample"]), strict=True):
                        totals[key] += value
        freeze(False)
        stop.set()
        rows = [results.get(timeout=120) for _ in processes]
    finally:
        if frozen:
            freeze(False)
        stop.set()
        for process in processes:
            process.join(30)
            if process.is_alive():
                process.terminate()
                process.join()
        if params is not None:
            params.close()
        replay.close()
    rate, bare = statistics.median(rates["loop"]), statistics.median(rates["bare"])
    paired = statistics.median(a / b for a, b in zip(rates["loop"], rates["bare"], strict=True))
    for name, label in (("loop", "LearnerLoop.step, 2 actors"), ("bare", "Learner.step, bare, actors frozen")):
        spread = ", ".join(f"{x:.3f}" for x in rates[name])
        print(f"  {label:<34} {statistics.median(rates[name]):7.3f} updates/s   rounds: {spread}")
    print(f"  loop: {totals['sample'] / totals['span']:.1%} of its time in replay.sample (rate-limiter waits included),"
          f" env steps/s (inserted) {totals['inserted'] / totals['span']:.1f}, sampled agent rows / inserted "
          + (f"{totals['sampled'] / totals['inserted']:.1f}" if totals["inserted"] else "n/a (none inserted)")
          + f"; actors' steps in all {[row['actor_steps'] for row in rows]}")  # fmt: skip
    print(f"  ratio loop with 2 actors / bare = {rate / bare:.3f} ({paired:.3f} median of adjacent-round ratios)")
    return {"loop_updates_per_s": rate, "bare_updates_per_s": bare, "ratio": rate / bare, "paired_ratio": paired}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=16, help="actor rounds, alternating 1 and 2 actors")
    parser.add_argument("--window", type=float, default=2.5, help="seconds per actor round")
    parser.add_argument("--warmup", type=int, default=100, help="env steps per actor before the first round")
    parser.add_argument("--rounds-learner", type=int, default=4, help="alternating loop / bare")
    parser.add_argument("--steps", type=int, default=2, help="learner updates per learner round")
    parser.add_argument("--warmup-updates", type=int, default=3)
    parser.add_argument("--spi", type=float, nargs="+", default=[32.0, 1.0], help="replay.samples_per_insert values")
    parser.add_argument("--demos", type=int, default=2, help="scripted-expert demo episodes")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds a learner step may wait for data")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="ray: whole runs of both backends compared (--runs each, --actors)")  # fmt: skip
    parser.add_argument("--runs", type=int, default=2, help="--backend ray: runs per backend, alternating")
    parser.add_argument("--actors", type=int, default=2, help="--backend ray: actors per run")
    parser.add_argument("--skip-learner", action="store_true", help="time the actors only")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if args.backend == "ray":
        from backend_compare import compare  # this directory is on sys.path when the script runs

        compare(args.runs, args.actors, args.overrides)
        return

    load = os.getloadavg()[0]
    overrides = [*DEFAULTS, f"env.image_size={args.image_size}", *args.overrides]
    config = load_config(None, overrides)
    env = env_from_config(config.env, seed=args.seed)
    spaces = (env.observation_space, env.action_space)
    env.close()
    learner = Learner(config, *spaces)
    cfg = config.learner
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load {load:.2f}, torch"
        f" {torch.__version__} ({torch.get_num_threads()} threads here, 1 per actor), device {learner.device},"
        f" OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}"
    )
    print(
        f"{config.env.task} {config.env.image_size}x{config.env.image_size}, method {cfg.method},"
        f" batch {cfg.batch_size}, AES {config.actor.early_stopping}, {config.actor.envs_per_actor} env(s) per actor;"
        f" overrides {' '.join(overrides)}"
    )
    figures: dict[str, Any] = print_actors(actor_rounds(config, spaces, learner.export_params(), args))
    figures.update(load_average=load, envs_per_actor=config.actor.envs_per_actor, overrides=overrides,
                  date=time.strftime("%Y-%m-%d"), machine=f"{platform.processor() or platform.machine()},"
                  f" {os.cpu_count()} CPUs", torch=torch.__version__, window_s=args.window, learner={})  # fmt: skip
    spis = [] if args.skip_learner else args.spi
    variant = {"image_size": config.env.image_size, "episode_length": config.env.episode_length, **config.env.variant}
    demos = record(config.env.task, args.demos, seed=args.seed, variant=variant).episodes if spis else []
    for spi in spis:
        print(f"learner with 2 actors, samples_per_insert {spi:g}, min_size {config.replay.min_size}:")
        spi_config = load_config(None, [*overrides, f"replay.samples_per_insert={spi}"])
        figures["learner"][f"{spi:g}"] = learner_rounds(spi_config, learner, spaces, demos, args)
    figures["load_average_end"] = os.getloadavg()[0]
    print(f"load {figures['load_average_end']:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
