"""``DIR/report.md`` of an experiment: success table, learning curves, discriminator and AES analyses;
``DIR/report.json`` holds the per-seed figures for scripts.

Everything is read back from the run directories, so a report can be written at any time (also while
runs are unfinished: those cells say so) and rewritten after more runs finish.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from trail.config import ConfigError, load_config, uses_discriminator
from trail.experiments.analysis import (
    CONSTRAINT_STATE,
    Reliance,
    RunSummary,
    appearance_reliance,
    demo_score_curve,
    expert_progress,
    mean_std,
    stop_step_quantiles,
    summarize_run,
)
from trail.experiments.spec import ExperimentSpec, MethodSpec, RunSpec
from trail.plotting import DPI, PlotError, RunCurve, load_curve, mean_curve, plot_curves, save_png
from trail.rundir import RunDir, RunDirError

PROGRESS_FRAMES = (1, 2, 5, 10, 20)


def _slug(task: str) -> str:
    return task.replace("/", "-")


def _cell(stats: tuple[float, float, int] | None, digits: int = 2) -> str:
    if stats is None:
        return "–"
    mean, std, count = stats
    return f"{mean:.{digits}f} ± {std:.{digits}f} (n={count})"


def _machine() -> str:
    import torch

    cores = f"{os.cpu_count()} CPU cores"
    return f"{platform.node() or 'this machine'}: {cores}, {platform.platform()}, torch {torch.__version__}"


def _summaries(runs: Sequence[RunSpec]) -> dict[RunSpec, RunSummary]:
    result = {}
    for run in runs:
        if RunDir(run.path).config_file.is_file():
            end = RunDir(run.path).read_state().get("end") or {}
            result[run] = summarize_run(run.path, complete=bool(end.get("complete")))
    return result


def _group(spec: ExperimentSpec, summaries: dict[RunSpec, RunSummary]) -> dict[tuple[str, str], list[RunSummary]]:
    groups: dict[tuple[str, str], list[RunSummary]] = {}
    for task in spec.tasks:
        for method in spec.methods:
            groups[(task, method.name)] = [s for r, s in summaries.items() if r.task == task and r.method == method]
    return groups


def _success_table(spec: ExperimentSpec, groups: dict[tuple[str, str], list[RunSummary]]) -> list[str]:
    lines = ["| task | method | final success | best success | learner steps | actor steps | runs complete |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (task, method), runs in groups.items():
        steps = mean_std(r.learner_step for r in runs)
        actor = mean_std(r.actor_steps for r in runs)
        done = sum(r.complete for r in runs)
        if not (steps and actor):
            lines.append(f"| {task} | {method} | – | – | – | – | 0/{len(spec.seeds)} |")
            continue
        lines.append(
            f"| {task} | {method} | {_cell(mean_std(r.final_success for r in runs))} "
            f"| {_cell(mean_std(r.best_success for r in runs))} | {steps[0]:.0f} | {actor[0]:.0f} "
            f"| {done}/{len(spec.seeds)} |"
        )
    return lines


def _discriminator_table(groups: dict[tuple[str, str], list[RunSummary]]) -> list[str]:
    lines = ["| task | method | D accuracy (expert vs agent) | D on train demos "
             "| D on held-out demos | gap (train − held-out) | D on agent frames |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (task, method), runs in groups.items():
        if not any(r.d_train is not None for r in runs):
            continue
        gaps = [None if r.d_train is None or r.d_holdout is None else r.d_train - r.d_holdout for r in runs]
        lines.append(
            f"| {task} | {method} | {_cell(mean_std(r.accuracy for r in runs))} "
            f"| {_cell(mean_std(r.d_train for r in runs), 3)} "
            f"| {_cell(mean_std(r.d_holdout for r in runs), 3)} | {_cell(mean_std(gaps), 3)} "
            f"| {_cell(mean_std(r.d_agent for r in runs), 4)} |"
        )
    return lines if len(lines) > 2 else []


def _constraint_table(groups: dict[tuple[str, str], list[RunSummary]]) -> list[str]:
    lines = ["| task | method | constraining-set accuracy | share of steps active | logit gap (expert − agent set) "
             "| expert set's mean logit | agent set's mean logit | gradient norm on D |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (task, method), runs in groups.items():
        if not any(r.constraint_active_share is not None for r in runs):
            continue
        cells = [mean_std(r.constraint_accuracy for r in runs), mean_std(r.constraint_active_share for r in runs),
                 *(mean_std(getattr(r, key) for r in runs) for key in CONSTRAINT_STATE[1:])]  # fmt: skip
        lines.append(f"| {task} | {method} | " + " | ".join(_cell(cell, 3) for cell in cells) + " |")
    return lines if len(lines) > 2 else []


def _reliance_table(spec: ExperimentSpec, reliance: dict[RunSpec, Reliance | None]) -> list[str]:
    """D on demonstrations as recorded vs replayed in the agent's body (only when the two bodies differ)."""
    lines = ["| task | method | D on demos, as recorded | D on the same demos in the agent's body |",
             "|---|---|---|---|"]  # fmt: skip
    for task in spec.tasks:
        for method in spec.methods:
            found = [f for r, f in reliance.items() if r.task == task and r.method == method and f is not None]
            if found:
                recorded = _cell(mean_std(f.recorded for f in found), 3)
                lines.append(
                    f"| {task} | {method.name} | {recorded} | {_cell(mean_std(f.agent_body for f in found), 3)} |"
                )
    return lines if len(lines) > 2 else []


