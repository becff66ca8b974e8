"""``trail-launch``: resolve the config and run the job (for now: the single-process learner smoke run)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from trail.config import ConfigError, config_to_yaml, load_config

PROG = "trail-launch"
_SHOWN = ("critic_loss", "policy_loss", "discriminator_loss", "accuracy", "constraint_accuracy", "reward_mean")


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Run TRAIL. Until the actor/replay loop lands this trains the learner on synthetic "
        "expert/agent pixel batches for launch.max_learner_steps steps (or launch.max_wall_seconds).",
    )
    parser.add_argument("--config", metavar="FILE", help="YAML config (sections env, replay, learner, ...)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config value, e.g. --set learner.batch_size=64 (repeatable)",
    )
    parser.add_argument("--actors", type=int, metavar="N", help="number of actor processes (launch.actors)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config as YAML and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    overrides = list(args.overrides)
    if args.actors is not None:
        overrides.append(f"launch.actors={args.actors}")
    try:
        config = load_config(args.config, overrides)
    except ConfigError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    if args.print_config:
        sys.stdout.write(config_to_yaml(config))
        return 0

    # torch is imported only now, so --print-config and config errors stay fast.
    from trail.device import resolve_device
    from trail.learner.smoke import run_smoke

    try:
        resolve_device(config.learner.device)
    except ValueError as error:
        print(f"{PROG}: error: learner.{error}", file=sys.stderr)
        return 2
    if config.env.observation != "pixels":
        print(
            f"{PROG}: error: env.observation = {config.env.observation!r}: the synthetic run expects 'pixels'",
            file=sys.stderr,
        )
        return 2

    total = config.launch.max_learner_steps
    every = max(1, total // 20)

    def report(metrics: dict[str, float]) -> None:
        step = int(metrics["learner_step"])
        if step % every == 0 or step == total or step == 1:
            shown = " ".join(f"{key}={metrics[key]:.4g}" for key in _SHOWN if key in metrics)
            rate = metrics["updates_per_second"]
            print(f"[learner] step {step}/{total} {rate:.2f} updates/s {shown}", flush=True)

    try:
        final = run_smoke(config, report)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    print(f"[learner] done: {int(final.get('learner_step', 0))} steps, method {config.learner.method}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
