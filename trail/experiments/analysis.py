"""Numbers an experiment report is made of, read from run directories: pure functions over metrics rows.

Final and best evaluation success per run, the discriminator's score on training vs held-out
demonstrations over training (paper Figure 10), the actor-early-stopping stop-step distribution, the
discriminator's accuracies, and how far the expert gets within the first K frames (what a constraining
set of size K would erase).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from trail.telemetry.metrics import read_metrics

# What a summary keeps of each evaluator row, and of the learner rows it samples (the curves of a report).
EVALUATION_KEYS = ("learner_step", "eval_success", "eval_return", "d_train_demos", "d_holdout_demos", "d_agent",
                   "d_late_demos", "d_late_demos_agent_body", "late_demos_logit", "late_demos_agent_body_logit",
                   "reliance_ratio", "late_demos_colour_effect", "holdout_reliance_ratio",
                   "holdout_late_demos_colour_effect", "constraint_colour_effect")  # fmt: skip
LEARNER_KEYS = ("learner_step", "actor_steps", "accuracy", "constraint_active_share", "constraint_expert_logit",
                "constraint_agent_logit", "constraint_logit_gap", "logit_abs_max", "reward_mean", "reward_max",
                "reward_step_max", "critic_target_clipped", "constraint_auc")  # fmt: skip
LEARNER_POINTS = 120  # learner rows a summary keeps, evenly spaced
CONSTRAINT_STATE = ("constraint_active_share", "constraint_logit_gap", "constraint_expert_logit",
                    "constraint_agent_logit", "constraint_grad_norm")  # fmt: skip
# The reward's state over the last 20% of learner rows: the n-step reward's mean and max, the largest per-step
# reward, the share of critic target mass off the support, and (with learner.reward_clip) of rewards clipped.
REWARD_STATE = ("reward_mean", "reward_max", "reward_step_max", "critic_target_clipped", "reward_clipped")


@dataclasses.dataclass(frozen=True)
class RunSummary:
    """One run's outcome, read from its metrics once: evaluations, D, the constraint, the reward, AES stops.

    Plain data only, so it is also what the experiment archive stores (trail.experiments.archive)."""

    path: Path
    evaluations: tuple[dict[str, Any], ...]  # each evaluator row's EVALUATION_KEYS
    final_success: float | None  # mean of the last 3 evaluations (of all while a run has fewer)
    best_success: float | None
    learner_step: int
    actor_steps: int
    d_train: float | None  # mean D(s) on training demos, over the last evaluations
    d_holdout: float | None
    d_agent: float | None  # mean D(s) on the evaluator's own (agent) frames: the reward the agent sees
    accuracy: float | None  # D's expert-vs-agent accuracy on learner batches, over the last rows
    constraint_accuracy: float | None
    # The constraint's state (TRAIL), whose accuracy alone can read 1/2 in the trivial state: the share of learner
    # steps it was active, the expert set's mean logit minus the agent set's, both means, its gradient's norm.
    constraint_active_share: float | None
    constraint_logit_gap: float | None
    constraint_expert_logit: float | None
    constraint_agent_logit: float | None
    constraint_grad_norm: float | None
    reward: dict[str, float | None]  # REWARD_STATE over the last rows, plus "<key>_peak": its largest row value
    learner_curve: tuple[dict[str, Any], ...]  # up to LEARNER_POINTS learner rows' LEARNER_KEYS
    episodes: int
    early_stops: int
    stop_step_counts: dict[int, int]  # AES stop step -> episodes it ended there
    complete: bool

    @property
    def stop_steps(self) -> tuple[int, ...]:
        """Every AES stop step, in increasing order."""
        return tuple(step for step, count in sorted(self.stop_step_counts.items()) for _ in range(count))

    def curve(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(learner steps, values) of an evaluation figure, at the evaluations that have it."""
        points = np.array([(e.get("learner_step") or 0, e[key]) for e in self.evaluations if e.get(key) is not None],
                          float)  # fmt: skip
        return (points[:, 0], points[:, 1]) if len(points) else (np.zeros(0), np.zeros(0))


def mean_std(values: Iterable[float | None]) -> tuple[float, float, int] | None:
    """Mean, sample standard deviation (0 for one value) and count of the values that are not None."""
    kept = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    if not kept:
        return None
    std = float(np.std(kept, ddof=1)) if len(kept) > 1 else 0.0
    return float(np.mean(kept)), std, len(kept)


