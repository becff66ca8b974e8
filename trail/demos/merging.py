"""Joining demonstration datasets of one task and variant into one (`trail-demos --merge`).

Sources must share `trail_task` and `trail_variant`, compared by dataset id so defaults spelt out match; the
result is written like any dataset (staged, renamed into place), so it may replace one of its own sources.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from minari.dataset.minari_dataset import parse_dataset_id

from trail.demos.episodes import DemoError
from trail.demos.loading import load_episodes
from trail.demos.store import check_writable, dataset_ids, read_storage, write_dataset


def check_dataset_id(dataset_id: str) -> str:
    """`dataset_id` if Minari can load it back: `[namespace/...]name-vN` as its `parse_dataset_id` reads ids."""
    try:
        parse_dataset_id(dataset_id)  # accepts a missing -vN, then fails on int(None) with a TypeError
    except (ValueError, TypeError):
        raise DemoError(
            f"dataset id {dataset_id!r}: expected [namespace/...]name-vN (Minari's form), e.g. trail/jaco-lift/mixed-v0"
        ) from None
    return dataset_id


def _source_metadata(source: str | Path, root: Path | str | None) -> tuple[str, dict[str, Any], str]:
    """(trail_task, trail_variant, algorithm_name) of a dataset; one trail did not write has no task and is refused."""
    metadata = read_storage(source, root).metadata
    if not isinstance(metadata.get("trail_task"), str):
        raise DemoError(f"demonstration dataset {str(source)!r} has no trail_task metadata (not written by trail)")
    return (
        metadata["trail_task"],
        dict(metadata.get("trail_variant") or {}),
        str(metadata.get("algorithm_name") or "unknown"),
    )


def _common_env(names: Sequence[str], sources: Sequence[tuple[str, dict[str, Any], str]]) -> tuple[str, dict[str, Any]]:
    """The task and variant every source shares; any other would record other observation spaces."""
    task, variant, _ = sources[0]
    for name, (other_task, other_variant, _) in zip(names[1:], sources[1:], strict=True):
        # Equal envs share a dataset id: defaults spelt out (as trail-launch records them) or left out match.
        if dataset_ids(other_task, other_variant) != dataset_ids(task, variant):
            raise DemoError(
                f"cannot merge {name!r} (task {other_task}, variant {other_variant}) with {names[0]!r} "
                f"(task {task}, variant {variant}): sources must share task and variant"
            )
    return task, variant


def merge_datasets(
    sources: Sequence[str | Path], dataset_id: str, root: Path | str | None = None, *, force: bool = False
) -> Path:
    """Write every episode of `sources` (ids under `root` or directories), in order, as dataset `dataset_id`.

    Sources must share `trail_task` and `trail_variant`. Each is read before the written dataset is renamed into
    place, so with `force` the target may be one of the sources: it is replaced only once the merge is complete.
    """
    paths = [sources] if isinstance(sources, str | Path) else list(sources)
    names = [str(source) for source in paths]
    if len(paths) < 2:
        raise DemoError(f"merging needs at least 2 source datasets, got {len(paths)}: {', '.join(names) or 'none'}")
    check_dataset_id(dataset_id)
    metadata = [_source_metadata(source, root) for source in paths]
    task, variant = _common_env(names, metadata)
    check_writable(dataset_id, root, force)
    algorithms = list(dict.fromkeys(algorithm for _, _, algorithm in metadata))
    return write_dataset(
        dataset_id,
        (episode for source in paths for episode in load_episodes(source, root)),
        root,
        task=task,
        variant=variant,
        force=force,
        metadata={"trail_merged_from": names},
        algorithm=algorithms[0] if len(algorithms) == 1 else "mixed: " + ", ".join(algorithms),
        description=f"Merge of the demonstration datasets {', '.join(names)} of {task}, variant {variant}.",
    )
