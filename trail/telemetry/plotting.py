"""Paper-style learning curves from runs' metrics.jsonl: one curve per method and task, seeds averaged.

Evaluator rows give the metric at a learner step; the actor steps at that step come from the learner rows.
Figures are drawn with matplotlib's Agg canvas directly (no pyplot), so no window ever opens.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from trail.config import Config, ConfigError, uses_discriminator
from trail.launch.rundir import RunDir
from trail.telemetry.metrics import read_metrics

METRICS = {"eval_return": "evaluation return", "eval_success": "evaluation success rate"}
DPI = 100  # figsize is size / DPI inches, so the PNG has exactly the requested pixels
GRID_POINTS = 200
WALL_MINUTES_AFTER = 180.0  # wall time axes longer than this many seconds are drawn in minutes


class PlotError(ValueError):
    """A run that cannot be plotted; the message is one line naming the path."""


@dataclasses.dataclass(frozen=True)
class RunCurve:
    """One run's metric at each evaluation, against actor steps and against wall seconds since its first row."""

    label: str
    task: str
    seed: int
    path: Path
    actor_steps: np.ndarray
    wall_seconds: np.ndarray
    y: np.ndarray


@dataclasses.dataclass(frozen=True)
class MeanCurve:
    """Seeds interpolated onto one grid: their mean and the min-max band."""

    x: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def method_label(config: Config) -> str:
    """The method a config runs, named as configs/*.yaml name it (trail_random, gail_aes, gail_spectral, ...)."""
    method = config.learner.method
    if not uses_discriminator(config):
        return method  # actor early stopping needs D(s): these methods always run full episodes
    parts = [method]
    if method == "trail" and config.replay.constraint_source != "early":
        parts.append(config.replay.constraint_source)  # trail_random, trail_branches
    usual = "adaptive" if method == "trail" else "none"  # what configs/trail.yaml and configs/gail.yaml set
    stopping = config.actor.early_stopping
    if stopping != usual:
        parts.append({"adaptive": "aes", "fixed": "fixed_es", "none": "no_aes"}[stopping])
    if config.discriminator.spectral_norm:
        parts.append("spectral")
    return "_".join(parts)


def actor_steps_at(learner_rows: Sequence[dict[str, Any]], learner_steps: np.ndarray) -> np.ndarray:
    """Actor steps at each learner step, linear between learner rows; 0 before the first, the last after it."""
    logged: dict[int, float] = {}
    for row in learner_rows:
        if row.get("learner_step") is not None and row.get("actor_steps") is not None:
            logged[int(row["learner_step"])] = float(row["actor_steps"])  # a resumed run's later row wins
    if not logged:
        return np.zeros(len(learner_steps))
    steps = sorted(logged)
    return np.interp(learner_steps, steps, [logged[step] for step in steps], left=0.0)


def load_curve(run_dir: str | Path, metric: str = "eval_return") -> RunCurve:
    """A run directory's curve of `metric`; PlotError (or RunDirError) when it has nothing to plot."""
    run = RunDir(run_dir)
    if not run.path.is_dir():
        raise PlotError(f"run directory {run.path} does not exist: expected a directory holding config.yaml")
    try:
        config = run.read_config()
    except ConfigError as error:
        raise PlotError(f"{run.config_file}: {error}") from None
    if not run.metrics_file.is_file():
        raise PlotError(f"{run.metrics_file} does not exist: expected the metrics of a launched run")
    rows = [row for row in read_metrics(run.metrics_file) if isinstance(row.get("time"), int | float)]
    evaluations = [row for row in rows if row.get("role") == "evaluator" and row.get(metric) is not None]
    if not evaluations:
        expected = "expected a run that has been evaluated at least once"
        raise PlotError(f"{run.metrics_file} has no evaluator rows with {metric}: {expected}")
    start = min(row["time"] for row in rows)
    learner_steps = np.array([float(row.get("learner_step") or 0) for row in evaluations])
    learner_rows = [row for row in rows if row.get("role") == "learner"]
    return RunCurve(
        label=method_label(config),
        task=config.env.task,
        seed=config.launch.seed,
        path=run.path,
        actor_steps=actor_steps_at(learner_rows, learner_steps),
        wall_seconds=np.array([row["time"] - start for row in evaluations], dtype=float),
        y=np.array([float(row[metric]) for row in evaluations]),
    )


def group_curves(curves: Sequence[RunCurve]) -> dict[tuple[str, str], list[RunCurve]]:
    """Runs by (task, method label): the runs of one key are seeds of one curve. Keys sorted."""
    groups: dict[tuple[str, str], list[RunCurve]] = {}
    for curve in curves:
        groups.setdefault((curve.task, curve.label), []).append(curve)
    return dict(sorted(groups.items()))


def mean_curve(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray], points: int = GRID_POINTS) -> MeanCurve:
    """Each seed interpolated onto a grid over the x range every seed covers, then averaged."""
    ordered = [(np.asarray(x, float)[order], np.asarray(y, float)[order])
               for x, y in zip(xs, ys, strict=True) for order in [np.argsort(x, kind="stable")]]  # fmt: skip
    lo, hi = max(x[0] for x, _ in ordered), min(x[-1] for x, _ in ordered)
    if lo > hi:
        raise PlotError(f"seeds cover disjoint x ranges ({lo:g} > {hi:g}): expected overlapping runs to average")
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    stacked = np.stack([np.interp(grid, x, y) for x, y in ordered])
    return MeanCurve(grid, stacked.mean(axis=0), stacked.min(axis=0), stacked.max(axis=0))


