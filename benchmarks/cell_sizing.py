"""The CPU one matrix cell uses, role by role, at a spec's settings, and what that makes of a Ray node and cluster.

Runs one cell of a matrix spec (default configs/experiments/diagnostic_features.yaml, its first task, the method
`--method`, seed 0) as the matrix would (`trail-launch`, the spec's overrides), for `--steps` learner steps,
sampling each role's CPU time (psutil, the role's process and its children) once a second. Over the window from
`--skip` learner steps (after the replay's warm-up) to the end it reports each role's cores (CPU seconds over
wall seconds), the cell's total, its learner steps per second, and the ratio of the cell's cores to this
machine's (the baseline, counted in the same run: os.cpu_count(), with the load average before the start).

The sizing follows from those. Ray packs a cell by what it reserves (launch.actors x actor_cpus + learner_cpus +
actor_cpus for the evaluator), so a node of N cores holds floor(N / reserved) cells. Where a cell used all of
this machine's cores, it was short of CPU here, and a cell given its reservation runs at least as fast: a matrix
of C cells on K such nodes takes at most ceil(C / (K x per node)) times one cell's time at the budget here.

    MUJOCO_GL=egl python benchmarks/cell_sizing.py [--spec FILE] [--method trail_random] [--steps 3000]
        [--skip 1000] [--cores 8 16 32 64] [--nodes 1 4 16] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

from trail.experiments.ray_cells import demand
from trail.experiments.runner import launch_command, plan_run, shared_demos
from trail.experiments.spec import build_spec, config_dirs, read_spec_file
from trail.telemetry.metrics import MetricsFollower

ROOT = Path(__file__).resolve().parents[1]


def _cpu_seconds(pid: int) -> float | None:
    """User and system CPU seconds of a process and its live children (None once it is gone)."""
    try:
        process = psutil.Process(pid)
        total = sum(process.cpu_times()[:2])
        for child in process.children(recursive=True):
            try:
                total += sum(child.cpu_times()[:2])
            except psutil.NoSuchProcess:
                continue
        return total
    except psutil.NoSuchProcess:
        return None


def measure(spec_file: Path, method: str, steps: int, skip: int, out: Path) -> dict[str, Any]:
    data = read_spec_file(spec_file)
    spec = build_spec({**data, "seeds": 1, "budget": f"{steps}steps"}, config_dirs([spec_file.parent]))
    [run] = [r for r in spec.runs(out) if r.method.name == method and r.task == spec.tasks[0]]
    plan = plan_run(spec, run)
    command = launch_command(plan, shared_demos(plan.config, out, print))
    load_before = os.getloadavg()
    launcher = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    follower, step = MetricsFollower(run.path / "metrics.jsonl"), 0
    start: dict[str, float] | None = None
    last: dict[str, float] = {}
    started_at = ended_at = start_step = end_step = 0.0
    while launcher.poll() is None:
        time.sleep(1.0)
        for row in follower.new_rows():
            if row.get("role") == "learner" and row.get("learner_step") is not None:
                step = int(row["learner_step"])
        try:
            pids = json.loads((run.path / "processes.json").read_text())
        except (OSError, ValueError):
            continue
        now = {name: seconds for name, pid in pids.items() if (seconds := _cpu_seconds(pid)) is not None}
        own = _cpu_seconds(launcher.pid)  # the launcher with every role under it
        if start is None and step >= skip and set(pids) <= set(now) and own is not None:
            start, started_at, start_step = dict(now), time.monotonic(), step
            start["all"] = own or 0.0
        # the window ends at the last sample that still saw every role of its start alive: once a role has
        # exited, its CPU time no longer counts under the launcher
        if start is not None and step > start_step and set(start) - {"all"} <= set(now) and own is not None:
            last, ended_at, end_step = dict(now), time.monotonic(), step
            last["all"] = own
    if start is None or not last:
        raise SystemExit(f"cell_sizing: the run ended (code {launcher.returncode}) before learner step {skip}")
    wall = ended_at - started_at
    if any(last[name] < start[name] for name in start if name in last):
        raise SystemExit("cell_sizing: a role restarted inside the window (its CPU time went down): run it again")
    roles = {name: (last[name] - start[name]) / wall for name in last if name in start and name != "all"}
    total = (last["all"] - start["all"]) / wall
    roles["launcher"] = total - sum(roles.values())  # its own threads: supervision, the recorder, the trackers
    cores = os.cpu_count() or 1
    return {
        "spec": str(spec_file.relative_to(ROOT) if spec_file.is_relative_to(ROOT) else spec_file),
        "method": method, "task": run.task, "window_learner_steps": end_step - start_step, "window_seconds": wall,
        "learner_steps_per_second": (end_step - start_step) / wall, "cores_by_role": roles,
        "cell_cores": total, "machine_cores": cores, "ratio_to_machine": total / cores,
        "reserved_ray_cpus": demand(plan.config), "load_average_before": load_before,
        "machine": f"{platform.processor() or platform.machine()}, {cores} cores",
    }  # fmt: skip


def measured_reservation(result: dict[str, Any]) -> dict[str, float]:
    """launch.actor_cpus and learner_cpus at what the roles used here, rounded up to a twentieth of a core (an
    actor's and the evaluator's the larger of theirs), and the Ray CPUs a cell then reserves."""
    roles = result["cores_by_role"]
    up = lambda cores: max(math.ceil(cores * 20 - 1e-9) / 20, 0.05)  # noqa: E731
    actor = up(max(v for k, v in roles.items() if k.startswith("actor-") or k == "evaluator"))
    learner = up(roles["learner"])
    actors = sum(1 for k in roles if k.startswith("actor-"))
    evaluator = actor if "evaluator" in roles else 0.0
    return {"actor_cpus": actor, "learner_cpus": learner, "reserved": actors * actor + learner + evaluator + 0.01}


def sizing(result: dict[str, Any], cells: int, budget_steps: int, cores: list[int], nodes: list[int],
           reserved: float) -> list[str]:  # fmt: skip
    """The lines that say how many cells a node holds and how long the matrix takes on K nodes when Ray reserves
    `reserved` CPUs a cell."""
    cell_seconds = budget_steps / result["learner_steps_per_second"]
    lines = [f"one cell here: {result['cell_cores']:.2f} cores of {result['machine_cores']} (ratio "
             f"{result['ratio_to_machine']:.2f}), {result['learner_steps_per_second']:.1f} learner steps/s: "
             f"{cell_seconds / 60:.0f} min at {budget_steps} steps; Ray reserves {reserved:g} CPUs a cell"]  # fmt: skip
    for n in cores:
        per_node = math.floor(n / reserved)
        times = ", ".join(f"{k} nodes {math.ceil(cells / max(k * per_node, 1)) * cell_seconds / 3600:.1f} h"
                          for k in nodes)  # fmt: skip
        lines.append(f"a {n}-core node holds {per_node} cells; {cells} cells take at most: {times}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "configs" / "experiments" / "diagnostic_features.yaml")
    parser.add_argument("--method", default="trail_random")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--skip", type=int, default=1000)
    parser.add_argument("--cores", type=int, nargs="+", default=[8, 16, 32, 64])
    parser.add_argument("--nodes", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        result = measure(args.spec.resolve(), args.method, args.steps, args.skip, Path(tmp))
    data = read_spec_file(args.spec.resolve())
    spec = build_spec(data, config_dirs([args.spec.resolve().parent]))
    cells = len(spec.runs(Path(".")))
    budget = spec.budget.learner_steps or args.steps
    for name, value in sorted(result["cores_by_role"].items()):
        print(f"{name:>12}: {value:.2f} cores")
    lines = sizing(result, cells, budget, args.cores, args.nodes, result["reserved_ray_cpus"])
    fitted = measured_reservation(result)
    lines.append(f"at launch.actor_cpus={fitted['actor_cpus']:g} launch.learner_cpus={fitted['learner_cpus']:g} "
                 "(what the roles used here):")  # fmt: skip
    lines += sizing(result, cells, budget, args.cores, args.nodes, fitted["reserved"])[1:]
    print("\n".join(lines))
    if args.json is not None:
        args.json.write_text(json.dumps({**result, "cells": cells, "budget_steps": budget, "measured": fitted,
                                         "sizing": lines},
                                        indent=1) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
