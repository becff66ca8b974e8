"""Batches/s of trail's prioritized replay sampler against a bare numpy gather, cpprb and TorchRL.

All hold the same `--transitions` transitions: episodes of 200 steps of Jaco observations (one 64x64x3
uint8 `pixels_front` frame + the nine float32 proprio keys of `jaco/*`, 39 floats) and 9-d actions. One
timed batch is:

* trail: `LocalReplay.sampler.sample(batch, constraint_size=0)` (prioritized, alpha 0.6, beta 0.4, 1-step,
  no demos, no constraining sets, no uniform rows for D: `replay.discriminator_rows: prioritized`) +
  `update_priorities` with fresh random priorities;
* ceiling: uniform random transitions gathered with `np.take(..., out=preallocated, mode="clip")` for
  s and s' of every key and the action, from frames stored once per step in numpy arrays; no priorities,
  no weights;
* gather-shm (diagnostic): the ceiling's gather from trail's own shared-memory table, so trail / gather-shm
  is the sampler's cost over the gather it cannot avoid;
* trail-uniD (diagnostic): a second trail sampler over the same table that also draws D's agent rows
  uniformly (`replay.discriminator_rows: uniform`, the learner's default), so trail / trail-uniD is what
  that draw and gather cost;
* cpprb: `PrioritizedReplayBuffer(next_of=<every observation key>)` (next observations share the
  observation memory, cpprb's recommended layout for unstacked frames), `sample(batch)` +
  `update_priorities`, if cpprb imports;
* torchrl: `TensorDictPrioritizedReplayBuffer` over a `LazyTensorStorage` holding the usual transition
  TensorDict (observation keys, action and ``("next", ...)``), `sample()` + `update_priority`, if TorchRL
  and its C++ segment trees load.

cpprb and TorchRL are optional references, not project dependencies: missing ones are skipped with the
reason. Rounds alternate between the implementations (order reversed every other round), after a warm-up;
rates and ratios are of the medians, and the median of adjacent-round ratios is printed too. Memory per
transition is the resident-set growth while filling (storage plus the sampler's index or trees) over the
transitions; trail's and the ceiling's array bytes are printed as well. One observation is 64*64*3 + 4*39
= 12444 bytes.

`--parts` then times trail's parts per batch (µs, wall-clock wrappers around the sampler's functions) in a
loop that alternates trail with gather-shm, so that trail's work runs after a gather as in the timed rounds;
the wrappers add a little to each part. Load averages are printed at the start and the end (in `--json`:
`load_average_start`, `load_average`): the figures are only meaningful on an otherwise idle machine.

    MUJOCO_GL=egl python benchmarks/replay_sample.py [--transitions 100000] [--batch 256] [--rounds 21]
        [--steps 40] [--parts] [--json PATH]
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from trail.replay import LocalReplay, episode_chunks, index, sampler, storage, sum_tree
from trail.replay.sampler import ReplaySampler
from trail.sections import ReplayConfig

PIXELS = "pixels_front"
IMAGE = (64, 64, 3)
PROPRIO = {
    "arm_joint_pos": 6, "arm_joint_vel": 6, "base_force_torque": 6, "wrist_force_torque": 6,
    "finger_joint_pos": 3, "finger_joint_vel": 3, "fingertip_touch": 3, "grip_site_pos": 3, "pinch_site_pos": 3,
}  # fmt: skip
ACTION_DIM = 9
EPISODE_STEPS = 200
ALPHA, BETA = 0.6, 0.4
OBSERVATION_BYTES = int(np.prod(IMAGE)) + 4 * sum(PROPRIO.values())  # 12444


def spaces() -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    observation = {PIXELS: gym.spaces.Box(0, 255, IMAGE, np.uint8)}
    observation.update({k: gym.spaces.Box(-np.inf, np.inf, (n,), np.float32) for k, n in PROPRIO.items()})
    return gym.spaces.Dict(observation), gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)


Episode = tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]  # (T + 1 observations, T actions, T rewards)


def episode_pool(count: int, seed: int) -> list[Episode]:
    """A few random episodes, cycled to fill every buffer (content does not change gather speed)."""
    rng = np.random.default_rng(seed)
    pool = []
    for _ in range(count):
        observations = {PIXELS: rng.integers(0, 256, (EPISODE_STEPS + 1, *IMAGE), dtype=np.uint8)}
        for key, size in PROPRIO.items():
            observations[key] = rng.standard_normal((EPISODE_STEPS + 1, size), dtype=np.float32)
        actions = rng.uniform(-1.0, 1.0, (EPISODE_STEPS, ACTION_DIM)).astype(np.float32)
        pool.append((observations, actions, rng.random(EPISODE_STEPS, dtype=np.float32)))
    return pool


def episodes(pool: list[Episode], count: int) -> Iterator[Episode]:
    return (pool[i % len(pool)] for i in range(count))


def resident_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class Trail:
    """`LocalReplay` (shared-memory storage, prioritized sampler) with one chunk per episode."""

    def __init__(self, pool: list[Episode], count: int, batch: int, priorities: np.ndarray):
        observation_space, action_space = spaces()
        frames = count * (EPISODE_STEPS + 1)
        # The prioritized sampler alone, as the references have it: no separate uniform rows for D.
        config = ReplayConfig(capacity=frames, alpha=ALPHA, beta=BETA, demo_fraction=0.0, n_step=1,
                              discriminator_rows="prioritized")  # fmt: skip
        self.replay = LocalReplay.create(config, observation_space, action_space)
        for i, (observations, actions, rewards) in enumerate(episodes(pool, count)):
            for chunk in episode_chunks(observations, actions, rewards, episode=i):
                self.replay.insert(chunk)
        self.sampler = self.replay.sampler
        self.sampler.refresh()  # builds the index now, so the fill's memory counts it
        assert self.sampler.size == count * EPISODE_STEPS, self.sampler.size
        self.storage_bytes = self.replay.tables["agent"].nbytes
        self.batch, self.priorities, self.calls = batch, priorities, 0

    @classmethod
    def with_uniform_d_rows(cls, trail: Trail) -> Trail:
        """A second sampler over trail's table that also draws D's agent rows uniformly (the learner's default,
        `replay.discriminator_rows: uniform`): what that extra draw and gather cost per batch."""
        config = trail.replay.config.model_copy(update={"discriminator_rows": "uniform"})
        uniform = cls.__new__(cls)
        uniform.replay, uniform.storage_bytes = None, None  # trail's table and memory, counted there
        uniform.sampler = ReplaySampler(config, trail.replay.tables["agent"], discount=0.99)
        uniform.sampler.refresh()
        uniform.batch, uniform.priorities, uniform.calls = trail.batch, trail.priorities, 0
        return uniform

    def __call__(self) -> None:
        sampled = self.sampler.sample(self.batch, constraint_size=0)
        self.sampler.update_priorities(sampled.keys, self.priorities[self.calls % len(self.priorities)])
        self.calls += 1

    def close(self) -> None:
        if self.replay is not None:
            self.replay.close()


def frame_arrays(pool: list[Episode], count: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Every episode's frames (final ones included) stored once, in order, and the action taken from each."""
    observation_space, _ = spaces()
    frames = count * (EPISODE_STEPS + 1)
    arrays = {k: np.empty((frames, *s.shape), s.dtype) for k, s in observation_space.spaces.items()}
    action = np.zeros((frames, ACTION_DIM), np.float32)
    for i, (observations, actions, _) in enumerate(episodes(pool, count)):
        rows = slice(i * (EPISODE_STEPS + 1), (i + 1) * (EPISODE_STEPS + 1))
        for key, values in observations.items():
            arrays[key][rows] = values
        action[rows][:EPISODE_STEPS] = actions
    return arrays, action


