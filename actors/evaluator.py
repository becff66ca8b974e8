"""The evaluator: noise-free, AES-free episodes on fixed seeds, plus the mean D(s) on demos and on the agent.

Every `eval.period` learner steps it loads the newest published bundle, runs `eval.episodes` episodes with
the deterministic policy (seeds `eval.seed + i`, the same every time, so curves compare like with like) to the
env's time limit, and writes one evaluator row: success rate, return, and the mean discriminator score on the
training demonstrations, the held-out demonstrations and its own frames (the data of the paper's Figure 10:
a D that scores held-out demos far below training ones has overfit to them).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from trail.actors.actor import ActingNetworks
from trail.agent.saliency import discriminator_saliency
from trail.config import Config, demos_look_different, uses_discriminator
from trail.demos.replays import LateFrames, late_frames, paired_frames
from trail.launch.lifeline import Heartbeat, alive_file, become_role
from trail.observations import camera_keys
from trail.params import ParameterSource, ParamsBundle
from trail.telemetry.media import EVAL_EPISODE, spaced_indices
from trail.telemetry.video import VIDEO_FPS

log = logging.getLogger(__name__)
SCORE_BATCH = 256  # frames per discriminator forward pass when scoring stored frames
RELIANCE_EPISODES = 10  # training demonstrations the reliance probe replays in the agent's body
RANDOM_TWIN_EPISODES = 5  # random-policy episodes of the colour-effect probe on TRAIL-Random's kind of frames


@dataclasses.dataclass
class EpisodeResult:
    """One evaluation episode: T steps, and T+1 frames (the reset's first) for `scores` and `frames`."""

    return_: float
    success: bool | None  # info["success"] after the last step (None: the env does not say)
    length: int
    rewards: list[float] = dataclasses.field(default_factory=list)  # per step (T)
    scores: list[float] = dataclasses.field(default_factory=list)  # D(s) per frame (T+1); empty without D
    frames: list[np.ndarray] | None = None  # the first camera's images (T+1) when recorded, for video


@torch.no_grad()
def frame_logits(networks: ActingNetworks, observations: dict[str, np.ndarray]) -> np.ndarray:
    """D's logit on every frame of stacked `observations` (key -> (N, ...)), in batches."""
    if networks.discriminator is None:
        raise ValueError("this method has no discriminator to score frames with")
    count = len(next(iter(observations.values())))
    logits = []
    for start in range(0, count, SCORE_BATCH):
        batch = {key: torch.from_numpy(np.ascontiguousarray(v[start : start + SCORE_BATCH])) for key, v in
                 observations.items()}  # fmt: skip
        logits.append(networks.discriminator(batch).float().numpy())
    return np.concatenate(logits) if logits else np.zeros(0, np.float32)


def score_frames(networks: ActingNetworks, observations: dict[str, np.ndarray]) -> np.ndarray:
    """D(s) = sigmoid(logit) of every frame of stacked `observations` (key -> (N, ...))."""
    return _sigmoid(frame_logits(networks, observations))


def late_demo_figures(networks: ActingNetworks, late: LateFrames | None, prefix: str = "") -> dict[str, float]:
    """D on the late demonstration frames as recorded and replayed in the agent's body: mean scores, mean
    logits, the colour effect (the mean logit as recorded minus in the agent's body, where the agent's reward is
    decided) and the reliance ratio (agent body / recorded; near 1 for a D that rewards the task, near 0 for one
    that reads the body's colour), each key after `prefix` (``holdout_`` for held-out demonstrations). Empty
    without a discriminator or such frames."""
    if networks.discriminator is None or late is None or not late.recorded:
        return {}
    recorded, replayed = frame_logits(networks, late.recorded), frame_logits(networks, late.replayed)
    score, body = float(_sigmoid(recorded).mean()), float(_sigmoid(replayed).mean())
    figures = {
        "d_late_demos": score,
        "d_late_demos_agent_body": body,
        "late_demos_logit": float(recorded.mean()),
        "late_demos_agent_body_logit": float(replayed.mean()),
        "late_demos_colour_effect": float((recorded - replayed).mean()),
        "reliance_ratio": body / max(score, 1e-12),
    }
    return {prefix + key: value for key, value in figures.items()}


def colour_effect(networks: ActingNetworks, pairs: LateFrames | None) -> dict[str, float]:
    """The colour effect on constraining frames: D's mean logit on them in the expert's setting minus on their
    twins in the agent's (the same states, other looks). Empty without a discriminator or such frames."""
    if networks.discriminator is None or pairs is None or not pairs.recorded:
        return {}
    effect = frame_logits(networks, pairs.recorded) - frame_logits(networks, pairs.replayed)
    return {"constraint_colour_effect": float(effect.mean())}


def _sigmoid(logits: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-logits.astype(np.float64)))


