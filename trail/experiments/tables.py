"""The tables of an experiment's report.md, one function each, from its runs' records."""

from __future__ import annotations

from typing import Any

import numpy as np

from trail.experiments.analysis import CONSTRAINT_STATE, mean_std, stop_step_quantiles
from trail.experiments.archive import RunRecord
from trail.experiments.spec import ExperimentSpec, MethodSpec, RunSpec

PROGRESS_FRAMES = (1, 2, 5, 10, 20)
Records = dict[RunSpec, RunRecord]


def stats_cell(stats: tuple[float, float, int] | None, digits: int = 2) -> str:
    if stats is None:
        return "–"
    mean, std, count = stats
    return f"{mean:.{digits}f} ± {std:.{digits}f} (n={count})"


def value_text(value: float | None, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def group(spec: ExperimentSpec, records: Records) -> dict[tuple[str, MethodSpec], list[RunRecord]]:
    return {(task, method): [r for run, r in records.items() if run.task == task and run.method == method]
            for task in spec.tasks for method in spec.methods}  # fmt: skip


def success_table(spec: ExperimentSpec, groups: dict[tuple[str, MethodSpec], list[RunRecord]]) -> list[str]:
    lines = ["| task | method | final success | best success | learner steps | actor steps | runs complete |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (task, method), runs in groups.items():
        seeds = len(spec.seeds_of(method))
        summaries = [r.summary for r in runs]
        steps, actor = mean_std(s.learner_step for s in summaries), mean_std(s.actor_steps for s in summaries)
        if not (steps and actor):
            lines.append(f"| {task} | {method.name} | – | – | – | – | 0/{seeds} |")
            continue
        lines.append(
            f"| {task} | {method.name} | {stats_cell(mean_std(s.final_success for s in summaries))} "
            f"| {stats_cell(mean_std(s.best_success for s in summaries))} | {steps[0]:.0f} | {actor[0]:.0f} "
            f"| {sum(s.complete for s in summaries)}/{seeds} |"
        )
    return lines


def reliance_ratio_of(record: RunRecord) -> float | None:
    found = record.reliance
    return None if found is None else found.agent_body / max(found.recorded, 1e-12)


def seed_table(records: Records) -> list[str]:
    """Every run on its own row: success, the reliance ratio, the reward's state."""
    lines = ["| task | method | seed | final success | best success | learner steps | reliance ratio "
             "| critic targets clipped (mean, peak) | largest per-step reward | complete |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for run, record in records.items():
        s = record.summary
        clipped = f"{value_text(s.reward.get('critic_target_clipped'), '.2%')}, " \
                  f"{value_text(s.reward.get('critic_target_clipped_peak'), '.2%')}"  # fmt: skip
        largest = value_text(s.reward.get("reward_step_max_peak"), ".2f")
        ratio = value_text(reliance_ratio_of(record))
        lines.append(f"| {run.task} | {run.method.name} | {run.seed} | {value_text(s.final_success, '.2f')} "
                     f"| {value_text(s.best_success, '.2f')} | {s.learner_step} | {ratio} | {clipped} "
                     f"| {largest} | {'yes' if s.complete else 'no'} |")  # fmt: skip
    return lines if len(lines) > 2 else []


def discriminator_table(groups: dict[tuple[str, MethodSpec], list[RunRecord]]) -> list[str]:
    lines = ["| task | method | D accuracy (expert vs agent) | D on train demos "
             "| D on held-out demos | gap (train − held-out) | D on agent frames |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (task, method), runs in groups.items():
        summaries = [r.summary for r in runs]
        if not any(s.d_train is not None for s in summaries):
            continue
        gaps = [None if s.d_train is None or s.d_holdout is None else s.d_train - s.d_holdout for s in summaries]
        holdout = mean_std(s.d_holdout for s in summaries)
        held, gap = (stats_cell(holdout, 3), stats_cell(mean_std(gaps), 3)) if holdout else ("no holdout", "no holdout")
        lines.append(
            f"| {task} | {method.name} | {stats_cell(mean_std(s.accuracy for s in summaries))} "
            f"| {stats_cell(mean_std(s.d_train for s in summaries), 3)} | {held} | {gap} "
            f"| {stats_cell(mean_std(s.d_agent for s in summaries), 4)} |"
        )
    return lines if len(lines) > 2 else []


def constraint_table(records: Records) -> list[str]:
    """Each TRAIL run's constraint state over its last learner rows, beside D's logits on late demo frames."""
    lines = ["| task | method | seed | constraining-set accuracy | share of steps active | logit gap (expert − agent "
             "set) | expert set's mean logit | agent set's mean logit | gradient norm on D | late demo frames' "
             "mean logit: recorded / agent body |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for run, record in records.items():
        s = record.summary
        if s.constraint_active_share is None:
            continue
        cells = [s.constraint_accuracy, *(getattr(s, key) for key in CONSTRAINT_STATE)]
        late = [e for e in s.evaluations if e.get("late_demos_logit") is not None][-3:]
        probe = "–" if not late else (f"{np.mean([e['late_demos_logit'] for e in late]):.2f} / "
                                      f"{np.mean([e['late_demos_agent_body_logit'] for e in late]):.2f}")  # fmt: skip
        lines.append(f"| {run.task} | {run.method.name} | {run.seed} | " + " | ".join(value_text(c) for c in cells)
                     + f" | {probe} |")  # fmt: skip
    return lines if len(lines) > 2 else []


def reliance_table(records: Records) -> list[str]:
    """D on demonstrations as recorded vs replayed in the agent's body (only when the two bodies differ)."""
    lines = ["| task | method | seed | D on late demo frames, as recorded | the same frames in the agent's body "
             "| ratio |", "|---|---|---|---|---|---|"]  # fmt: skip
    for run, record in records.items():
        found = record.reliance
        if found is not None:
            lines.append(f"| {run.task} | {run.method.name} | {run.seed} | {found.recorded:.3f} "
                         f"| {found.agent_body:.3f} | {value_text(reliance_ratio_of(record))} |")  # fmt: skip
    return lines if len(lines) > 2 else []


def last_mean(values: list[float], count: int = 3) -> float | None:
    return float(np.mean(values[-count:])) if values else None


def colour_table(records: Records) -> list[str]:
    """Where D's colour effect sits (issue 40): on late demo frames, training and held-out, where the agent's
    reward is decided, and on TRAIL's constraining frames; the constraining sets' ranking AUC; the held-out
    reliance at the last checkpoint. Only runs that measured them (evaluators since issue 40)."""
    lines = ["| task | method | seed | colour effect, late training demos | late held-out demos | constraining "
             "frames | constraining-set AUC | reliance ratio, training / held-out demos |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    keys = ("late_demos_colour_effect", "holdout_late_demos_colour_effect", "constraint_colour_effect",
            "constraint_auc")  # fmt: skip
    for run, record in records.items():
        found = instruments(record)
        if not set(keys) & set(found):
            continue
        cells = " | ".join(value_text(found.get(key)) for key in keys)
        ratios = f"{value_text(reliance_ratio_of(record))} / {value_text(found.get('holdout_reliance_ratio'))}"
        lines.append(f"| {run.task} | {run.method.name} | {run.seed} | {cells} | {ratios} |")
    return lines if len(lines) > 2 else []


def aes_table(records: Records) -> list[str]:
    lines = ["| task | method | seed | actor episodes | ended by AES | stop step: 25% / median / 75% | min–max |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for run, record in records.items():
        s = record.summary
        if not s.early_stops:
            continue
        stops = s.stop_steps
        quartiles = stop_step_quantiles(stops)
        spread = "–" if quartiles is None else " / ".join(f"{q:.0f}" for q in quartiles)
        extremes = f"{min(stops)}–{max(stops)}" if stops else "–"
        lines.append(f"| {run.task} | {run.method.name} | {run.seed} | {s.episodes} "
                     f"| {s.early_stops / max(s.episodes, 1):.0%} | {spread} | {extremes} |")  # fmt: skip
    return lines if len(lines) > 2 else []


def progress_table(spec: ExperimentSpec, records: Records) -> list[str]:
    """The expert's progress within the first K frames, from each task's training demonstrations."""
    lines = ["| task | demos | " + " | ".join(f"approach by frame {k}" for k in PROGRESS_FRAMES)
             + " | first success (median step) |", "|---|---|" + "---|" * len(PROGRESS_FRAMES) + "---|"]  # fmt: skip
    for task in spec.tasks:
        progress = next((r.progress for run, r in records.items() if run.task == task and r.progress), None)
        if progress is None:
            continue
        at = progress.approach_at
        cells = " | ".join(f"{at[k]:.0%}" if k in at else "–" for k in PROGRESS_FRAMES)
        first = "never" if progress.first_success_step is None else f"{progress.first_success_step:.0f}"
        lines.append(f"| {task} | {progress.episodes} | {cells} | {first} |")
    return lines if len(lines) > 2 else []


def instruments(record: RunRecord) -> dict[str, Any]:
    """report.json's issue-40 figures of a run that measured them (none for older records, whose reports stay
    as they were): the held-out reliance at the last checkpoint, and over the last 3 evaluations the colour
    effect on late training and held-out demo frames and on constraining frames, and the constraining sets' AUC
    over the last 20% of learner rows."""
    s, found = record.summary, {}
    if record.holdout_reliance is not None:
        held = record.holdout_reliance
        found["holdout_reliance_ratio"] = held.agent_body / max(held.recorded, 1e-12)
    for key in ("late_demos_colour_effect", "holdout_late_demos_colour_effect", "constraint_colour_effect"):
        values = [e[key] for e in s.evaluations if e.get(key) is not None]
        if values:
            found[key] = last_mean(values)
    aucs = [row["constraint_auc"] for row in s.learner_curve if row.get("constraint_auc") is not None]
    if aucs:
        found["constraint_auc"] = float(np.mean(aucs[-max(1, len(aucs) // 5) :]))
    return found