class Ceiling:
    """Uniform transitions gathered with `np.take(out=)` into preallocated arrays: no priorities, nothing else.

    The frames are numpy's own arrays (``np.empty``; Linux may back them with transparent huge pages), or, as
    a diagnostic, trail's shared-memory table itself (`Ceiling.of`).
    """

    def __init__(self, arrays: dict[str, np.ndarray], action: np.ndarray, batch: int, seed: int):
        self.arrays, self.action = arrays, action
        self.storage_bytes = sum(a.nbytes for a in arrays.values()) + action.nbytes
        self.out = {k: np.empty((batch, *a.shape[1:]), a.dtype) for k, a in arrays.items()}
        self.out_next = {k: np.empty((batch, *a.shape[1:]), a.dtype) for k, a in arrays.items()}
        self.out_action = np.empty((batch, ACTION_DIM), np.float32)
        self.transitions = len(action) // (EPISODE_STEPS + 1) * EPISODE_STEPS
        self.batch, self.generator = batch, np.random.default_rng(seed)

    @classmethod
    def of(cls, trail: Trail, batch: int, seed: int) -> Ceiling:
        """The same gather straight from trail's shared-memory table (filled in the same episode order)."""
        arrays = trail.replay.tables["agent"].arrays
        observations = {k[len("obs.") :]: v for k, v in arrays.items() if k.startswith("obs.")}
        ceiling = cls(observations, arrays["action"], batch, seed)
        ceiling.storage_bytes = None  # trail's memory, counted there
        return ceiling

    def __call__(self) -> None:
        transitions = self.generator.integers(0, self.transitions, self.batch)
        slots = transitions + transitions // EPISODE_STEPS  # each episode's final frame follows its last step
        following = slots + 1
        for key, source in self.arrays.items():
            np.take(source, slots, axis=0, out=self.out[key], mode="clip")
            np.take(source, following, axis=0, out=self.out_next[key], mode="clip")
        np.take(self.action, slots, axis=0, out=self.out_action, mode="clip")

    def close(self) -> None:
        self.arrays = {}


