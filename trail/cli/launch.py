"""``trail-launch``: resolve the config, prepare the run directory and its demonstrations, run the job."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from trail.cli.common import Parser, UsageError, add_set_argument, fail
from trail.config import Config, ConfigError, config_to_yaml, load_config
from trail.launch.rundir import RunDir, RunDirError

PROG = "trail-launch"
# Local actors beyond this many per core only queue for the CPU (each steps MuJoCo and two network forwards).
ACTORS_PER_CORE = 4


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Run TRAIL: actors, replay, learner and evaluator as processes on this machine (or, with "
        "--backend ray, as Ray actors across a cluster), until "
        "launch.max_learner_steps or launch.max_wall_seconds. With no arguments: the paper's TRAIL on jaco/lift "
        "from pixels, 2 actors, 10 minutes, demonstrations recorded by the scripted expert.",
    )
    parser.add_argument("--config", metavar="FILE", help="YAML config (sections env, replay, learner, ...)")
    add_set_argument(parser, "overrides", "override one config value, e.g. --set learner.batch_size=64")
    parser.add_argument("--actors", type=int, metavar="N", help="number of actor processes (launch.actors)")
    parser.add_argument("--run-dir", metavar="DIR", help="where the run writes (default: runs/<date>-<time>)")
    parser.add_argument(
        "--resume", nargs="?", const="", metavar="DIR", help="continue the stopped run in DIR (or in --run-dir)"
    )
    parser.add_argument("--force", action="store_true", help="start over in a non-empty run dir (demos are kept)")
    parser.add_argument(
        "--rerun", metavar="MODE", help="also stream the Rerun recording live: spawn (a local viewer), "
        "connect=HOST:PORT (a running viewer) or off (rerun.stream; DIR/recording.rrd is written either way)",
    )  # fmt: skip
    parser.add_argument("--backend", choices=("local", "ray"), help="local processes (default) or Ray (launch.backend)")
    parser.add_argument(
        "--address", metavar="auto|HOST:PORT", help="--backend ray: join this Ray cluster (default: start a private "
        "local Ray for the run, bound to loopback; launch.ray_address)",
    )  # fmt: skip
    parser.add_argument("--ray-dashboard", action="store_true", help="--backend ray: turn the local Ray's dashboard "
                        "on (127.0.0.1 only; launch.ray_dashboard)")  # fmt: skip
    parser.add_argument("--print-config", action="store_true", help="print the resolved config as YAML and exit")
    return parser


def _run_dir(args: argparse.Namespace) -> Path:
    if args.resume is not None:
        if args.force:
            raise UsageError("--resume and --force exclude each other: expected one of them")
        if args.config:
            raise UsageError("--config with --resume: expected no --config (the run's config.yaml is used; use --set)")
        if args.resume and args.run_dir and Path(args.resume) != Path(args.run_dir):
            raise UsageError(f"--resume {args.resume} and --run-dir {args.run_dir}: expected one directory")
        chosen = args.resume or args.run_dir
        if not chosen:
            raise UsageError("--resume: expected the run directory to continue (--resume DIR)")
        return Path(chosen)
    if args.run_dir:
        return Path(args.run_dir)
    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def check_actors(config: Config) -> None:
    """Refuse more actors on this machine (local, or a private Ray) than it can step: `ACTORS_PER_CORE` per core
    it lets this process use."""
    if config.launch.ray_address is not None:
        return  # a joined Ray cluster: its CPUs are compared once it has joined (and it may autoscale)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    limit = ACTORS_PER_CORE * cores
    if config.launch.actors > limit:
        raise ValueError(
            f"launch.actors = {config.launch.actors}: expected at most {limit} on this machine ({ACTORS_PER_CORE} "
            f"per core, {cores} cores); more actors need a Ray cluster (--backend ray --address)"
        )


def _resume_point(run: RunDir, say: Callable[[str], None]) -> Path | None:
    """The checkpoint a resume starts from: the newest that verifies (None: the run has none yet)."""
    from trail.learner.checkpoint import list_checkpoints, newest_good_checkpoint

    chosen = newest_good_checkpoint(run.checkpoints, say)
    if chosen is None and (found := list_checkpoints(run.checkpoints)):
        raise RunDirError(
            f"cannot resume {run.path}: none of its {len(found)} checkpoints verifies: expected one intact "
            "checkpoint (--force starts over)"
        )
    return chosen


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
    except UsageError as error:
        return fail(PROG, error)
    overrides = list(args.overrides)
    if args.actors is not None:
        overrides.append(f"launch.actors={args.actors}")
    if args.rerun is not None:
        overrides.append(f"rerun.stream={args.rerun}")
    if args.backend is not None:
        overrides.append(f"launch.backend={args.backend}")
    if args.address is not None:
        overrides.append(f"launch.ray_address={args.address}")
    if args.ray_dashboard:
        overrides.append("launch.ray_dashboard=true")
    try:
        path = _run_dir(args)
        run = RunDir(path)
        config = run.read_config(overrides) if args.resume is not None else load_config(args.config, overrides)
    except (ConfigError, UsageError, RunDirError) as error:
        return fail(PROG, error)
    if args.print_config:
        sys.stdout.write(config_to_yaml(config))
        return 0
    ray_only = [flag for flag, used in (("--address", config.launch.ray_address is not None),
                                         ("--ray-dashboard", config.launch.ray_dashboard)) if used]  # fmt: skip
    if config.launch.backend != "ray" and ray_only:
        print(f"{PROG}: error: {ray_only[0]} with launch.backend = {config.launch.backend!r}: expected --backend ray",
              file=sys.stderr)  # fmt: skip
        return 2
    if config.launch.backend == "ray":
        if config.launch.ray_address is None:
            from trail.launch import use_local_ray_environment

            use_local_ray_environment()  # before ray is imported: it reads them then
        try:
            import ray  # noqa: F401
        except ImportError:
            needs = "expected `pip install -c requirements/constraints.txt -e .[ray]`"
            print(f"{PROG}: error: --backend ray needs Ray: {needs}", file=sys.stderr)
            return 2

    # torch, MuJoCo and Minari load only now, so --help, --print-config and usage errors stay fast.
    from trail.demos.datasets import check_user_task
    from trail.demos.episodes import DemoError
    from trail.device import resolve_device
    from trail.launch.rundir import ensure_demos, with_demo_paths
    from trail.tasks.gym_env import UserTaskError, is_user_task

    try:
        resolve_device(config.learner.device)
    except ValueError as error:
        print(f"{PROG}: error: learner.{error}", file=sys.stderr)
        return 2
    try:
        check_actors(config)
    except ValueError as error:
        return fail(PROG, error)
    notes: list[str] = []  # said once the display is up
    try:
        if config.replay.demos is not None:  # a named dataset must exist before the run dir is touched
            config = with_demo_paths(config, ensure_demos(config, run))  # absolute: resumable from any cwd
        if is_user_task(config.env.task):  # the user's env made once, checked, and its datasets against it
            datasets = [d for d in (config.replay.demos, config.replay.holdout_demos) if d]
            notes += [f"gymnasium's env checker: {warning}" for warning in check_user_task(config.env, datasets)]
        # What a resume reads is checked first (reading is safe beside a live run: its files are replaced
        # atomically). Then a resume or --force on a live run is refused before anything in it changes; a new
        # run locks once `prepare` has made its directory. The lock lives as long as this process.
        state = run.read_state() if args.resume is not None else {}  # a torn run.json: refused here
        resume_from = _resume_point(run, notes.append) if args.resume is not None else None
        lock = run.lock() if (args.resume is not None or args.force) and run.path.is_dir() else None
        run.prepare(resume=args.resume is not None, force=args.force)
        lock = lock or run.lock()
    except (RunDirError, DemoError, UserTaskError) as error:
        return fail(PROG, error)
    try:
        code, reason = _run(args, config, run, state, resume_from, notes)
    except OSError as error:  # a full disk under the launcher's own files: the roles are stopped by now
        code, reason = 1, f"the launcher stopped the run: {error.strerror or error} ({error.filename or run.path})"
    if code != 0:
        print(f"{PROG}: error: {reason}", file=sys.stderr)
    lock.release()
    return code


def _run(args: argparse.Namespace, config: Config, run: RunDir, state: dict, resume_from: Path | None,
         notes: list[str]) -> tuple[int, str]:  # fmt: skip
    """From a checked, locked run directory to the run's end: the exit code and why it ended."""
    from trail.demos.episodes import DemoError
    from trail.launch.local import run_local
    from trail.launch.rundir import ensure_demos
    from trail.learner.checkpoint import checkpoint_time, sweep_stale
    from trail.telemetry.metrics import rewind, superseded_file
    from trail.telemetry.proclog import setup_process_logging
    from trail.telemetry.status import StatusDisplay

    logger = setup_process_logging(run.logs, "launcher", capture_stderr=False)
    display = StatusDisplay()
    for note in notes:
        display.say(note)
    for stale in sweep_stale(run.checkpoints):
        display.say(f"removed {stale.name}, left by a checkpoint writer that was killed")
    run.write_config(config)
    try:
        demos = ensure_demos(config, run, workers=2, say=display.say)
    except DemoError as error:
        return 1, str(error)
    state["demos"] = {"train": demos.train, "holdout": demos.holdout}
    if args.resume is not None:
        state["resumes"] = int(state.get("resumes", 0)) + 1
        fresh = f"{run.path} has no checkpoint yet: the learner starts from scratch, keeping the run's files"
        display.say(f"resuming {run.path} from {resume_from}" if resume_from else fresh)
        since = checkpoint_time(resume_from) if resume_from is not None else 0.0
        if moved := rewind(run.metrics_file, since):  # the steps this resume redoes: their old rows go
            display.say(f"moved {moved} rows written after that checkpoint to {superseded_file(run.metrics_file)}")
    run.write_state(state)
    cfg = config.launch
    display.say(
        f"run {run.path}: {config.learner.method} on {config.env.task} ({config.env.observation}), "
        f"{cfg.actors} actors, until step {cfg.max_learner_steps} or {cfg.max_wall_seconds:g} s"
    )
    logger.info("starting the run in %s", run.path)
    if config.launch.backend == "ray":
        from trail.launch.ray_launch import run_ray

        code, reason = run_ray(config, run, resume_from=resume_from, display=display)
    else:
        code, reason = run_local(config, run, resume_from=resume_from, display=display)
    display.say(f"done (exit code {code}); metrics in {run.metrics_file}, checkpoints in {run.checkpoints}")
    return code, reason


if __name__ == "__main__":
    sys.exit(main())