def _tail_mean(rows: Sequence[dict[str, Any]], key: str, fraction: float = 0.2, least: int = 1) -> float | None:
    values = [float(row[key]) for row in rows if row.get(key) is not None]
    if not values:
        return None
    count = max(least, math.ceil(len(values) * fraction))
    return float(np.mean(values[-count:]))


def _peak(rows: Sequence[dict[str, Any]], key: str) -> float | None:
    values = [float(row[key]) for row in rows if row.get(key) is not None]
    return max(values) if values else None


def _pick(row: dict[str, Any], keys: Sequence[str]) -> dict[str, Any]:
    return {key: row[key] for key in keys if row.get(key) is not None}


def summarize_run(path: str | Path, complete: bool = False) -> RunSummary:
    """A run directory's summary (every field None or 0 when it has not logged that yet)."""
    path = Path(path)
    rows = read_metrics(path / "metrics.jsonl") if (path / "metrics.jsonl").is_file() else []
    evaluations = [row for row in rows if row.get("role") == "evaluator" and row.get("eval_return") is not None]
    learner = [row for row in rows if row.get("role") == "learner"]
    successes = [float(row["eval_success"]) for row in evaluations if row.get("eval_success") is not None]
    latest: dict[int, dict[str, Any]] = {}  # actor id -> its latest row
    retired = {"episodes": 0, "early_stops": 0}  # totals of actors that were restarted (counting from 0 again)
    stops: dict[int, int] = {}
    for row in rows:
        if row.get("role") != "actor":
            continue
        actor = int(row.get("actor_id") or 0)  # a null (a NaN once) counts as 0, as a missing key does
        previous = latest.get(actor)
        if previous is not None and int(row.get("actor_steps") or 0) < int(previous.get("actor_steps") or 0):
            for key in retired:
                retired[key] += int(previous.get(key) or 0)
        latest[actor] = row
        for step in row.get("stop_steps") or ():
            stops[int(step)] = stops.get(int(step), 0) + 1
    totals = {key: retired[key] + sum(int(row.get(key) or 0) for row in latest.values()) for key in retired}
    sampled = [learner[i] for i in sorted({round(x) for x in np.linspace(0, len(learner) - 1, LEARNER_POINTS)})
               ] if learner else []  # fmt: skip
    reward = {key: _tail_mean(learner, key) for key in REWARD_STATE}
    reward |= {f"{key}_peak": _peak(learner, key) for key in REWARD_STATE}
    return RunSummary(
        path=path,
        evaluations=tuple(_pick(row, EVALUATION_KEYS) for row in evaluations),
        final_success=float(np.mean(successes[-3:])) if successes else None,
        best_success=max(successes) if successes else None,
        learner_step=int(learner[-1].get("learner_step") or 0) if learner else 0,
        actor_steps=int(learner[-1].get("actor_steps") or 0) if learner else 0,
        d_train=_tail_mean(evaluations, "d_train_demos", least=3),
        d_holdout=_tail_mean(evaluations, "d_holdout_demos", least=3),
        d_agent=_tail_mean(evaluations, "d_agent", least=3),
        accuracy=_tail_mean(learner, "accuracy"),
        constraint_accuracy=_tail_mean(learner, "constraint_accuracy"),
        **{key: _tail_mean(learner, key) for key in CONSTRAINT_STATE},
        reward=reward,
        learner_curve=tuple(_pick(row, LEARNER_KEYS) for row in sampled),
        episodes=totals["episodes"],
        early_stops=totals["early_stops"],
        stop_step_counts=dict(sorted(stops.items())),
        complete=complete,
    )