class Cpprb:
    """cpprb's `PrioritizedReplayBuffer`, next observations sharing memory with observations (`next_of`)."""

    def __init__(self, pool: list[Episode], count: int, batch: int, priorities: np.ndarray):
        import cpprb

        observation_space, _ = spaces()
        env_dict = {k: {"shape": s.shape, "dtype": s.dtype} for k, s in observation_space.spaces.items()}
        env_dict.update({"act": {"shape": ACTION_DIM}, "rew": {}, "done": {}})
        self.buffer = cpprb.PrioritizedReplayBuffer(
            count * EPISODE_STEPS, env_dict, alpha=ALPHA, next_of=tuple(observation_space.spaces)
        )
        done = np.zeros(EPISODE_STEPS, np.float32)
        for observations, actions, rewards in episodes(pool, count):
            values = {k: v[:-1] for k, v in observations.items()}
            values.update({f"next_{k}": v[1:] for k, v in observations.items()})
            self.buffer.add(**values, act=actions, rew=rewards, done=done)
            self.buffer.on_episode_end()  # caches the final next observation before the next episode overwrites it
        assert self.buffer.get_stored_size() == count * EPISODE_STEPS
        self.storage_bytes = None
        self.batch, self.priorities, self.calls = batch, priorities, 0

    def __call__(self) -> None:
        sampled = self.buffer.sample(self.batch, beta=BETA)
        self.buffer.update_priorities(sampled["indexes"], self.priorities[self.calls % len(self.priorities)])
        self.calls += 1

    def close(self) -> None:
        self.buffer = None


class TorchRL:
    """TorchRL's `TensorDictPrioritizedReplayBuffer` over a `LazyTensorStorage` of transition TensorDicts."""

    def __init__(self, pool: list[Episode], count: int, batch: int, priorities: np.ndarray):
        try:
            import torchrl._torchrl  # noqa: F401  the C++ segment trees its prioritized sampler needs
        except ImportError as error:
            if "undefined symbol" not in str(error):
                raise
            raise RuntimeError(
                f"TorchRL's C++ extension does not load with torch {torch.__version__} (undefined symbol: built for"
                " another torch), so its prioritized sampler cannot run"
            ) from error
        from tensordict import TensorDict
        from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer

        self.buffer = TensorDictPrioritizedReplayBuffer(
            alpha=ALPHA, beta=BETA, storage=LazyTensorStorage(count * EPISODE_STEPS), batch_size=batch,
            priority_key="td_error",
        )  # fmt: skip
        done = torch.zeros(EPISODE_STEPS, 1, dtype=torch.bool)
        for observations, actions, rewards in episodes(pool, count):
            values = {k: torch.from_numpy(v[:-1]) for k, v in observations.items()}
            values["action"] = torch.from_numpy(actions)
            following = {k: torch.from_numpy(v[1:]) for k, v in observations.items()}
            following.update(reward=torch.from_numpy(rewards)[:, None], done=done, terminated=done)
            self.buffer.extend(TensorDict({**values, "next": following}, batch_size=[EPISODE_STEPS]))
        assert len(self.buffer) == count * EPISODE_STEPS
        self.storage_bytes = None
        self.priorities = torch.from_numpy(priorities)
        self.calls = 0

    def __call__(self) -> None:
        sampled = self.buffer.sample()
        self.buffer.update_priority(sampled["index"], self.priorities[self.calls % len(self.priorities)])
        self.calls += 1

    def close(self) -> None:
        self.buffer = None


def timed(fn: Callable[[], None], steps: int) -> float:
    """Batches per second of ``fn`` over ``steps`` calls."""
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / (time.perf_counter() - start)


