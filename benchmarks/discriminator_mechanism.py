"""Does D learn the task or the body colour? D alone, trained online against a scripted agent that improves.

The setting is features or 24x24 pixels of `jaco/reach`, with the expert in one body colour and the agent in
another (the `appearance` variant); in features D sees [prop_offsets, body_appearance]. The agent stand-in
acts with the scripted expert's action x alpha plus N(0, 0.3) noise, alpha ramping 0 -> 0.9 over training;
its episodes are cut by actor early stopping scored with the D being trained (or run in full without AES).
D trains with the learner's own update (trail.learner.discriminator) and the config's D, loss and batch
sizes. Agent episodes do not depend on D, so each one is rolled out in full beforehand and AES cuts it
online, exactly where an actor would have stopped it.

Per arm and seed it reports D on held-out late demo frames (t >= 25) as recorded and replayed in the agent's
body (same reset seed and actions, other colour) and their ratio; the Spearman rank correlation of the
agent-body reward softplus(logit) with minus the distance to the target over whole replays; and, for TRAIL,
the constraint's mean logit gap and active share over the last quarter of training.

Mode `diagnostic` is the screen of issue 40: the features diagnostic's D as the loop trains it
(configs/experiments/diagnostic_features.yaml): N = 5 demonstrations, 40,000 D updates at the loop's batches
(64 demo + 192 agent rows, constraining sets of 64), K = 2, its reliance probed on training and on held-out
demonstrations at fixed update counts. `--fixes` applies the fidelity fixes of issue 40 (random-policy sets
paired: the same reset seeds and actions in both bodies; early constraining frames kept out of D's ordinary
rows); without it the screen trains D as the archived loop runs did.

Usage: python benchmarks/discriminator_mechanism.py [--modes features pixels diagnostic] [--seeds 3] [--json FILE]
       [--arms gail trail_random ...] [--set discriminator.constraint_loss=reversed ...] [--fixes]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import pickle
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from scipy.stats import spearmanr

from trail.actors.early_stopping import AdaptiveEarlyStopping
from trail.agent.losses import imitation_reward
from trail.agent.networks import discriminator_from_config
from trail.config import Config, demo_rows, validate_config
from trail.learner.discriminator import discriminator_step
from trail.tasks import make
from trail.tasks.experts import scripted_expert

TASK = "jaco/reach"
EPISODE_LENGTH = 50
TOLERANCE = 0.02  # jaco/reach succeeds within 2 cm of the target
LATE = 25  # probe frames t >= LATE: the expert has reached the target (it first succeeds at ~step 16)
ALPHA_MAX, AGENT_NOISE = 0.9, 0.3
TRAIN_DEMOS, HOLDOUT_DEMOS, RANDOM_EPISODES = 20, 10, 10
BRANCHES, BRANCH_LENGTH = 50, 10  # the config's replay.branches and replay.branch_length defaults
MODES: dict[str, dict[str, Any]] = {
    # rounds: agent episodes (one per round); updates: D steps after each; demos / holdout: expert episodes;
    # probes: the D update counts after which the reliance ratio is also recorded (the run's end always is)
    "features": {"keys": ("prop_offsets", "body_appearance"), "rounds": 200, "updates": 10},
    "pixels": {"keys": ("pixels_front",), "rounds": 100, "updates": 10},
    # The features diagnostic's loop, D alone: about as many agent episodes as its 40k learner steps saw.
    "diagnostic": {
        "keys": ("prop_offsets", "body_appearance"),
        "rounds": 4000,
        "updates": 10,
        "demos": 5,
        "holdout": 25,
        "probes": (2000, 5000, 10000, 20000),
    },
}
MODE_CONFIG: dict[str, dict[str, Any]] = {
    "features": {
        "env": {"observation": "features"},
        "discriminator": {"feature_keys": ["prop_offsets", "body_appearance"]},
    },
    "diagnostic": {
        "env": {"observation": "features"},
        "discriminator": {"feature_keys": ["prop_offsets", "body_appearance"]},
    },
    # Half the default batches (32 demo + 96 agent rows, constraining sets of 32) keep the grid in budget.
    "pixels": {
        "discriminator": {"input_size": 24, "encoder_channels": [8, 16, 16]},
        "learner": {"batch_size": 128},
        "replay": {"constraint_batch_size": 32},
    },
}
# arm -> (method, constraint source or None, early frames K, actor early stopping)
ARMS: dict[str, tuple[str, str | None, int, bool]] = {
    "gail": ("gail", None, 0, False),
    "gail_aes": ("gail", None, 0, True),
    "trail_early_k2": ("trail", "early", 2, True),
    "trail_early_k10": ("trail", "early", 10, True),
    "trail_random": ("trail", "random", 0, True),
    "trail_branches": ("trail", "branches", 0, True),  # issue 40's C2: random branches from demo states
    "trail_early_k2_no_aes": ("trail", "early", 2, False),
    "trail_early_k10_no_aes": ("trail", "early", 10, False),
    "trail_random_no_aes": ("trail", "random", 0, False),
}
# What the issue claims, for the benchmark to confirm or refute: (arm, figure, comparison, threshold).
CLAIMS: list[tuple[str, str, str, float]] = [
    ("trail_random", "ratio", ">=", 0.5),
    ("trail_random", "rank_correlation", ">=", 0.8),
    ("trail_random", "approach_rank_correlation", ">=", 0.8),
    ("gail", "ratio", "<=", 0.05),
    ("gail_aes", "ratio", "<=", 0.05),
    # "Without AES, all collapse": D scores the expert's late frames in the agent's body at under a tenth.
    *((f"{arm}_no_aes", "ratio", "<=", 0.1) for arm in ("trail_early_k2", "trail_early_k10", "trail_random")),
]


@dataclasses.dataclass
class Episode:
    frames: dict[str, np.ndarray]  # D's keys, [T + 1, ...] from the reset observation on
    distance: np.ndarray  # [T + 1] pinch site to target, metres
    actions: np.ndarray  # [T, action_dim]
    seed: int


@dataclasses.dataclass
class SeedData:
    demos: list[Episode]  # expert body, training
    demos_agent_body: list[Episode]  # the training demos' seeds and actions replayed in the agent's body
    holdout: list[Episode]  # expert body, held out
    holdout_agent_body: list[Episode]  # the holdout's seeds and actions replayed in the agent's body
    agent: list[Episode]  # agent body, alpha ramping over the list
    random_expert: list[Episode]  # uniform random actions, expert body (twins of random_agent with `paired`)
    random_agent: list[Episode]  # uniform random actions, agent body
    branch_expert: list[Episode]  # BRANCH_LENGTH random steps from a demo state at a uniform time, expert body
    branch_agent: list[Episode]  # the same states and actions in the agent's body


def _profile(mode: str) -> tuple[int, int]:
    """Training and held-out demonstrations of a mode."""
    spec = MODES[mode]
    return spec.get("demos", TRAIN_DEMOS), spec.get("holdout", HOLDOUT_DEMOS)


def environment(mode: str, appearance: str) -> gym.Env:
    size = {"image_size": 24} if mode == "pixels" else {}
    observation = "pixels" if mode == "pixels" else "features"  # the diagnostic mode is on features
    return make(TASK, observation=observation, appearance=appearance, episode_length=EPISODE_LENGTH, **size)


def rollout(env: gym.Env, seed: int, policy: Callable[[dict], np.ndarray], keys: tuple[str, ...]) -> Episode:
    """One full-length episode; `policy` maps the observation to an action."""
    base = env.unwrapped
    observation, _ = env.reset(seed=seed)
    observations, distances, actions = [observation], [], []

    def distance() -> float:
        tcp, _ = base.workspace.tcp_pose(base.model, base.data)
        return float(np.linalg.norm(base.prop_view("target").pos - tcp))

    distances.append(distance())
    done = False
    while not done:
        action = np.clip(policy(observation), -1.0, 1.0).astype(np.float32)
        observation, _, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        distances.append(distance())
        actions.append(action)
        done = terminated or truncated
    frames = {key: np.stack([o[key] for o in observations]) for key in keys}
    return Episode(frames, np.asarray(distances, np.float32), np.stack(actions), seed)


def seed_data(mode: str, seed: int, paired: bool = False) -> SeedData:
    """Every episode one seed's arms train and probe on (independent of D, so shared by all arms). `paired`:
    the random-policy sets are twins (the same reset seeds and actions in both bodies), as the loop's are since
    issue 40; otherwise the expert-body ones start from the demonstrations' reset seeds, as they did before."""
    keys = MODES[mode]["keys"]
    expert_env, agent_env = environment(mode, "expert"), environment(mode, "agent")
    rng = np.random.default_rng(seed)
    base = 10_000 * (seed + 1)
    train, held_out = _profile(mode)
    demo_seeds = range(base, base + train)
    holdout_seeds = range(base + 1000, base + 1000 + held_out)

    def expert(env: gym.Env, episode_seed: int) -> Episode:
        return rollout(env, episode_seed, scripted_expert(env, seed=episode_seed), keys)

    def replay(actions: np.ndarray) -> Callable[[dict], np.ndarray]:
        steps = iter(actions)
        return lambda _observation: next(steps)

    def agent(episode_seed: int, alpha: float) -> Episode:
        policy = scripted_expert(agent_env, seed=episode_seed, noise=0.0)

        def act(observation: dict) -> np.ndarray:
            action = alpha * policy(observation)
            return action + rng.normal(0.0, AGENT_NOISE, action.shape)

        return rollout(agent_env, episode_seed, act, keys)

    def uniform(_observation: dict) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, agent_env.action_space.shape)

    demos = [expert(expert_env, s) for s in demo_seeds]
    holdout = [expert(expert_env, s) for s in holdout_seeds]
    rounds = MODES[mode]["rounds"]
    # In the order the draws were always made, so the features and pixels modes keep their episodes.
    holdout_agent_body = [rollout(agent_env, e.seed, replay(e.actions), keys) for e in holdout]
    agents = [agent(base + 2000 + r, ALPHA_MAX * r / (rounds - 1)) for r in range(rounds)]
    if paired:  # each expert-body episode the twin of an agent-body one: its reset seed and its actions
        random_agent = [rollout(agent_env, base + 3000 + i, uniform, keys) for i in range(RANDOM_EPISODES)]
        random_expert = [rollout(expert_env, e.seed, replay(e.actions), keys) for e in random_agent]
    else:
        cycled = [demo_seeds[i % len(demo_seeds)] for i in range(RANDOM_EPISODES)]  # seeded_from the demos
        random_expert = [rollout(expert_env, s, uniform, keys) for s in cycled]
        random_agent = [rollout(agent_env, base + 3000 + i, uniform, keys) for i in range(RANDOM_EPISODES)]
    branches = np.random.default_rng(seed + 104_729)  # a stream of its own: the other draws stay as they were
    branch_expert, branch_agent = [], []
    for _ in range(BRANCHES):  # a demo state at a uniform time t, then the same random actions in both bodies
        demo = demos[int(branches.integers(len(demos)))]
        t = int(branches.integers(len(demo.actions)))
        steps = np.zeros_like(demo.actions)  # the rest of the episode after the branch is not kept
        steps[:t] = demo.actions[:t]
        steps[t : t + BRANCH_LENGTH] = branches.uniform(-1.0, 1.0, steps[t : t + BRANCH_LENGTH].shape)
        for env, out in ((expert_env, branch_expert), (agent_env, branch_agent)):
            whole = rollout(env, demo.seed, replay(steps), keys)
            kept = slice(t, t + BRANCH_LENGTH + 1)
            out.append(Episode({k: v[kept] for k, v in whole.frames.items()}, whole.distance[kept],
                               whole.actions[t : t + BRANCH_LENGTH], demo.seed))  # fmt: skip
    data = SeedData(
        demos=demos,
        demos_agent_body=[rollout(agent_env, e.seed, replay(e.actions), keys) for e in demos],
        holdout=holdout,
        holdout_agent_body=holdout_agent_body,
        agent=agents,
        random_expert=random_expert,
        random_agent=random_agent,
        branch_expert=branch_expert,
        branch_agent=branch_agent,
    )
    expert_env.close()
    agent_env.close()
    return data