def demo_score_curve(summary: RunSummary) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(learner steps, mean D on training demos, mean D on held-out demos) at each evaluation, or None."""
    points = [(float(e.get("learner_step") or 0), float(e["d_train_demos"]), float(e["d_holdout_demos"]))
              for e in summary.evaluations if e.get("d_train_demos") is not None
              and e.get("d_holdout_demos") is not None]  # fmt: skip
    if not points:
        return None
    steps, train, holdout = (np.array(column) for column in zip(*points, strict=True))
    return steps, train, holdout


def stop_step_quantiles(stop_steps: Sequence[int]) -> tuple[float, float, float] | None:
    """25th, 50th and 75th percentile of AES stop steps (None without any early stop)."""
    if not stop_steps:
        return None
    low, mid, high = np.percentile(np.asarray(stop_steps, float), [25, 50, 75])
    return float(low), float(mid), float(high)


@dataclasses.dataclass(frozen=True)
class ExpertProgress:
    """How far the demonstrations get within the first frames: approach fraction at each K, first success."""

    episodes: int
    approach_at: dict[int, float]  # K -> median fraction of the tool's closest approach to the first prop
    first_success_step: float | None  # median step of the first solved frame


def expert_progress(dataset: str | Path, frames: Sequence[int] = (1, 2, 5, 10, 20)) -> ExpertProgress:
    """From a demo dataset: the median share of the tool centre point's approach to the task's first prop made by
    frame K (0 at the reset frame, 1 at the closest it ever gets), and when the demos first succeed."""
    from trail.demos.loading import load_episodes
    from trail.tasks.registry import WORKSPACES

    fractions: dict[int, list[float]] = {k: [] for k in frames}
    first: list[int] = []
    episodes = load_episodes(dataset)
    for episode in episodes:
        prop = np.asarray(next(iter(episode.initial_poses.values()))[:3])
        tool = next(ws.tcp_key for ws in WORKSPACES.values() if ws.tcp_key in episode.observations)
        distance = np.linalg.norm(episode.observations[tool] - prop, axis=1)
        approach = distance[0] - distance.min()
        for k in frames:
            if k < len(distance) and approach > 1e-6:
                fractions[k].append(float((distance[0] - distance[: k + 1].min()) / approach))
        solved = np.flatnonzero(episode.successes)
        if solved.size:
            first.append(int(solved[0]))
    return ExpertProgress(
        episodes=len(episodes),
        approach_at={k: float(np.median(v)) for k, v in fractions.items() if v},
        first_success_step=float(np.median(first)) if first else None,
    )


@dataclasses.dataclass(frozen=True)
class Reliance:
    """Mean D(s) on the second half of training demonstrations, as recorded and replayed in the agent's body."""

    recorded: float
    agent_body: float
    episodes: int


def appearance_reliance(path: str | Path, episodes: int = 10, split: str = "train") -> Reliance | None:
    """How much a run's last discriminator rests on the demonstrations' appearance: each demo is replayed
    (same reset seed, same actions, so the same physics) in the agent's env, whose body looks different,
    and the second halves of both versions are scored. `split`: the training demonstrations or the held-out
    ones ("holdout"; an arm whose constraining sets hold demonstration states is judged on those). None when
    demos and agent share one appearance, there is no such split or nothing is saved yet.

    A task-relevant D scores both alike; one that learned "dark arm" scores the replay like an agent.
    """
    import torch

    from trail.agent.networks import discriminator_from_config
    from trail.config import demos_look_different, uses_discriminator
    from trail.demos.loading import load_episodes
    from trail.demos.replays import late_frames
    from trail.envs import env_from_config
    from trail.launch.rundir import RunDir, RunDirError
    from trail.learner.checkpoint import latest_checkpoint, load_checkpoint

    run = RunDir(path)
    try:
        config = run.read_config()
        paths = run.demo_paths()
    except (RunDirError, ValueError):
        return None
    demos = paths.holdout if split == "holdout" else paths.train
    if demos is None:
        return None
    checkpoint = latest_checkpoint(run.checkpoints)
    if not uses_discriminator(config) or not demos_look_different(config) or checkpoint is None:
        return None
    env = env_from_config(config.env, seed=0)
    discriminator = discriminator_from_config(config, env.observation_space)
    discriminator.load_state_dict(load_checkpoint(checkpoint)["learner"]["discriminator"])
    discriminator.eval()
    try:
        late = late_frames(env, load_episodes(demos)[:episodes])
    finally:
        env.close()

    def score(frames: dict[str, np.ndarray]) -> float:
        with torch.no_grad():
            logits = discriminator({key: torch.as_tensor(np.asarray(value)) for key, value in frames.items()})
        return float(torch.sigmoid(logits).mean())

    return Reliance(score(late.recorded), score(late.replayed), late.episodes)
