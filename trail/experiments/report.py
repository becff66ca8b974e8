"""``DIR/report.md`` of an experiment: success tables, learning curves, discriminator, constraint, reward and AES
analyses; ``DIR/report.json`` holds the per-seed figures for scripts.

Each run is read once, into one record (`trail.experiments.archive.RunRecord`): from its run directory where
there is one (then, once it has finished, the record is archived), else from the experiment's archive. So a
report can be written at any time (unfinished runs' cells say so), and rebuilt from the archive on a clone
that never ran a thing.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from trail.config import ConfigError, load_config, uses_discriminator
from trail.experiments.analysis import CONSTRAINT_STATE, demo_score_curve, stop_step_quantiles, summarize_run
from trail.experiments.archive import Archive, config_digest, record_run
from trail.experiments.spec import ExperimentSpec, MethodSpec, RunSpec
from trail.experiments.tables import (
    Records,
    aes_table,
    colour_table,
    constraint_table,
    discriminator_table,
    group,
    instruments,
    progress_table,
    reliance_ratio_of,
    reliance_table,
    seed_table,
    success_table,
)
from trail.launch.rundir import RunDir
from trail.telemetry.plotting import DPI, PlotError, SeedSeries, mean_curve, plot_method_panels, save_png


def _slug(task: str) -> str:
    return task.replace("/", "-")


def _machine() -> str:
    import torch

    cores = f"{os.cpu_count()} CPU cores"
    return f"{platform.node() or 'this machine'}: {cores}, {platform.platform()}, torch {torch.__version__}"


def gather(spec: ExperimentSpec, out: Path, archive: Archive | None, as_archived: bool = False) -> Records:
    """Every run's record: from its run directory in `out` (archived once finished) or else from `archive`, at
    the digest of the config the spec gives it (`as_archived`: whatever the archive holds, the report of an
    archive as it was measured, even by code that has changed what a config means since)."""
    from trail.experiments.runner import short_of_steps

    records: Records = {}
    for run in spec.runs(out):
        rundir = RunDir(run.path)
        digest = None if as_archived else planned_digest(spec, run)
        archived = archive.get(run, digest) if archive is not None else None
        if rundir.config_file.is_file():
            end = rundir.read_state().get("end") or {}
            complete = bool(end.get("complete")) and not short_of_steps(spec.budget_of(run.method), end)
            if complete and archived is not None and archived.end == end:  # this very run, summarised once
                records[run] = archived
                continue
            record = record_run(run, summarize_run(run.path, complete=complete))
            if complete and archive is not None:
                archive.put(record, run)
            records[run] = record
        elif archived is not None:
            records[run] = archived
    return records


def planned_digest(spec: ExperimentSpec, run: RunSpec) -> str | None:
    """The config digest `run` gets under `spec` (None when its config does not load)."""
    try:
        return config_digest(load_config(run.method.config, spec.run_overrides(run)))
    except ConfigError:
        return None


def _series(records: Records, task: str, key: str) -> list[SeedSeries]:
    series = []
    for run, record in records.items():
        steps, values = record.summary.curve(key)
        if run.task == task and len(steps):
            series.append(SeedSeries(run.method.name, run.seed, steps, values))
    return series


def _figures(spec: ExperimentSpec, records: Records, out: Path) -> list[str]:
    """Per task: evaluation success and the reliance ratio over training, one panel a method."""
    lines = []
    for task in spec.tasks:
        for key, name, label, ylim in (("eval_success", "curves", "evaluation success", (-0.05, 1.05)),
                                       ("reliance_ratio", "reliance", "reliance ratio (agent body / recorded)",
                                        None)):  # fmt: skip
            series = _series(records, task, key)
            if series:
                png = f"{name}-{_slug(task)}.png"
                plot_method_panels(series, out / png, ylabel=label, title=f"{task}: {label}, seeds and their mean",
                                   ylim=ylim)  # fmt: skip
                lines.append(f"![{task}: {label}]({png})")
    return lines


def _demo_scores(spec: ExperimentSpec, records: Records, out: Path) -> list[str]:
    """Figure 10: mean D(s) on training vs held-out demonstrations over training, one panel per task."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    lines = []
    for task in spec.tasks:
        by_method: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        for run, record in records.items():
            curve = demo_score_curve(record.summary) if run.task == task else None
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
        sets = {
            "early": f"first K = {replay.constraint_frames} frames",
            "random": "random-policy sets",
            "branches": f"{replay.branch_length}-step random branches from demo states",
        }[replay.constraint_source]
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
    lines = ["| method | config | overrides | budget | seeds | discriminator | actor early stopping |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for method in spec.methods:
        overrides = ", ".join(f"`{o}`" for o in method.overrides) or "–"
        what, stopping = _method_traits(spec, method)
        seeds = ", ".join(map(str, spec.seeds_of(method)))
        lines.append(f"| {method.name} | `{method.config.name}` | {overrides} | {spec.budget_of(method)} | {seeds} "
                     f"| {what} | {stopping} |")  # fmt: skip
    return lines


def report_figures(spec: ExperimentSpec, records: Records) -> dict[str, Any]:
    """report.json's content: per task and method, each seed's `final_success` (the mean of its last 3
    evaluations), `best_success` and `reliance_ratio` (D on late demo frames in the agent's body / as recorded at
    the last checkpoint; null when the bodies do not differ or there is no checkpoint yet), `evaluations` (their
    count), `learner_step`, `complete`, and the reward's and the constraint's state, for every run there is."""
    tasks: dict[str, dict[str, Any]] = {}
    for task in spec.tasks:
        for method in spec.methods:
            seeds = []
            for run in (r for r in records if r.task == task and r.method == method):
                record = records[run]
                s = record.summary
                seeds.append({"seed": run.seed, "final_success": s.final_success, "best_success": s.best_success,
                              "reliance_ratio": reliance_ratio_of(record), "evaluations": len(s.evaluations),
                              "learner_step": s.learner_step, "complete": s.complete,
                              "config_digest": record.config_digest, "reward": s.reward,
                              "constraint": {key: getattr(s, key) for key in CONSTRAINT_STATE},
                              "stop_step_quartiles": stop_step_quantiles(s.stop_steps),
                              **instruments(record)})  # fmt: skip
            tasks.setdefault(task, {})[method.name] = {"seeds": seeds}
    return {"tasks": tasks}


def write_report(spec: ExperimentSpec, out: Path, archive: Archive | None = None, as_archived: bool = False) -> Path:
    """Write DIR/report.md (and its PNGs) and DIR/report.json from the runs in `out` and the `archive` (see
    `gather` for `as_archived`); returns report.md's path."""
    records = gather(spec, out, archive, as_archived)
    groups = group(spec, records)
    shared = ", ".join(f"`{o}`" for o in spec.overrides) or "–"
    where = "" if archive is None else f" Archive: `{archive.root}`."
    parts = [
        f"# Experiment report: {spec.name or out.name}",
        "",
        spec.description.strip() or "",
        "",
        f"Written {time.strftime('%Y-%m-%d %H:%M %Z')} on {_machine()}.{where}",
        f"Tasks: {', '.join(spec.tasks)}; budget per run: {spec.budget} unless a method has its own; overrides for"
        f" every run: {shared}.",
        "",
        *_methods(spec),
        "",
        "## Evaluation success",
        "",
        "Final: the mean of each run's last 3 evaluations; best: its best evaluation. Mean ± sample std over seeds.",
        "",
        *success_table(spec, groups),
        "",
        *_figures(spec, records, out),
    ]
    sections = [
        ("## Every run", "Reliance ratio: D on the late frames of up to 10 training demos replayed in the agent's "
         "body over D on them as recorded, at the last checkpoint. Critic targets clipped: the share of the target "
         "distribution's mass the projection moves onto the support's ends, over the last 20% of learner rows, and "
         "its largest row.", seed_table(records)),
        ("## Discriminator: train vs held-out demonstrations (paper Figure 10)",
         "Accuracies are means over the last 20% of learner rows; D on demos over the last 20% of evaluations "
         "(at least 3); D on agent frames is the evaluator's episodes, the reward the agent's behaviour earns. "
         "A D that rewards the task scores held-out demos like training ones (gap near 0).",
         [*discriminator_table(groups), "", *_demo_scores(spec, records, out)]),
        ("## The TRAIL constraint's state",
         "Means over the last 20% of learner rows. An accuracy of ½ is no evidence on its own that the constraint "
         "binds: with both sets at one bound it reads ½, counts as violated (active on every step), and has a gap "
         "near 0 and almost no gradient. A constraint that binds is active on part of the steps and moves D. The "
         "last column is D's mean logit on late demo frames over the last 3 evaluations.",
         constraint_table(records)),
        ("## Where the colour effect sits",
         "The colour effect is D's mean logit on frames as recorded minus on the same frames in the agent's body "
         "(the same states, other looks), over the last 3 evaluations: on late demo frames, training and held-out, "
         "where the agent's reward is decided, and on the constraining frames, where TRAIL's constraint acts. The "
         "AUC is the share of constraining-set pairs in which the expert-context frame scores higher (½: D cannot "
         "rank them), over the last 20% of learner rows. An arm whose constraining sets hold demonstration states "
         "is judged on the held-out reliance.", colour_table(records)),
        ("## Does D use the appearance?",
         "Mean D(s) of the last checkpoint on the second half of up to 10 training demonstrations, as recorded and "
         "replayed (same seed, same actions, so the same physics) in the agent's env, whose body looks different. "
         "A D that rewards the task scores both alike.", reliance_table(records)),
        ("## Actor early stopping", "Share of actor episodes AES ended, and the step they ended at.",
         aes_table(records)),
        ("## Expert progress within the first K frames",
         "Median share of the tool centre point's approach to the task's first prop made by frame K: a constraining "
         "set of the first K frames holds this much task progress.", progress_table(spec, records)),
    ]  # fmt: skip
    for title, intro, body in sections:
        if any(body):
            parts += ["", title, "", intro, "", *body]
    out.mkdir(parents=True, exist_ok=True)
    _write_atomically(out / "report.json", json.dumps(report_figures(spec, records), indent=2) + "\n")
    path = out / "report.md"
    _write_atomically(path, "\n".join(parts).replace("\n\n\n", "\n\n") + "\n")
    return path


def _write_atomically(path: Path, text: str) -> None:
    staging = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    staging.write_text(text)
    os.replace(staging, path)