def _legend(task: str, label: str, runs: Sequence[RunCurve], many_tasks: bool) -> str:
    name = f"{task}: {label}" if many_tasks else label
    if len(runs) == 1:
        return f"{name} (seed {runs[0].seed})"
    return f"{name} ({len(runs)} seeds: mean, min–max)"


def _mean_or_error(xs: Sequence[np.ndarray], runs: Sequence[RunCurve], axis: str) -> MeanCurve:
    try:
        return mean_curve(xs, [run.y for run in runs])
    except PlotError as error:
        paths = ", ".join(str(run.path) for run in runs)
        raise PlotError(f"runs {paths} share no range of {axis}: {error}") from None


def plot_curves(
    curves: Sequence[RunCurve], out: str | Path, size: tuple[int, int] = (1400, 500), metric: str = "eval_return"
) -> None:
    """Write a PNG of exactly `size` pixels: `metric` against actor steps (left) and wall time (right)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = group_curves(curves)
    tasks = sorted({task for task, _ in groups})
    labels = sorted({label for _, label in groups})
    wall_max = max(float(curve.wall_seconds.max()) for curve in curves)
    minutes = wall_max > WALL_MINUTES_AFTER
    figure = Figure(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    steps_axes, wall_axes = figure.subplots(1, 2, sharey=True)
    for (task, label), runs in groups.items():
        color = f"C{labels.index(label) % 10}"
        style = ["-", "--", ":", "-."][tasks.index(task) % 4]
        legend = _legend(task, label, runs, len(tasks) > 1)
        for axes, xs, axis in (
            (steps_axes, [run.actor_steps for run in runs], "actor steps"),
            (wall_axes, [run.wall_seconds / (60.0 if minutes else 1.0) for run in runs], "wall time"),
        ):
            mean = _mean_or_error(xs, runs, axis)
            marker = "o" if len(mean.x) == 1 else None  # a lone evaluation would otherwise not show
            axes.plot(mean.x, mean.mean, color=color, linestyle=style, marker=marker, label=legend)
            if len(runs) > 1:
                axes.fill_between(mean.x, mean.low, mean.high, color=color, alpha=0.2, linewidth=0)
    name = METRICS.get(metric, metric)
    for axes in (steps_axes, wall_axes):
        axes.grid(alpha=0.3)
    steps_axes.set_xlabel("actor steps (all actors)")
    wall_axes.set_xlabel(f"wall time ({'minutes' if minutes else 'seconds'} since the run's first row)")
    steps_axes.set_ylabel(name)
    if metric == "eval_success":
        steps_axes.set_ylim(-0.05, 1.05)
    steps_axes.legend(loc="best", fontsize="small")
    figure.suptitle(f"{', '.join(tasks)} — {name}")
    save_png(figure, out)


def save_png(figure: Any, out: str | Path) -> None:
    """Write a matplotlib figure as a PNG atomically (a staging file, then a rename): no torn file on a crash."""
    path = Path(out)
    staging = path.with_name(f".{path.stem}.tmp-{os.getpid()}.png")
    try:
        figure.savefig(staging, dpi=DPI, format="png")  # never bbox_inches="tight": it changes the size
        os.replace(staging, path)
    finally:
        staging.unlink(missing_ok=True)


@dataclasses.dataclass(frozen=True)
class SeedSeries:
    """One seed's figure against learner steps, for a panel of its method."""

    method: str
    seed: int
    steps: np.ndarray
    values: np.ndarray


def plot_method_panels(
    series: Sequence[SeedSeries], out: str | Path, *, ylabel: str, title: str, ylim: tuple[float, float] | None = None,
    reference: float | None = None,
) -> None:  # fmt: skip
    """One panel per method (in first-seen order): each seed a thin line, their mean a thick one; `reference` a
    dotted horizontal line (a bar to clear, say)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    methods = list(dict.fromkeys(s.method for s in series))
    if not methods:
        raise PlotError(f"{out}: no series to plot")
    columns = min(len(methods), 4)
    rows = -(-len(methods) // columns)
    figure = Figure(figsize=(450 * columns / DPI, 320 * rows / DPI + 0.6), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    grid = np.atleast_1d(figure.subplots(rows, columns, sharex=True, sharey=True, squeeze=False).ravel())
    for index, method in enumerate(methods):
        axes, color = grid[index], f"C{index % 10}"
        seeds = [s for s in series if s.method == method and len(s.steps)]
        for s in seeds:
            axes.plot(s.steps, s.values, color=color, linewidth=0.8, alpha=0.6)
        if len(seeds) > 1:
            try:
                mean = mean_curve([s.steps for s in seeds], [s.values for s in seeds])
                axes.plot(mean.x, mean.mean, color=color, linewidth=2.6, label=f"mean of {len(seeds)} seeds")
            except PlotError:
                pass  # seeds with no common range: the thin lines alone
        if reference is not None:
            axes.axhline(reference, color="0.4", linestyle=":", linewidth=1)
        axes.set_title(f"{method} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''})", fontsize="medium")
        axes.grid(alpha=0.3)
        if ylim is not None:
            axes.set_ylim(*ylim)
        if index % columns == 0:
            axes.set_ylabel(ylabel)
        if index >= len(methods) - columns:
            axes.set_xlabel("learner steps")
    for axes in grid[len(methods) :]:
        axes.set_visible(False)
    figure.suptitle(title)
    save_png(figure, out)
