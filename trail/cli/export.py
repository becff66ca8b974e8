"""``trail-export``: a run's trained policy (encoder + policy) as TorchScript or ONNX, with its sidecar JSON."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from trail.cli.common import Parser, UsageError, add_checkpoint_argument, fail

PROG = "trail-export"


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Write a run's policy (the env's own observation, as its reset and step return it -> action in "
        "the env's units) as TorchScript (.pt) or "
        "ONNX (.onnx, needs the onnx extra), loadable without trail, and beside it <out>.json: the observation "
        "keys, shapes and dtypes, the action space, the config digest and the checkpoint.",
    )
    parser.add_argument("--run-dir", required=True, metavar="DIR", help="the run directory (holds config.yaml)")
    add_checkpoint_argument(parser)
    parser.add_argument("--out", required=True, metavar="FILE", help="policy.pt (TorchScript) or policy.onnx (ONNX)")
    parser.add_argument("--force", action="store_true", help="replace an existing FILE and its sidecar")
    return parser


def export(args: argparse.Namespace) -> Path:
    """Build the policy from the run's config and checkpoint and write it; returns the sidecar's path."""
    import torch

    from trail.agent.networks import actor_critic_from_config
    from trail.envs import env_from_config
    from trail.experiments.archive import config_digest
    from trail.export import ExportedPolicy, describe, env_bounds, env_input, write_export
    from trail.launch.rundir import RunDir
    from trail.learner.checkpoint import checkpoint_step, choose_checkpoint, load_into, load_learner_state

    run = RunDir(args.run_dir)
    config = run.read_config()
    file = choose_checkpoint(run.checkpoints, args.checkpoint)
    learner = load_learner_state(file)
    env = env_from_config(config.env)
    try:
        (space, inputs), low_high, env_space = env_input(env), env_bounds(env), env.observation_space
        networks = actor_critic_from_config(config, env_space, env.action_space)
    finally:
        env.close()
    load_into(networks, learner["networks"], file)
    torch.set_num_threads(1)
    module = ExportedPolicy(networks.requires_grad_(False), *low_high, inputs=inputs)
    extra = {"task": config.env.task, "config_digest": config_digest(config), "checkpoint": str(file),
             "learner_step": checkpoint_step(file.parent), "method": config.learner.method}  # fmt: skip
    if inputs is not None:  # a user env: what its observation becomes inside
        extra["trail_observations"] = describe(env_space)
        extra["image_size"] = config.env.image_size
    return write_export(module, space, Path(args.out), extra)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        out = Path(args.out)
        if out.suffix not in (".pt", ".onnx"):
            raise UsageError(f"--out {out}: expected a file ending in .pt (TorchScript) or .onnx (ONNX)")
        sidecar = out.with_name(f"{out.name}.json")
        existing = [path for path in (out, sidecar) if path.exists()]
        if existing and not args.force:
            raise UsageError(f"--out {out}: {existing[0]} exists: expected a new file, or --force to replace it")
        if not out.parent.is_dir():
            raise UsageError(f"--out {out}: directory {out.parent} does not exist")
        if not Path(args.run_dir).is_dir():
            raise UsageError(f"--run-dir {args.run_dir}: no such directory")
    except UsageError as error:
        return fail(PROG, error)

    from trail.config import ConfigError
    from trail.export import ExportError
    from trail.launch.rundir import RunDirError
    from trail.learner.checkpoint import CheckpointError
    from trail.tasks.gym_env import UserTaskError
    from trail.tasks.registry import TaskError

    try:
        written = export(args)
    except (UsageError, ConfigError, RunDirError, CheckpointError, ExportError, TaskError, UserTaskError) as error:
        return fail(PROG, error)
    print(f"wrote {out} and {written}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