def arm_config(mode: str, arm: str, overrides: dict[str, Any]) -> Config:
    method, source, frames, _ = ARMS[arm]
    data: dict[str, Any] = {"learner": {"method": method, "device": "cpu"}, "env": {"episode_length": EPISODE_LENGTH}}
    if source is not None:
        data["replay"] = {"constraint_source": source, **({"constraint_frames": frames} if frames else {})}
    for layer in (MODE_CONFIG[mode], overrides):
        for section, values in layer.items():
            data[section] = {**data.get(section, {}), **values}
    return validate_config(data)


def _stack(episodes: list[Episode], stop: int | None = None) -> dict[str, np.ndarray]:
    return {key: np.concatenate([e.frames[key][:stop] for e in episodes]) for key in episodes[0].frames}


def _rows(frames: dict[str, np.ndarray], count: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    index = rng.integers(0, len(next(iter(frames.values()))), count)
    return {key: torch.as_tensor(value[index]) for key, value in frames.items()}


class _Pool:
    """Frames appended episode by episode, sampled uniformly (the agent's replay as D sees it)."""

    def __init__(self) -> None:
        self.parts: list[dict[str, np.ndarray]] = []
        self.frames: dict[str, np.ndarray] | None = None

    def add(self, frames: dict[str, np.ndarray]) -> None:
        self.parts.append(frames)
        self.frames = None

    def sample(self, count: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        if self.frames is None:
            self.frames = {key: np.concatenate([p[key] for p in self.parts]) for key in self.parts[0]}
        return _rows(self.frames, count, rng)


def train_arm(mode: str, arm: str, seed: int, data: SeedData, overrides: dict[str, Any],
              fixes: bool = False) -> dict[str, Any]:  # fmt: skip
    """Train one arm's D on one seed's data; its probe figures and the constraint's state. `fixes`: an
    early-frame arm's D draws its ordinary rows past the first K frames of every episode, as the loop does."""
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    config = arm_config(mode, arm, overrides)
    _, source, frames, aes = ARMS[arm]
    rng = np.random.default_rng(seed + 7919)
    generator = torch.Generator().manual_seed(seed)
    low, high = (0, 255) if mode == "pixels" else (-np.inf, np.inf)
    first = data.demos[0].frames
    space = gym.spaces.Dict({key: gym.spaces.Box(low, high, v.shape[1:], v.dtype) for key, v in first.items()})
    discriminator = discriminator_from_config(config, space)
    optimizer = torch.optim.Adam(discriminator.parameters(), config.discriminator.learning_rate)
    expert_rows, agent_rows = demo_rows(config), config.learner.batch_size - demo_rows(config)
    constraint_rows = config.replay.constraint_batch_size
    apart = fixes and source == "early"  # the constraining frames are scored by the constraint term alone
    expert = _stack_from(data.demos, frames) if apart else _stack(data.demos)
    constraint_expert = {"early": lambda: _stack(data.demos, frames), "random": lambda: _stack(data.random_expert),
                         "branches": lambda: _stack(data.branch_expert), None: lambda: None}[source]()  # fmt: skip
    random_agent = _stack(data.branch_agent if source == "branches" else data.random_agent)
    agent, agent_early = _Pool(), _Pool()
    updates = MODES[mode]["updates"]
    rounds = len(data.agent)
    tail_start = (rounds * updates * 3) // 4
    active, gaps, kept, trajectory = [], [], [], []
    probes = set(MODES[mode].get("probes", ()))
    worst = tail_worst = 0.0  # the largest |logit| on any training row, in all and over the last quarter
    step = 0
    for episode in data.agent:
        length = EPISODE_LENGTH + 1
        if aes:
            with torch.no_grad():
                scores = torch.sigmoid(discriminator({k: torch.as_tensor(v) for k, v in episode.frames.items()}))
            stopping = AdaptiveEarlyStopping(config.actor.patience)
            for t in range(1, EPISODE_LENGTH + 1):
                if stopping.step(float(scores[t])):
                    length = t + 1
                    break
        kept.append(length - 1)
        agent.add({key: value[frames if apart else 0 : length] for key, value in episode.frames.items()})
        if source == "early":
            agent_early.add({key: value[:frames] for key, value in episode.frames.items()})
        for _ in range(updates):
            sets = [_rows(expert, expert_rows, rng), agent.sample(agent_rows, rng)]
            if source is not None:
                pool_agent = agent_early.sample(constraint_rows, rng) if source == "early" else None
                sets += [
                    _rows(constraint_expert, constraint_rows, rng),
                    pool_agent if pool_agent is not None else _rows(random_agent, constraint_rows, rng),
                ]
            if step == 0 and config.learner.standardize_features:
                joined = {key: torch.cat([s[key] for s in sets[:2]]) for key in sets[0]}
                discriminator.encoder.fit_features(joined)
            metrics = discriminator_step(discriminator, optimizer, config.discriminator, sets, generator)
            worst = max(worst, float(metrics["logit_abs_max"]))
            if step >= tail_start:
                tail_worst = max(tail_worst, float(metrics["logit_abs_max"]))
            if step >= tail_start and source is not None:
                active.append(float(metrics["constraint_active"]))
                gaps.append(float(metrics["constraint_logit_gap"]))
            step += 1
            if step in probes:
                trajectory.append({"updates": step, **probe(discriminator, data, correlations=False)})
    final = probe(discriminator, data)
    trajectory.append({"updates": step, "ratio": final["ratio"], "ratio_train": final["ratio_train"]})
    return {**final, "trajectory": trajectory, "logit_gap": _mean(gaps), "active_share": _mean(active),
            "episode_steps": float(np.mean(kept[-rounds // 4 :])), "logit_abs_max": worst,
            "logit_abs_max_tail": tail_worst}  # fmt: skip


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


@torch.no_grad()
def probe(discriminator: torch.nn.Module, data: SeedData, correlations: bool = True) -> dict[str, float]:
    """D on late held-out demo frames, recorded and in the agent's body, and their ratio (the reliance ratio;
    `ratio_train` the same on the training demos, as the loop's evaluator measures it); with `correlations`, the
    agent-body reward's rank correlation with progress (minus the distance to the target)."""

    def logits(episodes: list[Episode], start: int = 0) -> torch.Tensor:
        return discriminator({key: torch.as_tensor(value) for key, value in _stack_from(episodes, start).items()})

    recorded = float(torch.sigmoid(logits(data.holdout, LATE)).mean())
    agent_body = float(torch.sigmoid(logits(data.holdout_agent_body, LATE)).mean())
    recorded_train = float(torch.sigmoid(logits(data.demos, LATE)).mean())
    train_agent_body = float(torch.sigmoid(logits(data.demos_agent_body, LATE)).mean())
    ratios = {"ratio": agent_body / max(recorded, 1e-12), "ratio_train": train_agent_body / max(recorded_train, 1e-12)}
    if not correlations:
        return ratios
    reward = imitation_reward(logits(data.holdout_agent_body)).numpy()
    distance = np.concatenate([e.distance for e in data.holdout_agent_body])
    # The approach: frames before a replay first comes within the task's tolerance. After it the arm holds
    # still at the target and the distance moves by millimetres, so ranks there are noise.
    approach = np.concatenate([np.arange(len(e.distance)) < _first_success(e) for e in data.holdout_agent_body])
    return {
        "recorded": recorded,
        "agent_body": agent_body,
        **ratios,
        "rank_correlation": _spearman(reward, -distance),
        "approach_rank_correlation": _spearman(reward[approach], -distance[approach]),
    }


def _first_success(episode: Episode) -> int:
    within = np.flatnonzero(episode.distance < TOLERANCE)
    return int(within[0]) if within.size else len(episode.distance)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.nan_to_num(spearmanr(x, y).statistic))  # a constant reward has no rank: 0


def _stack_from(episodes: list[Episode], start: int) -> dict[str, np.ndarray]:
    return {key: np.concatenate([e.frames[key][start:] for e in episodes]) for key in episodes[0].frames}


_DATA: dict[tuple[str, int], SeedData] = {}  # filled before the arm pool forks, read by its workers


def _seed_job(job: tuple[str, int, bool]) -> tuple[tuple[str, int], SeedData]:
    torch.set_num_threads(1)
    mode, seed, fixes = job
    return (mode, seed), seed_data(mode, seed, paired=fixes)


def _arm_job(job: tuple[str, str, int, dict[str, Any], bool]) -> tuple[str, str, int, dict[str, Any], float]:
    mode, arm, seed, overrides, fixes = job
    start = time.monotonic()
    result = train_arm(mode, arm, seed, _DATA[mode, seed], overrides, fixes)
    return mode, arm, seed, result, time.monotonic() - start


def summarise(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over seeds of the four reported figures, plus every seed's entry."""
    summary: dict[str, Any] = {}
    for key in ("ratio", "ratio_train", "rank_correlation", "logit_gap", "active_share", "recorded", "agent_body",
                "approach_rank_correlation", "episode_steps", "logit_abs_max", "logit_abs_max_tail"):  # fmt: skip
        values = [s[key] for s in per_seed if s[key] is not None]
        summary[key] = float(np.mean(values)) if values else None
    return {**summary, "seeds": per_seed}


def check_claims(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Each claim per mode: the measured mean and whether it holds."""
    checked = []
    for mode, arms in results.items():
        for arm, figure, comparison, threshold in CLAIMS:
            if arm not in arms:
                continue
            value = arms[arm][figure]
            holds = value >= threshold if comparison == ">=" else value <= threshold
            checked.append({"mode": mode, "arm": arm, "figure": figure, "claim": f"{comparison} {threshold}",
                            "value": value, "holds": bool(holds)})  # fmt: skip
    return checked


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """`section.key=value` (YAML values) -> nested dict."""
    overrides: dict[str, Any] = {}
    for item in items:
        path, sep, value = item.partition("=")
        section, dot, key = path.partition(".")
        if not sep or not dot:
            raise SystemExit(f"--set {item!r}: expected section.key=value, e.g. discriminator.constraint_loss=reversed")
        overrides.setdefault(section, {})[key] = yaml.safe_load(value)
    return overrides


def calibration(arms: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """Whether the screen reproduces the archived loop's failure (issue 40, registered before any screening run):
    TRAIL-Random's reliance (training demos, as the loop measures it) below 0.1 at the end on at least 2 of 3
    seeds, and GAIL's below 0.05. None unless both arms ran."""
    if "trail_random" not in arms or "gail" not in arms:
        return None
    below = sum(s["ratio_train"] < 0.1 for s in arms["trail_random"]["seeds"])
    gail = arms["gail"]["ratio_train"]
    needed = 2 if len(arms["trail_random"]["seeds"]) >= 3 else len(arms["trail_random"]["seeds"])
    return {"trail_random_seeds_below_0.1": int(below), "seeds": len(arms["trail_random"]["seeds"]),
            "gail_ratio_train": gail, "reproduces": bool(below >= needed and gail < 0.05)}  # fmt: skip


def run(modes: list[str], arms: list[str], seeds: int, overrides: dict[str, Any], workers: int,
        fixes: bool = False, cache: Path | None = None) -> dict[str, Any]:  # fmt: skip
    for mode in modes:  # validate once, at the edge, before any episode is rolled out
        for arm in arms:
            arm_config(mode, arm, overrides)
    context = multiprocessing.get_context("fork")
    start = time.monotonic()
    wanted = [(mode, seed, fixes) for mode in modes for seed in range(seeds)]
    stored = {job: cache / f"{job[0]}-seed{job[1]}{'-fixes' if fixes else ''}.pkl" for job in wanted} if cache else {}
    for (mode, seed, _), path in stored.items():  # episodes do not depend on D: every candidate reuses them
        if path.is_file():
            _DATA[mode, seed] = pickle.loads(path.read_bytes())
    missing = [job for job in wanted if job[:2] not in _DATA]
    with context.Pool(workers) as pool:
        for (mode, seed), data in pool.map(_seed_job, missing):
            _DATA[mode, seed] = data
            if cache is not None:
                cache.mkdir(parents=True, exist_ok=True)
                stored[mode, seed, fixes].write_bytes(pickle.dumps(data))
    print(f"episodes rolled out in {time.monotonic() - start:.0f} s", flush=True)
    jobs = [(mode, arm, seed, overrides, fixes) for mode in modes for arm in arms for seed in range(seeds)]
    per_seed: dict[tuple[str, str], list[dict[str, Any]]] = {}
    with context.Pool(workers) as pool:
        for mode, arm, seed, result, seconds in pool.imap_unordered(_arm_job, jobs):
            per_seed.setdefault((mode, arm), []).append({"seed": seed, **result})
            print(f"  {mode:10} {arm:24} seed {seed}: ratio {result['ratio']:.3f} (training demos"
                  f" {result['ratio_train']:.3f}) rank {result['rank_correlation']:+.2f} ({seconds:.0f} s)",
                  flush=True)  # fmt: skip
    results = {
        mode: {arm: summarise(sorted(per_seed[mode, arm], key=lambda s: s["seed"])) for arm in arms} for mode in modes
    }
    report = {"results": results, "claims": check_claims(results), "fixes": fixes}
    if "diagnostic" in results and not fixes:
        report["calibration"] = calibration(results["diagnostic"])
    return {**report, "seconds": time.monotonic() - start}


def print_tables(report: dict[str, Any]) -> None:
    def fmt(value: float | None, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    for mode, arms in report["results"].items():
        print(f"\n{mode}: D on late held-out demo frames (t >= {LATE}), mean over seeds")
        print(f"{'arm':24} {'recorded':>9} {'agent body':>11} {'ratio':>7} {'(train)':>8} {'rank corr':>10}"
              f" {'approach':>9} {'logit gap':>10} {'active':>7} {'steps kept':>11}")  # fmt: skip
        for arm, s in arms.items():
            print(f"{arm:24} {s['recorded']:9.3f} {s['agent_body']:11.3f} {s['ratio']:7.3f} {s['ratio_train']:8.3f}"
                  f" {s['rank_correlation']:+10.2f} {s['approach_rank_correlation']:+9.2f}"
                  f" {fmt(s['logit_gap'], '+10.2f'):>10}"
                  f" {fmt(s['active_share'], '7.2f'):>7} {s['episode_steps']:11.1f}")  # fmt: skip
        for arm, s in arms.items():
            points = [[f"{p['updates']}: {p['ratio_train']:.2g}" for p in seed["trajectory"]] for seed in s["seeds"]]
            if any(len(p) > 1 for p in points):
                print(f"  {arm} reliance (training demos) by D updates, per seed: {points}")
    if report.get("calibration") is not None:
        c = report["calibration"]
        verdict = "reproduces" if c["reproduces"] else "does NOT reproduce"
        print(f"\ncalibration: TRAIL-Random below 0.1 on {c['trail_random_seeds_below_0.1']} of {c['seeds']} seeds,"
              f" GAIL {c['gail_ratio_train']:.3g}: the screen {verdict} the loop's failure")  # fmt: skip
    print("\nclaims:")
    for claim in report["claims"]:
        verdict = "holds" if claim["holds"] else "FAILS"
        print(f"  {claim['mode']:8} {claim['arm']:24} {claim['figure']:25} {claim['claim']:8}"
              f" measured {claim['value']:.3f}: {verdict}")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", nargs="+", choices=list(MODES), default=["features", "pixels"])
    parser.add_argument("--arms", nargs="+", choices=list(ARMS), default=list(ARMS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures here")
    parser.add_argument("--cache", type=Path, metavar="DIR", help="keep the rolled-out episodes here and reuse them "
                        "(they do not depend on D or the candidate)")  # fmt: skip
    parser.add_argument("--fixes", action="store_true", help="issue 40's fidelity fixes (paired random sets, early "
                        "frames out of D's ordinary rows); without: as the archived loop runs trained D")  # fmt: skip
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: expected at least 1")
    overrides = parse_overrides(args.sets)
    load = os.getloadavg()[0]
    print(f"{TASK}, {EPISODE_LENGTH}-step episodes, alpha 0 -> {ALPHA_MAX}, noise {AGENT_NOISE}, {args.seeds} seeds,"
          f" {args.workers} workers, load average {load:.2f}, overrides {overrides or 'none'}", flush=True)  # fmt: skip
    report = run(args.modes, args.arms, args.seeds, overrides, args.workers, args.fixes, args.cache)
    print_tables(report)
    print(f"\n{report['seconds']:.0f} s in all")
    if args.json is not None:
        document = {"command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), "load_average": load,
                    "overrides": overrides, **report}  # fmt: skip
        args.json.write_text(json.dumps(document, indent=2) + "\n")


if __name__ == "__main__":
    main()