def mean_score(networks: ActingNetworks, observations: dict[str, np.ndarray] | None, limit: int) -> float | None:
    """Mean D(s) over at most `limit` evenly spaced frames; None without a discriminator or frames."""
    if networks.discriminator is None or not observations:
        return None
    count = len(next(iter(observations.values())))
    if count == 0:
        return None
    index = spaced_indices(count, limit)
    return float(score_frames(networks, {key: value[index] for key, value in observations.items()}).mean())


def demo_frames(episodes: Sequence[Any], limit: int | None = None) -> dict[str, np.ndarray]:
    """The observations of demonstration episodes concatenated (key -> (N, ...)); with `limit`, at most that
    many evenly spaced frames, so an evaluator holds only what it scores."""
    if not episodes:
        return {}
    frames = {key: np.concatenate([e.observations[key] for e in episodes]) for key in episodes[0].observations}
    if limit is not None:
        index = spaced_indices(len(next(iter(frames.values()))), limit)
        frames = {key: value[index] for key, value in frames.items()}
    return frames


def run_episode(networks: ActingNetworks, env: gym.Env, seed: int, *, record: bool = False) -> EpisodeResult:
    """One episode reset with `seed`: the deterministic policy (no noise, no early stopping) until truncation.

    With `record`, keeps the first camera's images (raises ValueError when the env has no camera).
    """
    cameras = camera_keys(env.observation_space)
    if record and not cameras:
        raise ValueError("cannot record frames: the observation has no camera (features mode)")
    observation, info = env.reset(seed=int(seed))
    observations, rewards = [observation], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = np.clip(networks.act(observation), -1.0, 1.0).astype(np.float32)
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        rewards.append(float(reward))
    scores: list[float] = []
    if networks.discriminator is not None:
        stacked = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
        scores = score_frames(networks, stacked).tolist()
    frames = [o[cameras[0]] for o in observations] if record else None
    success = info.get("success")
    return EpisodeResult(float(sum(rewards)), None if success is None else bool(success), len(rewards), rewards,
                         scores, frames)  # fmt: skip


