"""A rerun beside the published archive: per run, the archived final success, the rerun's, and whether they
differ by no more than the published seeds of that arm differ among themselves.

``trail-experiment --spec S --fresh --out DIR`` reruns a published matrix (or a part of it, e.g. ``--methods bc``)
without reading or writing its archive; ``trail-experiment --compare DIR`` then writes ``DIR/compare.md`` and
``DIR/compare.json`` and prints the table.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from trail.experiments.archive import Archive, RunRecord
from trail.experiments.spec import ExperimentSpec

COMPARE_MD = "compare.md"
COMPARE_JSON = "compare.json"


@dataclasses.dataclass(frozen=True)
class Row:
    """One rerun run beside its arm's published seeds."""

    task: str
    method: str
    seed: int
    published: float | None  # the archive's final success for this seed (None: the archive has no such seed)
    rerun: float | None  # None while the rerun has no evaluation
    complete: bool  # the rerun reached its budget
    spread: tuple[float, float] | None  # min and max of the arm's published seeds (None: no published seed)
    published_seeds: int
    same_config: bool | None  # the rerun's config digest equals the archived one (None: nothing archived)

    @property
    def difference(self) -> float | None:
        return None if self.published is None or self.rerun is None else self.rerun - self.published

    @property
    def within(self) -> bool | None:
        """|rerun - published| <= the published seeds' range; None where that cannot be judged (fewer than 2
        published seeds, or a figure missing)."""
        if self.difference is None or self.spread is None or self.published_seeds < 2:
            return None
        return abs(self.difference) <= self.spread[1] - self.spread[0] + 1e-9

    def to_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "spread": None if self.spread is None else list(self.spread),
                "difference": self.difference, "within_spread": self.within}  # fmt: skip


def compare(spec: ExperimentSpec, out: Path, archive: Archive) -> list[Row]:
    """One row per run of `spec` that has a run directory in `out`, beside `archive`'s records of its arm."""
    from trail.experiments.report import gather

    rows = []
    for run, record in gather(spec, out, None).items():
        arm = archive.records(run.task, run.method.name)
        finals = published_seeds(arm)
        published = arm.get(run.seed)
        rows.append(Row(
            task=run.task, method=run.method.name, seed=run.seed,
            published=None if published is None else published.summary.final_success,
            rerun=record.summary.final_success, complete=record.summary.complete,
            spread=(min(finals), max(finals)) if finals else None, published_seeds=len(finals),
            same_config=None if published is None else published.config_digest == record.config_digest,
        ))  # fmt: skip
    return rows


def _figure(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _verdict(row: Row) -> str:
    if row.published is None:
        return "no published seed"
    if row.rerun is None:
        return "no evaluation yet"
    if row.within is None:
        return f"not judged: {row.published_seeds} published seed"
    return "yes" if row.within else "no"


def table(rows: list[Row]) -> list[str]:
    """The comparison as markdown lines."""
    lines = ["| task | method | seed | published | rerun | difference | published seeds (min–max) | within | note |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in rows:
        spread = "–" if row.spread is None else f"{row.spread[0]:.2f}–{row.spread[1]:.2f} (n={row.published_seeds})"
        notes = [] if row.complete else ["unfinished"]
        if row.same_config is False:
            notes.append("another config digest than the archived run")
        difference = "–" if row.difference is None else f"{row.difference:+.2f}"
        lines.append(f"| {row.task} | {row.method} | {row.seed} | {_figure(row.published)} | {_figure(row.rerun)} | "
                     f"{difference} | {spread} | {_verdict(row)} | {'; '.join(notes) or '–'} |")  # fmt: skip
    return lines


def write_comparison(spec: ExperimentSpec, out: Path, archive: Archive) -> tuple[Path, list[str]]:
    """Write DIR/compare.md and DIR/compare.json; returns compare.md's path and the table's lines."""
    rows = compare(spec, out, archive)
    lines = table(rows)
    text = [f"# {spec.name or out.name}: a rerun beside the archive `{archive.root}`", "",
            "Final success: the mean of a run's last 3 evaluations. Within: the rerun differs from the published "
            "seed by no more than the arm's published seeds differ among themselves (their range); an arm "
            "published on one seed has no spread to judge by.", "", *lines]  # fmt: skip
    (out / COMPARE_MD).write_text("\n".join(text) + "\n")
    data = {"archive": str(archive.root), "rows": [row.to_json() for row in rows]}
    (out / COMPARE_JSON).write_text(json.dumps(data, indent=2) + "\n")
    return out / COMPARE_MD, lines


def published_seeds(records: dict[int, RunRecord]) -> list[float]:
    """The final successes an arm's archived seeds reached (those with an evaluation)."""
    return [r.summary.final_success for r in records.values() if r.summary.final_success is not None]
