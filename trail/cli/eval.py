"""``trail-eval``: evaluate a run's checkpoint on fresh and held-out seeds; optionally write a video with D(s)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import gymnasium as gym

    from trail.actors.actor import ActingNetworks
    from trail.actors.evaluator import EpisodeResult
    from trail.config import Config
    from trail.launch.rundir import RunDir

from trail.cli.common import Parser, UsageError, add_checkpoint_argument, add_set_argument, fail
from trail.telemetry.video import VIDEO_FPS

PROG = "trail-eval"
FRESH_SEED_OFFSET = 500_000  # fresh seeds start at eval.seed + this, away from the evaluator's own seeds
VIDEO_SIZE = 256  # small images are upscaled to this side (nearest neighbour)


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Evaluate a trained policy with its deterministic actions (no noise, no early stopping): "
        "success rate and return on fresh seeds and on the reset seeds of the run's held-out demonstrations.",
    )
    parser.add_argument("--run-dir", required=True, metavar="DIR", help="the run directory (holds config.yaml)")
    add_checkpoint_argument(parser)
    parser.add_argument("--task", metavar="NAME", help="evaluate on another task or variant, e.g. jaco/lift_distracted")
    parser.add_argument("--episodes", type=int, default=20, metavar="N", help="fresh-seed episodes (default 20)")
    parser.add_argument("--seed", type=int, metavar="S", help="first fresh seed (default eval.seed + 500000)")
    parser.add_argument("--video", metavar="MP4", help="write the first fresh episode(s) with D(s) to this new file")
    parser.add_argument("--video-episodes", type=int, default=1, metavar="N", help="episodes in the video (default 1)")
    add_set_argument(parser, "sets", "override a value of the run's config, e.g. --set env.episode_length=100")
    return parser


def _check_args(args: argparse.Namespace) -> None:
    if args.episodes < 1:
        raise UsageError(f"--episodes {args.episodes}: expected at least 1")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed {args.seed}: expected 0 or more")
    if not Path(args.run_dir).is_dir():
        raise UsageError(f"run directory {args.run_dir} does not exist")
    if args.video is None:
        return
    if not 1 <= args.video_episodes <= args.episodes:
        raise UsageError(f"--video-episodes {args.video_episodes}: expected 1 to --episodes ({args.episodes})")
    video = Path(args.video)
    if video.exists():
        raise UsageError(f"--video {video} already exists: expected a new file (nothing was overwritten)")
    if not video.parent.is_dir():
        raise UsageError(f"--video {video}: directory {video.parent} does not exist")


def _run_config(args: argparse.Namespace, run: RunDir) -> tuple[Config, Config]:
    """(the run's config with --set applied, the config to evaluate: --task replacing env.task)."""
    from trail.config import validate_config
    from trail.tasks.gym_env import is_user_task
    from trail.tasks.registry import resolve

    config = run.read_config(args.sets)
    evaluated = config
    if args.task is not None:
        if not is_user_task(args.task):
            resolve(args.task, dict(config.env.variant))  # a one-line TaskError for an unknown name or option
        data = config.model_dump(mode="json")
        data["env"]["task"] = args.task
        evaluated = validate_config(data)  # a user's task spec is checked here
    user = is_user_task(evaluated.env.task)
    if args.video is not None and not user and evaluated.env.observation == "features":
        raise UsageError(f"--video needs camera images; env.observation is {evaluated.env.observation!r}")
    return config, evaluated


def _check_spaces(config: Config, evaluated: Config, env: gym.Env) -> None:
    """The evaluated task must be observed and acted on exactly as the run's task, or the policy cannot run."""
    from trail.envs import env_from_config

    trained = env_from_config(config.env)
    try:
        expected = {key: (space.shape, space.dtype) for key, space in trained.observation_space.spaces.items()}
        got = {key: (space.shape, space.dtype) for key, space in env.observation_space.spaces.items()}
        expected["action"], got["action"] = (trained.action_space.shape, None), (env.action_space.shape, None)
    finally:
        trained.close()

    def shown(spec: tuple[Any, Any] | None) -> str:
        return "missing" if spec is None else str(spec[0])

    for key in sorted(set(expected) | set(got)):
        if expected.get(key) != got.get(key):
            raise UsageError(
                f"--task {evaluated.env.task}: its {key} is {shown(got.get(key))} but the run's task "
                f"{config.env.task} has {shown(expected.get(key))}: expected the same observation and action spaces"
            )


def _networks(config: Config, env: gym.Env, learner: dict[str, Any], file: Path) -> ActingNetworks:
    """ActingNetworks holding the checkpoint's ActorCritic and discriminator."""
    from trail.actors.actor import ActingNetworks
    from trail.learner.checkpoint import load_into

    if learner.get("method") not in (None, config.learner.method):
        raise UsageError(f"checkpoint {file} was trained with method {learner['method']!r}, the run's config "
                          f"says {config.learner.method!r}")  # fmt: skip
    networks = ActingNetworks(config, env.observation_space, env.action_space)
    load_into(networks.networks, learner["networks"], file)
    if networks.discriminator is not None:
        if learner.get("discriminator") is None:
            raise UsageError(f"checkpoint {file} holds no discriminator for method {config.learner.method}")
        load_into(networks.discriminator, learner["discriminator"], file)
    return networks


def _line(label: str, summary: dict[str, Any]) -> str:
    from trail.actors.evaluator import success_text

    success = success_text(summary["success"], summary["success_stderr"])
    text = f"{label}: {success} ({summary['episodes']} episodes), return {summary['return']:.1f}"
    return text + (f", mean D(s) {summary['d_agent']:.3f}" if summary["d_agent"] is not None else "")


def write_video(path: str | Path, results: Sequence[EpisodeResult]) -> int:
    """Write the recorded frames of `results` as an MP4 (mp4v, 20 fps) captioned with D(s), step and reward.

    The file is written under a hidden temporary name and renamed into place, and never replaces an existing
    one. Returns the number of frames written.
    """
    import cv2

    from trail.telemetry.video import captioned, upscaled_size

    target = Path(path)
    staging = target.with_name(f".{target.stem}.tmp-{os.getpid()}{target.suffix}")
    size = upscaled_size(*results[0].frames[0].shape[:2], VIDEO_SIZE)
    writer = cv2.VideoWriter(str(staging), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, size)
    count = 0
    try:
        if not writer.isOpened():
            raise UsageError(f"cannot write video {target}: OpenCV could not open an mp4v writer")
        for number, result in enumerate(results, start=1):
            episode = number if len(results) > 1 else None
            for image in captioned(result.frames or [], result.scores, result.rewards, VIDEO_SIZE, episode):
                writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
                count += 1
        writer.release()
        if target.exists():
            raise UsageError(f"--video {target} appeared while evaluating: expected a new file (left untouched)")
        os.replace(staging, target)
    except BaseException:
        writer.release()
        staging.unlink(missing_ok=True)
        raise
    return count


def _evaluate(args: argparse.Namespace, run: RunDir, config: Config, evaluated: Config) -> int:
    import torch

    from trail.actors.evaluator import run_episode, summarize
    from trail.demos.datasets import load_demos
    from trail.demos.episodes import DemoError
    from trail.envs import env_from_config
    from trail.launch.rundir import RunDirError
    from trail.learner.checkpoint import choose_checkpoint, load_learner_state
    from trail.observations import camera_keys

    file = choose_checkpoint(run.checkpoints, args.checkpoint)
    learner = load_learner_state(file)
    run.read_state()  # a torn run.json is refused now, not after the evaluation
    base = args.seed if args.seed is not None else config.eval.seed + FRESH_SEED_OFFSET
    env = env_from_config(evaluated.env, seed=base)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # batch-1 forward passes: more threads only contend (100x slower on a busy machine)
    try:
        if args.task is not None:
            _check_spaces(config, evaluated, env)
        if args.video is not None and not camera_keys(env.observation_space):
            raise UsageError(f"--video needs camera images; {evaluated.env.task} observes no camera (a user's env: "
                             "env.render_as_camera or env.camera_keys)")  # fmt: skip
        networks = _networks(config, env, learner, file)
        print(f"checkpoint {file}: learner step {int(learner['steps'])}, method {config.learner.method}, "
              f"task {evaluated.env.task}, fresh seeds from {base}", flush=True)  # fmt: skip
        recorded = args.video_episodes if args.video is not None else 0
        fresh = [run_episode(networks, env, base + i, record=i < recorded) for i in range(args.episodes)]
        print(_line("fresh seeds", summarize(fresh)), flush=True)
        if args.video is not None:
            frames = write_video(args.video, fresh[:recorded])
            print(f"wrote {args.video}: {frames} frames of {recorded} episode(s) at {VIDEO_FPS} fps", flush=True)
        del fresh
        try:
            holdout = run.demo_paths().holdout
            seeds = [episode.seed for episode in load_demos(holdout, config.env)] if holdout is not None else []
            note = "the run has no holdout demonstrations" if holdout is None else ""
        except (RunDirError, DemoError) as error:
            seeds, note = [], str(error)
        if not seeds:
            print(f"holdout seeds: skipped ({note or 'no episodes'})", flush=True)
        else:
            results = [run_episode(networks, env, seed) for seed in seeds]
            print(_line("holdout seeds", summarize(results)), flush=True)
    finally:
        torch.set_num_threads(threads)
        env.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        _check_args(args)
    except UsageError as error:
        return fail(PROG, error)

    # torch, MuJoCo and Minari load only now, so --help and usage errors stay fast.
    from trail.config import ConfigError
    from trail.launch.rundir import RunDir, RunDirError
    from trail.learner.checkpoint import CheckpointError
    from trail.tasks.gym_env import UserTaskError
    from trail.tasks.registry import TaskError

    run = RunDir(args.run_dir)
    try:
        config, evaluated = _run_config(args, run)
        return _evaluate(args, run, config, evaluated)
    except (UsageError, ConfigError, RunDirError, TaskError, CheckpointError, UserTaskError) as error:
        return fail(PROG, error)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