def _aes_table(groups: dict[tuple[str, str], list[RunSummary]]) -> list[str]:
    lines = ["| task | method | actor episodes | ended by AES | stop step: 25% / median / 75% | min–max |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for (task, method), runs in groups.items():
        episodes = sum(r.episodes for r in runs)
        stops = [step for r in runs for step in r.stop_steps]
        early = sum(r.early_stops for r in runs)
        if not early:
            continue
        quartiles = stop_step_quantiles(stops)
        spread = "–" if quartiles is None else " / ".join(f"{q:.0f}" for q in quartiles)
        extremes = f"{min(stops)}–{max(stops)}" if stops else "–"
        lines.append(f"| {task} | {method} | {episodes} | {early / max(episodes, 1):.0%} | {spread} | {extremes} |")
    return lines if len(lines) > 2 else []


def _curves(spec: ExperimentSpec, runs: Sequence[RunSpec], out: Path) -> list[str]:
    lines = []
    for task in spec.tasks:
        curves: list[RunCurve] = []
        for run in runs:
            if run.task != task:
                continue
            try:
                curves.append(dataclasses.replace(load_curve(run.path, "eval_success"), label=run.method.name))
            except (PlotError, RunDirError, ConfigError):
                continue  # not evaluated yet
        if curves:
            name = f"curves-{_slug(task)}.png"
            plot_curves(curves, out / name, metric="eval_success")
            lines.append(f"![{task}: evaluation success]({name})")
    return lines


def _demo_scores(spec: ExperimentSpec, runs: Sequence[RunSpec], out: Path) -> list[str]:
    """Figure 10: mean D(s) on training vs held-out demonstrations over training, one panel per task."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    lines = []
    for task in spec.tasks:
        by_method: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        for run in runs:
            curve = demo_score_curve(run.path) if run.task == task else None
            if curve is not None:
                by_method.setdefault(run.method.name, []).append(curve)
        if not by_method:
            continue
        figure = Figure(figsize=(900 / DPI, 450 / DPI), dpi=DPI, layout="constrained")
        FigureCanvasAgg(figure)
        axes = figure.subplots()
        for index, (method, curves) in enumerate(sorted(by_method.items())):
            for column, style, which in ((1, "-", "train"), (2, "--", "held-out")):
                try:
                    mean = mean_curve([c[0] for c in curves], [c[column] for c in curves])
                except PlotError:
                    continue
                axes.plot(mean.x, mean.mean, color=f"C{index % 10}", linestyle=style,
                          label=f"{method}: {which} demos ({len(curves)} seeds)")  # fmt: skip
        axes.set_xlabel("learner step")
        axes.set_ylabel("mean D(s) on demonstration frames")
        axes.set_ylim(-0.02, 1.02)
        axes.grid(alpha=0.3)
        axes.legend(fontsize="small")
        figure.suptitle(f"{task}: discriminator on training vs held-out demonstrations")
        name = f"demo-scores-{_slug(task)}.png"
        save_png(figure, out / name)
        lines.append(f"![{task}: D on training vs held-out demos]({name})")
    return lines


def _progress_table(spec: ExperimentSpec, runs: Sequence[RunSpec]) -> list[str]:
    """The expert's progress within the first K frames, from each task's training demonstrations."""
    lines = ["| task | demos | " + " | ".join(f"approach by frame {k}" for k in PROGRESS_FRAMES)
             + " | first success (median step) |", "|---|---|" + "---|" * len(PROGRESS_FRAMES) + "---|"]  # fmt: skip
    for task in spec.tasks:
        dataset = None
        for run in runs:
            if run.task == task:
                try:
                    dataset = RunDir(run.path).demo_paths().train
                    break
                except (RunDirError, OSError, ValueError):
                    continue
        if dataset is None:
            continue
        progress = expert_progress(dataset, PROGRESS_FRAMES)
        at = progress.approach_at
        cells = " | ".join(f"{at[k]:.0%}" if k in at else "–" for k in PROGRESS_FRAMES)
        first = "never" if progress.first_success_step is None else f"{progress.first_success_step:.0f}"
        lines.append(f"| {task} | {progress.episodes} | {cells} | {first} |")
    return lines if len(lines) > 2 else []


def _method_traits(spec: ExperimentSpec, method: MethodSpec) -> tuple[str, str]:
    """What a method's discriminator optimises (which TRAIL loss variant, K) and how its actors stop."""
    try:
        config = load_config(method.config, [*spec.overrides, *method.overrides])
    except ConfigError:
        return "?", "?"
    d, replay = config.discriminator, config.replay
    bound = "unbounded" if d.logit_bound is None else f"logit bound {d.logit_bound:g}"
    if d.logit_penalty > 0:
        bound += f", logit penalty {d.logit_penalty:g}"
    if config.learner.method == "trail":
        early = replay.constraint_source == "early"
        sets = f"first K = {replay.constraint_frames} frames" if early else "random-policy sets"
        what = f"TRAIL, {d.constraint_loss} constraint on {d.constraint_rule.replace('_', ' ')}, {bound}, {sets}"
    elif uses_discriminator(config):
        what = f"GAIL, {bound}"
    else:
        what = f"none ({config.learner.method})"
    stopping = config.actor.early_stopping if uses_discriminator(config) else "none"
    if stopping == "adaptive":
        stopping = f"adaptive (patience {config.actor.patience})"
    elif stopping == "fixed":
        stopping = f"fixed at step {config.actor.fixed_stop_step}"
    return what, stopping


def _methods(spec: ExperimentSpec) -> list[str]:
    lines = ["| method | config | overrides | discriminator | actor early stopping |", "|---|---|---|---|---|"]
    for method in spec.methods:
        overrides = ", ".join(f"`{o}`" for o in method.overrides) or "–"
        what, stopping = _method_traits(spec, method)
        lines.append(f"| {method.name} | `{method.config.name}` | {overrides} | {what} | {stopping} |")
    return lines


def report_figures(
    spec: ExperimentSpec,
    runs: Sequence[RunSpec],
    summaries: dict[RunSpec, RunSummary],
    reliance: dict[RunSpec, Reliance | None],
) -> dict[str, Any]:
    """report.json's content: per task and method, each seed's `final_success` (the mean of its last 3
    evaluations), `best_success` and `reliance_ratio` (D on demos in the agent's body / as recorded; null
    when the bodies do not differ or there is no checkpoint yet), for every run that has started."""
    tasks: dict[str, dict[str, Any]] = {}
    for task in spec.tasks:
        for method in spec.methods:
            seeds = []
            for run in (r for r in runs if r.task == task and r.method == method and r in summaries):
                summary, found = summaries[run], reliance.get(run)
                ratio = None if found is None else found.agent_body / max(found.recorded, 1e-12)
                seeds.append({"seed": run.seed, "final_success": summary.final_success,
                              "best_success": summary.best_success, "reliance_ratio": ratio,
                              "evaluations": summary.evaluations, "learner_step": summary.learner_step,
                              "complete": summary.complete})  # fmt: skip
            tasks.setdefault(task, {})[method.name] = {"seeds": seeds}
    return {"tasks": tasks}


def write_report(spec: ExperimentSpec, out: Path) -> Path:
    """Write DIR/report.md (and its PNGs) and DIR/report.json from whatever the runs have logged so far;
    returns report.md's path."""
    runs = spec.runs(out)
    summaries = _summaries(runs)
    groups = _group(spec, summaries)
    reliance = {run: appearance_reliance(run.path) for run in runs if run in summaries}
    shared = ", ".join(f"`{o}`" for o in spec.overrides) or "–"
    parts = [
        f"# Experiment report: {out.name}",
        "",
        spec.description.strip() or "",
        "",
        f"Written {time.strftime('%Y-%m-%d %H:%M %Z')} on {_machine()}.",
        f"Tasks: {', '.join(spec.tasks)}; seeds: {', '.join(map(str, spec.seeds))}; budget per run: {spec.budget};"
        f" overrides for every run: {shared}.",
        "",
        *_methods(spec),
        "",
        "## Evaluation success",
        "",
        "Final: the mean of each run's last 3 evaluations; best: its best evaluation. Mean ± sample std over seeds.",
        "",
        *_success_table(spec, groups),
        "",
        *_curves(spec, runs, out),
    ]
    sections = [
        ("## Discriminator: train vs held-out demonstrations (paper Figure 10)",
         "Accuracies are means over the last 20% of learner rows; D on demos over the last 20% of evaluations "
         "(at least 3); D on agent frames is the evaluator's episodes, the reward the agent's behaviour earns. "
         "A D that rewards the task scores held-out demos like training ones (gap near 0).",
         [*_discriminator_table(groups), "", *_demo_scores(spec, runs, out)]),
        ("## The TRAIL constraint's state",
         "Means over the last 20% of learner rows. An accuracy of ½ is no evidence on its own that the constraint "
         "binds: with both sets at one bound it reads ½, counts as violated (active on every step), and has a gap "
         "near 0 and almost no gradient. A constraint that binds is active on part of the steps and moves D.",
         _constraint_table(groups)),
        ("## Does D use the appearance?",
         "Mean D(s) of the last checkpoint on the second half of 10 training demonstrations, as recorded and "
         "replayed (same seed, same actions, so the same physics) in the agent's env, whose body looks different. "
         "A D that rewards the task scores both alike.", _reliance_table(spec, reliance)),
        ("## Actor early stopping", "Share of actor episodes AES ended, and the step they ended at (all seeds).",
         _aes_table(groups)),
        ("## Expert progress within the first K frames",
         "Median share of the tool centre point's approach to the task's first prop made by frame K: a constraining "
         "set of the first K frames holds this much task progress.", _progress_table(spec, runs)),
    ]  # fmt: skip
    for title, intro, body in sections:
        if any(body):
            parts += ["", title, "", intro, "", *body]
    _write_atomically(out / "report.json", json.dumps(report_figures(spec, runs, summaries, reliance), indent=2) + "\n")
    path = out / "report.md"
    _write_atomically(path, "\n".join(parts).replace("\n\n\n", "\n\n") + "\n")
    return path


def _write_atomically(path: Path, text: str) -> None:
    staging = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    staging.write_text(text)
    os.replace(staging, path)