def summarize(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Episodes, mean return, success rate with its standard error sqrt(p(1-p)/n) (None when the env gives no
    success), mean D(s) on the agent."""
    successes = np.asarray([r.success for r in results if r.success is not None], np.float64)
    scores = [s for r in results for s in r.scores]
    known = len(successes) > 0
    return {
        "episodes": len(results),
        "return": float(np.mean([r.return_ for r in results])) if results else math.nan,
        "success": float(successes.mean()) if known else (None if results else math.nan),
        "success_stderr": float(successes.std() / math.sqrt(len(successes))) if known else None,
        "d_agent": float(np.mean(scores)) if scores else None,
    }


def success_text(success: float | None, stderr: float | None) -> str:
    """`success p ± se`, or `no success signal` for an env that gives none (the log line's and trail-eval's)."""
    return "no success signal" if success is None else f"success {success:.3f} ± {stderr:.3f}"


def describe(row: dict[str, Any]) -> str:
    """One log line for an evaluator row: step, success (where the env gives it), return, D means."""
    success = success_text(row["eval_success"], row["eval_success_stderr"])
    text = (
        f"step {row['learner_step']} (version {row['param_version']}): {success} over {row['eval_episodes']}"
        f" episodes, return {row['eval_return']:.1f}"
    )
    means = [(name, row.get(f"d_{key}")) for name, key in (("agent", "agent"), ("train demos", "train_demos"),
                                                           ("holdout demos", "holdout_demos"))]  # fmt: skip
    shown = ", ".join(f"{name} {value:.3f}" for name, value in means if value is not None)
    return text + (f"; mean D(s): {shown}" if shown else "")


class Evaluator:
    """Evaluates published parameter bundles; `run` is the evaluator process's loop."""

    def __init__(
        self,
        config: Config,
        params: ParameterSource,
        env: gym.Env,
        train_demos: dict[str, np.ndarray] | None = None,
        holdout_demos: dict[str, np.ndarray] | None = None,
        save_media: Callable[[str, dict[str, np.ndarray]], str] | None = None,
        late_demos: LateFrames | None = None,
        late_holdout: LateFrames | None = None,
        constraint_pairs: LateFrames | None = None,
    ):
        self.config, self.params, self.env = config, params, env
        self.train_demos, self.holdout_demos = train_demos, holdout_demos
        self.late_demos = late_demos  # demonstrations' late frames, also replayed in the agent's body
        self.late_holdout = late_holdout  # the same of held-out demonstrations
        self.constraint_pairs = constraint_pairs  # constraining frames and their agent-body twins
        # (name, arrays) -> the saved file's path for the row; None, or an env without camera: no images.
        self.save_media = save_media if camera_keys(env.observation_space) else None
        self.media_due = 0  # the learner step from which the next evaluation records its first episode
        self.networks = ActingNetworks(config, env.observation_space, env.action_space)
        self.seeds = [config.eval.seed + i for i in range(config.eval.episodes)]
        self.handled_version = 0  # the newest bundle `run` has fetched and dealt with (evaluated or skipped)
        self.evaluations = 0

    def evaluate(self, bundle: ParamsBundle, should_stop: Callable[[], bool] | None = None) -> dict[str, Any] | None:
        """The metrics row of `bundle`'s policy; None when `should_stop()` turned true between episodes."""
        self.networks.load(bundle)
        step, period = int(bundle["learner_step"]), self.config.rerun.image_period
        record = self.save_media is not None and period > 0 and step >= self.media_due
        results = []
        for i, seed in enumerate(self.seeds):
            if should_stop is not None and should_stop():
                return None
            results.append(run_episode(self.networks, self.env, seed, record=record and i == 0))
        summary = summarize(results)
        if summary["success"] is None and not self.evaluations:
            log.info("the env gives no info['success'] (nor 'is_success'): evaluation reports returns only")
        limit = self.config.eval.demo_frames
        self.evaluations += 1
        media = {}
        if record and results:
            assert self.save_media is not None
            media["media"] = self.save_media(f"evaluator-{step:09d}", self.episode_media(results[0]))
            self.media_due = (step // period + 1) * period
        return media | {
            "time": time.time(),
            "role": "evaluator",
            "learner_step": int(bundle["learner_step"]),
            "param_version": int(bundle["version"]),
            "eval_episodes": summary["episodes"],
            "eval_return": summary["return"],
            "eval_success": summary["success"],
            "eval_success_stderr": summary["success_stderr"],
            "d_train_demos": mean_score(self.networks, self.train_demos, limit),
            "d_holdout_demos": mean_score(self.networks, self.holdout_demos, limit),
            "d_agent": summary["d_agent"],
            **late_demo_figures(self.networks, self.late_demos),
            **late_demo_figures(self.networks, self.late_holdout, "holdout_"),
            **colour_effect(self.networks, self.constraint_pairs),
        }

    def episode_media(self, result: EpisodeResult, frames: int = 8) -> dict[str, np.ndarray]:
        """The media of a recorded episode: `frames` evenly spaced frames (and D's saliency on them), and the
        D(s) and reward of every step. Only the frames the dashboard shows are kept: an episode's 201 frames
        every image period would outgrow the run."""
        assert result.frames is not None
        index = spaced_indices(len(result.frames), frames)
        shown = np.stack([result.frames[i] for i in index])
        arrays = {
            "kind": np.asarray(EVAL_EPISODE),
            "frames": shown,
            "frame_index": index,
            "rewards": np.asarray(result.rewards, np.float32),
            "scores": np.asarray(result.scores, np.float32),
        }
        if self.config.tracking.keeps_videos():  # the whole episode, for the trackers' videos
            arrays["video"] = np.stack(result.frames)
            arrays["fps"] = np.asarray(float(self.env.metadata.get("render_fps") or VIDEO_FPS))
        d, key = self.networks.discriminator, camera_keys(self.env.observation_space)[0]
        # Saliency needs all of D's inputs: the recorded camera is D's only one, and D sees no features.
        if d is not None and d.encoder.camera_keys == [key] and not d.encoder.proprio_keys:
            arrays["saliency"] = discriminator_saliency(d, {key: torch.from_numpy(shown)})
        return arrays

    def run(self, should_stop: Callable[[], bool], write: Callable[[dict[str, Any]], None], poll: float = 0.2) -> None:
        """Evaluate the first published version, then the newest one each time learner_step reaches the next
        multiple of `eval.period` (once, however many periods it jumped); return when `should_stop()`."""
        period, due = self.config.eval.period, None  # due: the learner step of the next evaluation
        while not should_stop():
            bundle = self.params.fetch(newer_than=self.handled_version)
            if bundle is None:
                time.sleep(poll)
                continue
            step = int(bundle["learner_step"])
            if due is None or step >= due:
                row = self.evaluate(bundle, should_stop)
                if row is None:
                    return
                write(row)
                due = (step // period + 1) * period
            self.handled_version = int(bundle["version"])


def evaluator_process(config: Config, run_dir: str, params_handle: Any, stop: Any) -> None:
    """Process entry point for the local backend: evaluate published parameters until `stop` (an Event) is set.

    Ignores SIGINT (the launcher handles Ctrl-C and sets `stop`); logs to logs/evaluator.log and writes its
    rows to metrics.jsonl.
    """
    from trail.demos.datasets import load_demos
    from trail.envs import env_from_config
    from trail.launch.rundir import RunDir, RunDirError
    from trail.telemetry.media import save_media
    from trail.telemetry.metrics import MetricsWriter
    from trail.telemetry.proclog import record_failure, setup_process_logging

    become_role()
    torch.set_num_threads(1)
    run = RunDir(run_dir)
    logger = setup_process_logging(run.logs, "evaluator")
    beat = Heartbeat(alive_file(run.logs, "evaluator")).beat  # the supervisor restarts it when it stops beating

    def stopping() -> bool:  # asked while waiting for parameters and between episodes: a sign of life too
        beat()
        return stop.is_set()

    env = params = metrics = None
    try:
        train = holdout = late = late_holdout = pairs = None
        env = env_from_config(config.env, seed=config.eval.seed)
        beat()
        if uses_discriminator(config):
            try:
                paths = run.demo_paths()
            except RunDirError as error:
                logger.warning("no mean D(s) on demonstrations: %s", error)
            else:
                limit = config.eval.demo_frames
                episodes = load_demos(paths.train, config.env)
                held_out = load_demos(paths.holdout, config.env) if paths.holdout else []
                train = demo_frames(episodes, limit)
                holdout = demo_frames(held_out, limit) if paths.holdout else None
                if demos_look_different(config):  # the reliance probe: the demos replayed in the agent's body
                    beat()
                    late = late_frames(env, episodes[:RELIANCE_EPISODES])
                    beat()
                    late_holdout = late_frames(env, held_out[:RELIANCE_EPISODES]) if held_out else None
                    beat()
                    pairs = _constraint_pairs(config, env, episodes, paths.train)
                    beat()
                    logger.info("reliance probe: %d demonstrations (%d held out) replayed in the agent's body",
                                late.episodes, 0 if late_holdout is None else late_holdout.episodes)  # fmt: skip
        params = params_handle.connect()
        metrics = MetricsWriter(run.metrics_file)
        save = functools.partial(save_media, run.path) if config.rerun.record else None
        evaluator = Evaluator(config, params, env, train, holdout, save, late, late_holdout, pairs)
        logger.info(
            "evaluating %d episodes (seeds from %d) every %d learner steps", config.eval.episodes,
            config.eval.seed, config.eval.period,
        )  # fmt: skip

        def write(row: dict[str, Any]) -> None:
            metrics.write(row)
            logger.info("%s", describe(row))

        evaluator.run(stopping, write)
        logger.info("stopped after %d evaluations", evaluator.evaluations)
    except Exception as error:
        logger.exception("evaluator failed")
        record_failure(run.logs, "evaluator", error)
        raise
    finally:
        for resource in (env, params, metrics):
            if resource is not None:
                resource.close()


def _constraint_pairs(config: Config, env: gym.Env, episodes: Sequence[Any], demos: str) -> LateFrames | None:
    """TRAIL's kind of constraining frames in the expert's setting with their agent-body twins: the first K
    frames of the demonstrations replayed, paired random-policy episodes, or branches from demonstration states
    (None for GAIL: it has no sets)."""
    if config.learner.method != "trail":
        return None
    if config.replay.constraint_source == "early":
        return paired_frames(env, episodes[:RELIANCE_EPISODES], 0, config.replay.constraint_frames)
    from trail.actors.random_policy import branch_twins, random_twins

    if config.replay.constraint_source == "branches":
        return branch_twins(config, demos, RELIANCE_EPISODES, seed=config.eval.seed + 1_000_003)

    count = min(config.replay.random_episodes, RANDOM_TWIN_EPISODES)  # each rendered twice on pixels
    return random_twins(config, demos, count, seed=config.eval.seed + 1_000_003)
