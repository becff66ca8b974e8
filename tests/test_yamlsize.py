"""Loaded YAML counted with its aliases expanded: what a walk of it would visit."""

from __future__ import annotations

from pathlib import Path

import yaml

from trail.yamlsize import MAX_VALUES, too_large


def test_an_alias_counts_each_time_it_is_reached():
    data = yaml.safe_load("a: &a [1, 2, 3, 4, 5, 6, 7, 8, 9]\nb: [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]\n")
    # 2 keys, a's list (1 + 9), b's list (1 + 10 lists of 1 + 9), the mapping itself: 114 values
    assert not too_large(data, limit=114) and too_large(data, limit=113)


def test_an_alias_of_itself_is_too_large():
    assert too_large(yaml.safe_load("env: &e {task: *e}\n"))


def test_every_shipped_config_and_spec_is_far_below_the_limit():
    files = sorted((Path(__file__).parent.parent / "configs").rglob("*.yaml"))
    assert len(files) > 10
    assert not any(too_large(yaml.safe_load(path.read_text()), limit=MAX_VALUES // 10) for path in files)
