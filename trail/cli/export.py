"""``trail-export``: a run's trained policy (encoder + policy) as TorchScript or ONNX, with its sidecar JSON."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from trail.cli.common import Parser, UsageError

PROG = "trail-export"


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Write a run's policy (observation dict -> action in the env's units) as TorchScript (.pt) or "
        "ONNX (.onnx, needs the onnx extra), loadable without trail, and beside it <out>.json: the observation "
        "keys, shapes and dtypes, the action space, the config digest and the checkpoint.",
    )
    parser.add_argument("--run-dir", required=True, metavar="DIR", help="the run directory (holds config.yaml)")
    parser.add_argument("--checkpoint", metavar="STEP", help="the learner step of a kept checkpoint, or a checkpoint "
                        "directory or learner.pt (default: the run's latest)")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="FILE", help="policy.pt (TorchScript) or policy.onnx (ONNX)")
    parser.add_argument("--force", action="store_true", help="replace an existing FILE and its sidecar")
    return parser


def _checkpoint(run_dir: Path, given: str | None) -> Path:
    from trail.learner.checkpoint import checkpoint_step, list_checkpoints, resolve_checkpoint

    if given is None or not given.isdigit():
        return resolve_checkpoint(given if given is not None else run_dir / "checkpoints")
    kept = {checkpoint_step(path): path for path in list_checkpoints(run_dir / "checkpoints")}
    if int(given) not in kept:
        steps = ", ".join(map(str, sorted(kept))) or "none"
        raise UsageError(f"--checkpoint {given}: no checkpoint at that learner step (kept: {steps})")
    return resolve_checkpoint(kept[int(given)])


def export(args: argparse.Namespace) -> Path:
    """Build the policy from the run's config and checkpoint and write it; returns the sidecar's path."""
    import torch

    from trail.experiments.archive import config_digest
    from trail.export import ExportedPolicy, env_bounds, write_export
    from trail.learner.checkpoint import checkpoint_step, load_into, load_learner_state
    from trail.networks import actor_critic_from_config
    from trail.rundir import RunDir
    from trail.tasks.factory import env_from_config

    run = RunDir(args.run_dir)
    config = run.read_config()
    file = _checkpoint(run.path, args.checkpoint)
    learner = load_learner_state(file)
    env = env_from_config(config.env)
    try:
        space, low_high = env.observation_space, env_bounds(env)
        networks = actor_critic_from_config(config, space, env.action_space)
    finally:
        env.close()
    load_into(networks, learner["networks"], file)
    torch.set_num_threads(1)
    module = ExportedPolicy(networks.requires_grad_(False), *low_high)
    extra = {"task": config.env.task, "config_digest": config_digest(config), "checkpoint": str(file),
             "learner_step": checkpoint_step(file.parent), "method": config.learner.method}  # fmt: skip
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
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2

    from trail.config import ConfigError
    from trail.export import ExportError
    from trail.learner.checkpoint import CheckpointError
    from trail.rundir import RunDirError
    from trail.tasks.gym_env import UserTaskError
    from trail.tasks.registry import TaskError

    try:
        written = export(args)
    except (UsageError, ConfigError, RunDirError, CheckpointError, ExportError, TaskError, UserTaskError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {out} and {written}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