def time_parts(trail: Trail, gather: Ceiling, batches: int) -> dict[str, float]:
    """Microseconds per batch of trail's parts, timed after a gather-shm batch each time (see the module doc)."""
    spent: dict[str, float] = collections.defaultdict(float)
    parts = {
        "refresh (commit log)": (sampler.ReplaySampler, "refresh"),
        "sum tree draw": (sum_tree.SumTree, "draw"),
        "frame gathers (s, s')": (sampler, "_gather"),
        "seqlock reserved()": (storage.EpisodeStorage, "reserved"),
        "priority update (index)": (index.TableIndex, "update"),
        "sum tree update": (sum_tree.SumTree, "update"),
        "sample": (sampler.ReplaySampler, "sample"),
        "update_priorities": (sampler.ReplaySampler, "update_priorities"),
    }
    originals = {name: getattr(owner, attribute) for name, (owner, attribute) in parts.items()}

    def timer(name: str, function: Callable) -> Callable:
        @functools.wraps(function)
        def timed_call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start

        return timed_call

    for name, (owner, attribute) in parts.items():
        setattr(owner, attribute, timer(name, originals[name]))
    try:
        for _ in range(20):
            trail()
            gather()
        spent.clear()
        total = 0.0
        for _ in range(batches):
            start = time.perf_counter()
            trail()
            total += time.perf_counter() - start
            gather()  # trail's next batch starts after a gather, as in the rounds
    finally:
        for name, (owner, attribute) in parts.items():
            setattr(owner, attribute, originals[name])
    per = {name: seconds / batches * 1e6 for name, seconds in spent.items()}
    per["priority update (index)"] -= per["sum tree update"]  # the index's checks, without the tree
    per["sample: the rest (weights, records, actions, Batch)"] = (
        per.pop("sample") - per["refresh (commit log)"] - per["sum tree draw"] - per["frame gathers (s, s')"]
        - per["seqlock reserved()"]
    )  # fmt: skip
    per["update_priorities: the rest"] = (
        per.pop("update_priorities") - per["priority update (index)"] - per["sum tree update"]
    )
    per["trail's whole batch (sample + update_priorities)"] = total / batches * 1e6
    return per


