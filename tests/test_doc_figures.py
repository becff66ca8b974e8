"""docs/results.md's headline table quotes its figures from the committed archives: a figure that differs from
its archive's report.json (or the screen's JSON) fails here, so a doc cannot go on quoting a superseded number."""

from __future__ import annotations

import json
import re
import statistics
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results.md"
# In the "this project" cell a figure is written `name` 0.00: an archive's method and its mean final success over
# seeds, or a screen candidate (its JSON's stem) and its registered score.
FIGURE = re.compile(r"`([\w]+)` (\d+\.\d+)")


def headline_rows() -> list[dict[str, str]]:
    """The first table of docs/results.md, one dict per row keyed by its header."""
    lines = RESULTS.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| "))
    header = [cell.strip() for cell in lines[start].strip("|").split("|")]
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("| "):
            break
        rows.append(dict(zip(header, (cell.strip() for cell in line.strip().strip("|").split("|")), strict=True)))
    return rows


def measured(archive: Path, name: str) -> float:
    """The figure `name` stands for in `archive`."""
    report = archive / "report.json"
    if report.is_file():
        tasks = json.loads(report.read_text())["tasks"]
        [methods] = tasks.values()
        finals = [s["final_success"] for s in methods[name]["seeds"] if s["final_success"] is not None]
        return statistics.mean(finals)
    # The screen's registered score: the mean over seeds of min(reliance at 40k, 1), on held-out demonstrations
    # for an arm whose constraining sets hold demonstration states (branches, early frames), else on training ones.
    # A candidate screened on two sources is quoted on the random-policy one.
    arms = json.loads((archive / f"{name}.json").read_text())["results"]["diagnostic"]
    arm = "trail_random" if "trail_random" in arms else next(iter(arms))
    figures, key = arms[arm], "ratio_train" if arm == "trail_random" else "ratio"
    return statistics.mean(min(seed[key], 1.0) for seed in figures["seeds"])


def test_the_headline_table_opens_the_page_and_names_an_archive_per_row():
    text = RESULTS.read_text()
    assert text.index("| ") < text.index("\n## "), "the headline table comes before the first section"
    rows = headline_rows()
    assert len(rows) >= 4
    for row in rows:
        assert {"claim", "the paper", "this project", "status", "archive", "rebuild"} <= set(row), row
        assert re.fullmatch(r"`results/[\w/-]+`", row["archive"]), row["archive"]
        assert (ROOT / row["archive"].strip("`")).is_dir(), row["archive"]
        assert FIGURE.search(row["this project"]), row["this project"]


@pytest.mark.parametrize("row", headline_rows(), ids=lambda row: row["archive"].strip("`"))
def test_each_headline_figure_is_its_archives(row):
    archive = ROOT / row["archive"].strip("`")
    for name, quoted in FIGURE.findall(row["this project"]):
        decimals = len(quoted.split(".")[1])
        value = measured(archive, name)
        assert abs(value - float(quoted)) <= 0.5 * 10**-decimals + 1e-12, (
            f"docs/results.md quotes {name} {quoted} from {row['archive']}, which holds {value:.{decimals + 2}f}"
        )


def test_a_changed_figure_would_fail():
    row = next(row for row in headline_rows() if (ROOT / row["archive"].strip("`") / "report.json").is_file())
    name, quoted = FIGURE.findall(row["this project"])[0]
    value = measured(ROOT / row["archive"].strip("`"), name)
    assert abs(value - (float(quoted) + 0.01)) > 0.5 * 10 ** -len(quoted.split(".")[1])
