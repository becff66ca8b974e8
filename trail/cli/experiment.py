"""``trail-experiment``: run a task x method x seed matrix of `trail-launch` runs, resumably, and report it."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from trail.cli.common import Parser, UsageError, add_set_argument, fail

if TYPE_CHECKING:
    from trail.experiments.archive import Archive
    from trail.experiments.spec import ExperimentSpec

PROG = "trail-experiment"
SPEC_FILE = "experiment.yaml"
_MATRIX_FLAGS = ("tasks", "methods", "seeds", "budget", "parallel", "backend")


def parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog=PROG,
        description="Run every task x method x seed combination as a trail-launch run in DIR/<task>/<method>/seed<k>/, "
        "then write DIR/report.md (success table, learning curves, discriminator and AES analyses). Re-running the "
        "same command skips finished runs and resumes unfinished ones.",
    )
    parser.add_argument("--spec", metavar="FILE", help="a matrix spec, e.g. configs/experiments/diagnostic.yaml")
    parser.add_argument("--tasks", metavar="LIST", help="comma-separated tasks, e.g. jaco/lift,jaco/lift_distracted")
    parser.add_argument("--methods", metavar="LIST", help="comma-separated method configs, e.g. trail,gail,gail_aes")
    parser.add_argument("--seeds", metavar="N", help="number of seeds (0 .. N-1)")
    parser.add_argument("--budget", metavar="B", help="per run: 2h, 30m, 600s, 20000steps, or both (20000steps,30m)")
    parser.add_argument("--parallel", type=int, metavar="K", help="runs at a time (default 1)")
    parser.add_argument("--backend", choices=("local", "ray"), help="where runs execute: local (the default, "
                        "--parallel at a time) or ray: each run on a Ray cluster, as many at once as its CPUs hold "
                        "(docs/cluster.md)")  # fmt: skip
    parser.add_argument("--address", metavar="auto|HOST:PORT", help="--backend ray: the cluster to join (default: "
                        "a Ray head started here for the matrix, loopback only)")  # fmt: skip
    add_set_argument(parser, "overrides", "a config override for every run, e.g. --set learner.batch_size=64")
    parser.add_argument("--out", metavar="DIR", help="the experiment directory")
    parser.add_argument(
        "--report",
        metavar="DIR",
        help="only (re)write DIR/report.md from the runs in DIR, or "
        "from an archive (DIR holding runs/ and experiment.yaml, e.g. results/<spec name>)",
    )
    parser.add_argument(
        "--archive",
        metavar="DIR",
        help="where finished runs' summaries are kept and looked up "
        "(default results/<spec name>, for a matrix given by --spec or stored with its name)",
    )
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="run every run into --out afresh: read no archive and write none (to reproduce a published result "
        "without touching it; resume with the same command)",
    )
    parser.add_argument(
        "--compare",
        metavar="DIR",
        help="set the runs in DIR (an --out run with --fresh) beside the published archive (--archive, default "
        "results/<spec name>): per run the published final success, the rerun's, and whether they differ by no "
        "more than the published seeds do; writes DIR/compare.md and DIR/compare.json",
    )
    parser.add_argument("--dry-run", action="store_true", help="print what each run would do and exit")
    return parser


def _spec_data(args: argparse.Namespace, out: Path) -> tuple[dict[str, Any], list[Path]]:
    """The matrix as plain data: the spec file (or DIR's stored spec), command-line values on top."""
    from trail.experiments.spec import flatten_sections, read_spec_file

    stored = out / SPEC_FILE
    dirs: list[Path] = []
    if args.spec:
        path = Path(args.spec)
        data = read_spec_file(path)
        data.setdefault("name", path.stem)
        dirs = [path.parent, path.parent.parent]
    elif stored.is_file():  # resuming: the stored matrix (flags that change it are refused by _check_stored)
        data = read_spec_file(stored)
    else:
        data = {}
    for flag in _MATRIX_FLAGS:
        value = getattr(args, flag)
        if value is None:
            continue
        if flag == "methods" and args.spec and isinstance(data.get("methods"), dict):
            data["methods"] = _some_methods(data["methods"], value, args.spec)  # a part of the spec's matrix
        else:
            data[flag] = value
    for override in args.overrides:
        if override.partition("=")[0].strip() == "env.task":  # each run's task comes from the matrix
            raise UsageError(f"--set {override}: the task is the matrix's: expected --tasks LIST instead")
    if args.overrides:
        spec_set = data.get("set") or []
        if isinstance(spec_set, dict):  # a spec's config sections: as section.key=value, so the flags go after
            spec_set = flatten_sections(spec_set)
        data["set"] = [*spec_set, *args.overrides]
    return data, dirs


def _some_methods(methods: dict[str, Any], names: str, spec: str) -> dict[str, Any]:
    """The spec's methods named in `names` (comma-separated), in the spec's order."""
    wanted = [name for name in names.split(",") if name]
    unknown = [name for name in wanted if name not in methods]
    if unknown or not wanted:
        raise UsageError(f"--methods {names}: expected names of {spec}'s methods: {', '.join(methods)}")
    return {name: entry for name, entry in methods.items() if name in wanted}


def _archive(args: argparse.Namespace, spec: ExperimentSpec, report: Path | None) -> Archive | None:
    """The archive to keep and read records in: --archive, a --report DIR that is one, or results/<spec name>."""
    from trail.experiments.archive import RUNS, Archive

    if args.archive:
        return Archive(Path(args.archive))
    if report is not None and (report / RUNS).is_dir():
        return Archive(report)
    return Archive(Path("results") / spec.name) if spec.name else None


def _check_stored(out: Path, spec: ExperimentSpec) -> None:
    """An experiment directory belongs to one matrix: refuse to run a different one in it."""
    from trail.experiments.spec import build_spec, config_dirs, read_spec_file

    stored = out / SPEC_FILE
    if not stored.is_file():
        return
    old = yaml.safe_load(build_spec(read_spec_file(stored), config_dirs()).to_yaml())
    new = yaml.safe_load(spec.to_yaml())
    where = ("parallel", "backend")  # how and where its runs execute, not what the matrix is
    changed = sorted(key for key in set(old) | set(new) if key not in where and old.get(key) != new.get(key))
    if changed:
        raise UsageError(
            f"{out} holds another experiment ({', '.join(changed)} differ from its {SPEC_FILE}): expected the same "
            f"matrix (re-run with just --out {out} to resume it) or a new --out directory"
        )


def _compare(spec: ExperimentSpec, out: Path, archive: Archive | None) -> int:
    """--compare DIR: the table of DIR's runs beside the archive, printed and written into DIR."""
    from trail.experiments.compare import write_comparison

    if archive is None or not archive.root.is_dir():
        where = "none" if archive is None else str(archive.root)
        print(f"{PROG}: error: --compare {out}: no published archive to compare with ({where}): expected "
              "--archive DIR", file=sys.stderr)  # fmt: skip
        return 2
    path, lines = write_comparison(spec, out, archive)
    print("\n".join(lines))
    print(f"wrote {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from trail.experiments.spec import SpecError, build_spec, config_dirs, read_spec_file

    try:
        args = parser().parse_args(argv)
        given = [flag for flag in ("out", "report", "compare") if getattr(args, flag)]
        if len(given) > 1:
            raise UsageError(f"--{' and --'.join(given)} exclude each other: expected one of --out DIR, --report DIR "
                             "or --compare DIR")  # fmt: skip
        if not given:
            raise UsageError("expected --out DIR (the experiment directory), --report DIR or --compare DIR")
        if args.fresh and args.archive:
            raise UsageError(f"--fresh reads and writes no archive: expected no --archive (given {args.archive})")
        out = Path(getattr(args, given[0]))
        if args.report or args.compare:
            if not (out / SPEC_FILE).is_file():
                raise UsageError(f"--{given[0]} {out}: it holds no {SPEC_FILE}: expected the --out of a "
                                 "trail-experiment")  # fmt: skip
            data, dirs = _spec_data(argparse.Namespace(**{**vars(args), "spec": str(out / SPEC_FILE)}), out)
        else:
            data, dirs = _spec_data(args, out)
        spec = build_spec(data, config_dirs(dirs))
        whole = build_spec({**data, "methods": read_spec_file(Path(args.spec))["methods"]}, config_dirs(dirs)) \
            if args.spec and args.methods else spec  # fmt: skip
        if args.address is not None and spec.backend != "ray":
            raise UsageError(f"--address {args.address} with backend {spec.backend}: expected --backend ray")
        if args.out:
            _check_stored(out, spec)
    except (UsageError, SpecError) as error:
        return fail(PROG, error)
    from trail.experiments.report import write_report

    archive = None if args.fresh else _archive(args, spec, out if args.report else None)
    if args.compare:
        return _compare(spec, out, archive)
    if args.report:
        print(f"wrote {write_report(spec, out, archive, as_archived=True)}")
        return 0
    from trail.experiments.runner import ExperimentRunner, launch_command, plan_run

    try:
        plans = [plan_run(spec, run, archive) for run in spec.runs(out)]
    except SpecError as error:
        return fail(PROG, error)
    if args.dry_run:
        for plan in plans:
            if plan.action == "skip":
                print(f"{plan.run.label}: skip ({'in the archive' if plan.archived else 'finished in ' + str(out)})")
            else:
                command = " ".join(launch_command(plan, ("<demos>", "<holdout demos>")))
                print(f"{plan.run.label}: {plan.action} {command}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    (out / SPEC_FILE).write_text(spec.to_yaml())
    if archive is not None and args.spec:  # the archive holds the whole matrix of the spec file
        archive.root.mkdir(parents=True, exist_ok=True)
        (archive.root / SPEC_FILE).write_text(dataclasses.replace(whole, backend="local").to_yaml())  # not where
    cells = None
    if spec.backend == "ray":
        try:
            cells = _join_ray(args.address, plans)
        except UsageError as error:
            return fail(PROG, error)
    runner = ExperimentRunner(spec, out, archive=archive, cells=cells)
    at_once = f"{spec.parallel} at a time" if cells is None else f"on Ray at {cells.address} ({cells.cpus:g} CPUs)"
    runner.say(f"{len(plans)} runs in {out}: {', '.join(spec.tasks)} x {', '.join(m.name for m in spec.methods)},"
               f" {at_once}; archive {archive.root if archive else 'none'}")  # fmt: skip
    try:
        code = runner.run(plans)
    finally:
        if cells is not None:
            cells.close()
    runner.say(f"report: {write_report(spec, out, archive)}")
    return code


def _join_ray(address: str | None, plans: list[Any]) -> Any:
    """The Ray cluster the cells run on; a UsageError when Ray is missing or a cell needs more CPUs than it has."""
    import importlib.util

    if importlib.util.find_spec("ray") is None:  # not imported here: Ray reads its environment when imported
        raise UsageError("--backend ray needs Ray: expected `pip install -c requirements/constraints.txt -e .[ray]`")
    from trail.experiments.ray_cells import demand, join

    cells = join(address)
    for plan in plans:
        if plan.action != "skip" and demand(plan.config) > cells.cpus:
            cells.close()
            raise UsageError(f"{plan.run.label} needs {demand(plan.config):g} Ray CPUs (launch.actors, actor_cpus, "
                             f"learner_cpus), the cluster at {cells.address} has {cells.cpus:g}")  # fmt: skip
    return cells


if __name__ == "__main__":
    sys.exit(main())