def versions() -> dict[str, str]:
    found = {"numpy": np.__version__, "torch": torch.__version__}
    for name in ("cpprb", "torchrl", "tensordict"):
        try:
            from importlib.metadata import version

            found[name] = version(name)
        except Exception:  # not installed
            pass
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=100_000)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=21, help="timed rounds; medians are reported")
    parser.add_argument("--steps", type=int, default=40, help="batches per implementation per round")
    parser.add_argument("--warmup", type=int, default=20, help="untimed batches per implementation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--parts", action="store_true", help="then time trail's parts per batch")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if args.transitions % EPISODE_STEPS:
        parser.error(f"--transitions must be a multiple of the episode length, {EPISODE_STEPS}")
    count = args.transitions // EPISODE_STEPS
    load_start = os.getloadavg()
    print(f"load average at the start {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f} (1, 5, 15 min)")

    pool = episode_pool(8, args.seed)
    priorities = np.random.default_rng(args.seed + 1).random((64, args.batch))
    loops: dict[str, Trail | Ceiling | Cpprb | TorchRL] = {}
    builders: dict[str, Callable[[], Trail | Ceiling | Cpprb | TorchRL]] = {
        "trail": lambda: Trail(pool, count, args.batch, priorities),
        "ceiling": lambda: Ceiling(*frame_arrays(pool, count), args.batch, args.seed),
        "gather-shm": lambda: Ceiling.of(loops["trail"], args.batch, args.seed),
        "trail-uniD": lambda: Trail.with_uniform_d_rows(loops["trail"]),
        "cpprb": lambda: Cpprb(pool, count, args.batch, priorities),
        "torchrl": lambda: TorchRL(pool, count, args.batch, priorities),
    }
    skipped: dict[str, str] = {}
    memory: dict[str, dict[str, float]] = {}  # bytes per transition: "resident" growth, "arrays" where known
    for name, build in builders.items():
        before = resident_bytes()
        try:
            loops[name] = build()
        except Exception as error:  # cpprb and TorchRL are optional references
            skipped[name] = f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
            continue
        if name not in ("gather-shm", "trail-uniD"):  # they read trail's table
            memory[name] = {"resident": (resident_bytes() - before) / args.transitions}
        if loops[name].storage_bytes is not None:
            memory[name]["arrays"] = loops[name].storage_bytes / args.transitions

    for loop in loops.values():
        timed(loop, args.warmup)
    rounds: dict[str, list[float]] = {name: [] for name in loops}
    for r in range(args.rounds):
        for name in list(loops) if r % 2 == 0 else list(reversed(loops)):  # no loop always follows the same one
            rounds[name].append(timed(loops[name], args.steps))
    rates = {name: statistics.median(values) for name, values in rounds.items()}

    load = os.getloadavg()
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f}"
        f" {load[2]:.2f} (1, 5, 15 min; {load_start[0]:.2f} at the start)"
    )
    print(", ".join(f"{k} {v}" for k, v in versions().items()))
    tuning = " ".join(f"{k}={v}" for k, v in sorted(os.environ.items()) if k.startswith("MALLOC_"))
    print(f"glibc malloc: {tuning or 'defaults'} (cpprb allocates its batch anew each sample, so this moves it)")
    print(
        f"{args.transitions} transitions ({count} episodes x {EPISODE_STEPS}), {PIXELS} {IMAGE} uint8 +"
        f" {sum(PROPRIO.values())} proprio floats ({OBSERVATION_BYTES} B/observation), action {ACTION_DIM};"
        f" batch {args.batch}; {args.rounds} rounds x {args.steps} batches"
    )
    print(f"{'':<11}{'batches/s':>10}{'ms/batch':>10}{'transitions/s':>15}{'B/transition':>14}{'/ obs':>7}  per round")
    for name in loops:
        spread = ", ".join(f"{rate:.0f}" for rate in rounds[name])
        per = memory.get(name, {}).get("resident")
        held = f"{per:14.0f}{per / OBSERVATION_BYTES:7.3f}" if per is not None else f"{'(trail)':>14}{'':7}"
        print(
            f"{name:<11}{rates[name]:10.1f}{1000 / rates[name]:10.3f}{rates[name] * args.batch:15.0f}{held}  {spread}"
        )
    for name, reason in skipped.items():
        print(f"{name:<11}skipped: {reason}")
    for name, per in memory.items():
        if "arrays" in per:
            arrays = per["arrays"]
            print(f"{name} array bytes / transition = {arrays:.0f} ({arrays / OBSERVATION_BYTES:.4f} observations)")

    ratios: dict[str, float] = {}
    goals = {"ceiling": 0.75, "cpprb": 1.05, "torchrl": 3.0, "gather-shm": None, "trail-uniD": None}
    for name, goal in goals.items():
        if "trail" not in rates or name not in rates:
            continue
        ratio = rates["trail"] / rates[name]
        paired = statistics.median(t / o for t, o in zip(rounds["trail"], rounds[name], strict=True))
        ratios[f"trail/{name}"], ratios[f"trail/{name} paired"] = ratio, paired
        diagnostics = {"gather-shm": "the sampler's own cost over its gather", "trail-uniD": "D's uniform rows' cost"}
        note = f"goal >= {goal}" if goal is not None else f"diagnostic: {diagnostics[name]}"
        print(f"ratio trail / {name:<10} = {ratio:.3f}  ({paired:.3f} median of adjacent-round ratios; {note})")
    for name, per in memory.items():
        ratios[f"{name} memory/obs"] = per["resident"] / OBSERVATION_BYTES
    if "trail" in memory:
        ratios["trail storage/obs"] = memory["trail"]["arrays"] / OBSERVATION_BYTES
        print(
            f"trail memory per transition / one observation = {ratios['trail storage/obs']:.4f} (shared table),"
            f" {ratios['trail memory/obs']:.4f} (resident, with the sampler's index)  (goal <= 1.05)"
        )
    parts: dict[str, float] = {}
    if args.parts and "trail" in loops and "gather-shm" in loops:
        parts = time_parts(loops["trail"], loops["gather-shm"], 20 * args.steps)
        print("trail's parts, µs per batch (wrapped; each timed after a gather-shm batch):")
        for name, micros in parts.items():
            print(f"  {name:<52}{micros:8.1f}")
    if args.json is not None:
        record = {
            "transitions": args.transitions,
            "batch": args.batch,
            "versions": versions(),
            "load_average": load[0],
            "load_average_start": load_start[0],
            "malloc_env": {k: v for k, v in os.environ.items() if k.startswith("MALLOC_")},
            "batches_per_s": rates,
            "transitions_per_s": {name: rate * args.batch for name, rate in rates.items()},
            "rounds": rounds,
            "bytes_per_transition": memory,
            "observation_bytes": OBSERVATION_BYTES,
            "ratios": ratios,
            "skipped": skipped,
            "parts_us": parts,
        }
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    for loop in loops.values():
        loop.close()


if __name__ == "__main__":
    main()
