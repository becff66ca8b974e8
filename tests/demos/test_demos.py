"""Demonstration datasets: record, write (atomically, refusing to overwrite), read back with Minari and trail."""

from __future__ import annotations

import json
import shutil
import sys
import types
import warnings
from pathlib import Path

import minari
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import trail.demos.record as record_module
import trail.demos.store as store_module
from trail.cli import demos as cli
from trail.demos import merging
from trail.demos.episodes import DemoError, Episode
from trail.demos.loading import count_episodes, load_episodes, load_initial_states
from trail.demos.record import HOLDOUT_SEED_OFFSET, Recording, record
from trail.demos.store import dataset_ids, write_dataset
from trail.envs import make_task
from trail.tasks import TaskError, make

TASK = "jaco/lift"
VARIANT = {"episode_length": 100}  # the lift expert succeeds well within 100 steps; keeps the file fast
TRAIN_ID, HOLDOUT_ID = dataset_ids(TASK, VARIANT)
TELEOP_ID = TRAIN_ID.replace("expert-v0", "teleop-v0")
MIXED_ID = TRAIN_ID.replace("expert-v0", "mixed-v0")
SCRIPTED = "trail.tasks.scripted_expert"


@pytest.fixture(scope="module")
def recording() -> Recording:
    return record(TASK, 3, seed=0, variant=VARIANT)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory, recording: Recording) -> Path:
    root = tmp_path_factory.mktemp("datasets")
    write_dataset(TRAIN_ID, recording.episodes, root, task=TASK, variant=VARIANT)
    return root


def _assert_same(loaded: Episode, recorded: Episode) -> None:
    assert loaded.observations.keys() == recorded.observations.keys()
    for key, value in recorded.observations.items():
        assert loaded.observations[key].dtype == value.dtype
        np.testing.assert_array_equal(loaded.observations[key], value, err_msg=key)
    for field in ("actions", "rewards", "terminations", "truncations", "successes"):
        np.testing.assert_array_equal(getattr(loaded, field), getattr(recorded, field), err_msg=field)
    assert (loaded.seed, loaded.initial_poses) == (recorded.seed, recorded.initial_poses)


def _hidden(root: Path) -> list[Path]:
    return [path for path in root.rglob(".*") if path.is_dir()]


def test_recorded_episodes_are_successful_and_well_formed(recording: Recording) -> None:
    assert [e.seed for e in recording.episodes] == [0, 1, 2]
    assert recording.attempts == 3 and recording.discarded == 0
    for episode in recording.episodes:
        assert episode.success and len(episode) == 100
        assert episode.observations["pixels_front"].shape == (101, 64, 64, 3)
        assert episode.observations["pixels_front"].dtype == np.uint8
        assert episode.actions.shape == (100, 9) and episode.actions.dtype == np.float32
        assert episode.truncations[-1] and not episode.truncations[:-1].any() and not episode.terminations.any()
        assert episode.successes.shape == (101,)
        np.testing.assert_array_equal(episode.rewards, episode.successes[1:].astype(np.float32))


def test_minari_loads_the_dataset(root: Path, recording: Recording, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    dataset = minari.load_dataset(TRAIN_ID)
    assert dataset.total_episodes == 3 and dataset.total_steps == 300
    metadata = dataset.storage.metadata
    assert metadata["jpeg_encoding"] is False
    assert (metadata["trail_task"], metadata["trail_variant"]) == (TASK, VARIANT)
    assert dataset.env_spec.kwargs == {"name": TASK, **VARIANT}
    for episode, recorded, meta in zip(
        dataset.iterate_episodes(), recording.episodes, dataset.storage.get_episode_metadata(range(3)), strict=True
    ):
        np.testing.assert_array_equal(episode.observations["pixels_front"], recorded.observations["pixels_front"])
        np.testing.assert_array_equal(episode.actions, recorded.actions)
        np.testing.assert_array_equal(episode.infos["success"], recorded.successes)
        assert meta["seed"] == recorded.seed
        assert {k: list(v) for k, v in meta["initial_poses"].items()} == recorded.initial_poses
    assert TRAIN_ID in minari.list_local_datasets()


def test_load_episodes_round_trips_by_id_and_by_path(root: Path, recording: Recording) -> None:
    by_id = load_episodes(TRAIN_ID, root)
    by_path = load_episodes(root / TRAIN_ID)
    assert len(by_id) == len(by_path) == 3
    for loaded, again, recorded in zip(by_id, by_path, recording.episodes, strict=True):
        _assert_same(loaded, recorded)
        _assert_same(again, recorded)


def test_a_reset_with_the_recorded_seed_reproduces_the_first_observation(recording: Recording) -> None:
    env = make(TASK, **VARIANT)
    for episode in recording.episodes[:2]:
        observation, _ = env.reset(seed=episode.seed)
        assert env.unwrapped.initial_poses == episode.initial_poses
        for key, value in observation.items():
            np.testing.assert_array_equal(episode.observations[key][0], value, err_msg=key)
    env.close()


def test_initial_states_seed_a_new_env(root: Path, recording: Recording, monkeypatch: pytest.MonkeyPatch) -> None:
    recorded = [e.initial_poses for e in recording.episodes]
    assert load_initial_states(str(root / TRAIN_ID)) == recorded
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    assert load_initial_states(TRAIN_ID) == recorded
    env = make_task(TASK, seeded_from=TRAIN_ID)
    for seed in range(3):
        env.reset(seed=seed)
        poses = env.unwrapped.initial_poses
        assert any(
            all(np.allclose(poses[name], pose, atol=1e-9) for name, pose in state.items()) for state in recorded
        ), poses
    env.close()
    with warnings.catch_warnings():  # the seeded variant is a conformant env too
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(make_task(TASK, seed=0, seeded_from=TRAIN_ID), skip_render_check=True)


def test_a_missing_dataset_is_a_one_line_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(DemoError, match="trail/jaco-none/expert-v0") as error:
        load_initial_states("trail/jaco-none/expert-v0")
    assert "\n" not in str(error.value)
    with pytest.raises(DemoError, match="not found"):
        make_task(TASK, seeded_from=str(tmp_path / "nowhere"))


def test_the_task_registry_reads_no_dataset_and_points_seeded_from_at_the_env_factory() -> None:
    with pytest.raises(TaskError, match=r"trail\.envs\.make_task") as error:
        make(TASK, seeded_from=TRAIN_ID)
    assert "\n" not in str(error.value)
    with pytest.raises(TaskError, match="expected a Minari dataset id or directory"):
        make_task(TASK, seeded_from=3)
    with pytest.raises(TaskError, match="distractors=99"):  # a bad option is refused before any dataset is read
        make_task(TASK, seeded_from="trail/nowhere/expert-v0", distractors=99)


def test_dataset_ids_name_the_task_and_variant() -> None:
    assert dataset_ids("jaco/lift") == ("trail/jaco-lift/expert-v0", "trail/jaco-lift/holdout-v0")
    assert dataset_ids("jaco/lift", {"distractors": 0, "render_mode": "rgb_array"}) == dataset_ids(TASK)
    assert dataset_ids("jaco/lift_distracted") == dataset_ids(TASK, {"distractors": 2})
    train, _ = dataset_ids("jaco/lift", {"distractors": 2, "appearance": "expert"})
    assert train == "trail/jaco-lift-appearance_expert-distractors2/expert-v0"
    assert dataset_ids("jaco/stack_banana")[0] == "trail/jaco-stack_banana/expert-v0"


def test_write_refuses_to_overwrite_unless_forced(tmp_path: Path, recording: Recording) -> None:
    write_dataset(TRAIN_ID, recording.episodes[:1], tmp_path, task=TASK, variant=VARIANT)
    with pytest.raises(DemoError, match="--force") as error:
        write_dataset(TRAIN_ID, recording.episodes, tmp_path, task=TASK, variant=VARIANT)
    assert str(tmp_path / TRAIN_ID) in str(error.value) and "\n" not in str(error.value)
    assert len(load_episodes(TRAIN_ID, tmp_path)) == 1
    write_dataset(TRAIN_ID, recording.episodes[1:], tmp_path, task=TASK, variant=VARIANT, force=True)
    assert [e.seed for e in load_episodes(TRAIN_ID, tmp_path)] == [1, 2]
    assert _hidden(tmp_path) == []


def test_an_interrupted_write_leaves_no_dataset(
    tmp_path: Path, recording: Recording, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_buffer, calls = store_module._buffer, []

    def interrupted(episode: Episode):
        calls.append(episode.seed)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_buffer(episode)

    monkeypatch.setattr(store_module, "_buffer", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(TRAIN_ID, recording.episodes, tmp_path, task=TASK, variant=VARIANT)
    assert not (tmp_path / TRAIN_ID).exists() and _hidden(tmp_path) == []

    monkeypatch.setattr(store_module, "_buffer", real_buffer)
    write_dataset(TRAIN_ID, recording.episodes[:1], tmp_path, task=TASK, variant=VARIANT)
    monkeypatch.setattr(store_module, "_buffer", interrupted)
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        write_dataset(TRAIN_ID, recording.episodes, tmp_path, task=TASK, variant=VARIANT, force=True)
    assert [e.seed for e in load_episodes(TRAIN_ID, tmp_path)] == [0]  # the old dataset is untouched
    assert _hidden(tmp_path) == []


def test_record_discards_failures_and_gives_up_after_the_cap(
    recording: Recording, monkeypatch: pytest.MonkeyPatch
) -> None:
    template = recording.episodes[0]

    def fake(task: str, seed: int, variant: dict) -> Episode:
        successes = template.successes.copy()
        successes[-1] = seed % 3 != 1  # every third seed fails
        return Episode(**{**template.__dict__, "seed": seed, "successes": successes})

    monkeypatch.setattr(record_module, "record_episode", fake)
    progress: list[tuple[int, int]] = []
    result = record(TASK, 4, seed=10, progress=lambda *counts: progress.append(counts))
    assert [e.seed for e in result.episodes] == [11, 12, 14, 15]
    assert (result.attempts, result.discarded) == (6, 2) and progress[-1] == (6, 4)
    with pytest.raises(DemoError, match="solved 2 of 3"):
        record(TASK, 3, seed=0, max_attempts=3)
    with pytest.raises(DemoError, match="episodes=0"):
        record(TASK, 0)


def test_two_workers_record_the_same_episodes(recording: Recording) -> None:
    result = record(TASK, 2, seed=0, workers=2, variant=VARIANT)
    for parallel, serial in zip(result.episodes, recording.episodes[:2], strict=True):
        _assert_same(parallel, serial)


def _copy(root: Path, into: Path, dataset_id: str = TRAIN_ID, **metadata: object) -> Path:
    """A copy of the written train dataset as `dataset_id` under `into`, its dataset metadata updated."""
    copy = shutil.copytree(root / TRAIN_ID, into / dataset_id)
    if metadata:
        (copy / "data" / "metadata.json").write_text(
            json.dumps({**json.loads((copy / "data" / "metadata.json").read_text()), **metadata})
        )
    return copy


def test_merge_keeps_every_episode_in_order_with_its_seed(
    root: Path, recording: Recording, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    teleop = [recording.episodes[2], recording.episodes[0]]
    write_dataset(TELEOP_ID, teleop, tmp_path, task=TASK, variant=VARIANT, algorithm="trail.teleop")
    path = merging.merge_datasets([root / TRAIN_ID, TELEOP_ID], MIXED_ID, tmp_path)
    assert path == tmp_path / MIXED_ID and _hidden(tmp_path) == []
    merged = load_episodes(MIXED_ID, tmp_path)
    assert [e.seed for e in merged] == [0, 1, 2, 2, 0]
    for loaded, recorded in zip(merged, [*recording.episodes, *teleop], strict=True):
        _assert_same(loaded, recorded)

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset = minari.load_dataset(MIXED_ID)
    assert dataset.total_episodes == 5 and dataset.total_steps == 500
    metadata = dataset.storage.metadata
    assert metadata["trail_merged_from"] == [str(root / TRAIN_ID), TELEOP_ID]
    assert metadata["algorithm_name"] == f"mixed: {SCRIPTED}, trail.teleop"
    assert (metadata["trail_task"], metadata["trail_variant"]) == (TASK, VARIANT)
    assert "merge" in metadata["description"].lower() and TELEOP_ID in metadata["description"]
    assert [m["seed"] for m in dataset.storage.get_episode_metadata(range(5))] == [0, 1, 2, 2, 0]


@pytest.mark.parametrize(
    ("changed", "shown"),
    [({"trail_task": "jaco/stack"}, "task jaco/stack"), ({"trail_variant": {"episode_length": 50}}, "50")],
)
def test_merge_refuses_another_task_or_variant_and_writes_nothing(
    root: Path, tmp_path: Path, changed: dict, shown: str
) -> None:
    other = _copy(root, tmp_path / "other", **changed)
    with pytest.raises(DemoError) as error:
        merging.merge_datasets([TRAIN_ID, other], MIXED_ID, root)
    message = str(error.value)
    assert str(other) in message and shown in message and TASK in message and "\n" not in message
    assert not (root / MIXED_ID).exists() and _hidden(root) == []


def test_merge_takes_a_variant_that_spells_out_the_env_defaults(root: Path, tmp_path: Path) -> None:
    """trail-launch records its demos with image_size, observation and episode_length written out."""
    spelt = _copy(root, tmp_path / "spelt", trail_variant={**VARIANT, "image_size": 64, "observation": "pixels"})
    merging.merge_datasets([root / TRAIN_ID, spelt], MIXED_ID, tmp_path)
    assert count_episodes(MIXED_ID, tmp_path) == 2 * count_episodes(TRAIN_ID, root)


@pytest.mark.parametrize(
    ("sources", "dataset_id", "match"),
    [
        ([TRAIN_ID], MIXED_ID, "at least 2"),
        ([TRAIN_ID, "trail/jaco-none/expert-v0"], MIXED_ID, "trail/jaco-none/expert-v0.*not found"),
        ([TRAIN_ID, TRAIN_ID], "trail/mixed", "'trail/mixed'.*name-vN"),
        ([TRAIN_ID, TRAIN_ID], "../mixed-v0", "name-vN"),
    ],
)
def test_merge_refuses_bad_sources_and_ids(root: Path, sources: list[str], dataset_id: str, match: str) -> None:
    with pytest.raises(DemoError, match=match) as error:
        merging.merge_datasets(sources, dataset_id, root)
    assert "\n" not in str(error.value) and _hidden(root) == []


def test_merge_refuses_an_existing_target_unless_forced_even_onto_a_source(root: Path, tmp_path: Path) -> None:
    _copy(root, tmp_path)
    before = (tmp_path / TRAIN_ID / "data" / "main_data.hdf5").read_bytes()
    with pytest.raises(DemoError, match="--force"):
        merging.merge_datasets([TRAIN_ID, root / TRAIN_ID], TRAIN_ID, tmp_path)
    assert (tmp_path / TRAIN_ID / "data" / "main_data.hdf5").read_bytes() == before
    merging.merge_datasets([TRAIN_ID, root / TRAIN_ID], TRAIN_ID, tmp_path, force=True)
    assert [e.seed for e in load_episodes(TRAIN_ID, tmp_path)] == [0, 1, 2, 0, 1, 2]
    assert count_episodes(TRAIN_ID, tmp_path) == 6 and _hidden(tmp_path) == []
    metadata = json.loads((tmp_path / TRAIN_ID / "data" / "metadata.json").read_text())
    assert metadata["algorithm_name"] == SCRIPTED and metadata["trail_merged_from"] == [TRAIN_ID, str(root / TRAIN_ID)]


@pytest.mark.parametrize(
    ("argv", "shown"),
    [
        ([], "--task"),
        (["--into", MIXED_ID], "--into needs --merge"),
        (["--merge", "a", "b"], "--merge needs --into"),
        (["--merge", "--into", MIXED_ID], "--merge"),
        (["--merge", "a", "b", "--into", MIXED_ID, "--task", TASK], "--merge takes no --task"),
        (["--merge", TRAIN_ID, "--into", MIXED_ID], "at least 2"),
        (["--merge", TRAIN_ID, "trail/jaco-none/expert-v0", "--into", MIXED_ID], "not found"),
        (["--merge", TRAIN_ID, TRAIN_ID, "--into", "mixed"], "name-vN"),
        (["--merge", TRAIN_ID, TRAIN_ID, "--into", TRAIN_ID], "--force"),
    ],
)
def test_cli_merge_usage_errors_exit_2_with_one_line(
    argv: list[str], shown: str, root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main([*argv, "--out", str(root)]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("trail-demos: error:") and captured.err.count("\n") == 1
    assert shown in captured.err and captured.out == ""
    assert not (root / MIXED_ID).exists() and _hidden(root) == []


def test_cli_merges_and_reports_each_source(root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _copy(root, tmp_path, TELEOP_ID, algorithm_name="trail.teleop")
    argv = ["--merge", str(root / TRAIN_ID), TELEOP_ID, "--into", MIXED_ID, "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out.count("\n") == 1
    assert MIXED_ID in captured.out and "6 episodes" in captured.out
    assert f"3 from {root / TRAIN_ID}" in captured.out and f"3 from {TELEOP_ID}" in captured.out
    assert [e.seed for e in load_episodes(MIXED_ID, tmp_path)] == [0, 1, 2, 0, 1, 2]
    assert cli.main(argv) == 2 and "--force" in capsys.readouterr().err
    assert cli.main([*argv, "--force"]) == 0


def test_cli_records_both_splits_and_respects_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--task", TASK, "--episodes", "2", "--holdout", "1", "--out", str(tmp_path), "--set", "episode_length=100"]
    assert cli.main(argv) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    assert TRAIN_ID in summary and HOLDOUT_ID in summary and "discarded 0" in summary
    assert [e.seed for e in load_episodes(TRAIN_ID, tmp_path)] == [0, 1]
    assert [e.seed for e in load_episodes(HOLDOUT_ID, tmp_path)] == [HOLDOUT_SEED_OFFSET]
    meta = json.loads((tmp_path / HOLDOUT_ID / "data" / "metadata.json").read_text())
    assert meta["trail_first_seed"] == HOLDOUT_SEED_OFFSET

    before = (tmp_path / TRAIN_ID / "data" / "main_data.hdf5").read_bytes()
    assert cli.main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "--force" in error and str(tmp_path / TRAIN_ID) in error
    assert (tmp_path / TRAIN_ID / "data" / "main_data.hdf5").read_bytes() == before
    assert cli.main([*argv, "--seed", "5", "--force"]) == 0
    assert [e.seed for e in load_episodes(TRAIN_ID, tmp_path)] == [5, 6]


@pytest.mark.parametrize(
    "argv",
    [
        ["--task", "jaco/nope"],
        ["--task", TASK, "--episodes", "0"],
        ["--task", TASK, "--episodes", "many"],
        ["--task", TASK, "--holdout", "-1"],
        ["--task", TASK, "--set", "distractors"],
        ["--task", TASK, "--set", "colour=red"],
        ["--task", TASK, "--set", "distractors=99"],
    ],
)
def test_cli_bad_input_exits_2_and_touches_nothing(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("trail-demos: error:") and captured.err.count("\n") == 1
    assert captured.out == "" and not out.exists()


def test_cli_preview_renders_instead_of_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    calls = []
    preview = types.ModuleType("trail.tasks.preview")
    preview.render_preview = lambda tasks, path: calls.append((tasks, path))
    monkeypatch.setitem(sys.modules, "trail.tasks.preview", preview)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    path = tmp_path / "preview.png"
    assert cli.main(["--task", TASK, "--set", "distractors=2", "--preview", str(path)]) == 0
    assert calls == [([(TASK, {"distractors": 2})], path)]
    assert str(path) in capsys.readouterr().out and not (tmp_path / "datasets").exists()


def test_cli_records_sawyer_lift_with_both_cameras(tmp_path: Path) -> None:
    argv = ["--task", "sawyer/lift", "--episodes", "2", "--holdout", "0", "--out", str(tmp_path),
            "--set", "episode_length=60"]  # fmt: skip
    assert cli.main(argv) == 0
    train_id, _ = dataset_ids("sawyer/lift", {"episode_length": 60})
    episodes = load_episodes(train_id, tmp_path)
    assert [e.seed for e in episodes] == [0, 1] and all(e.successes[-1] for e in episodes)
    first = episodes[0]
    assert first.observations["pixels_front_left"].shape == (61, 64, 64, 3)
    assert first.observations["pixels_front_right"].shape == (61, 64, 64, 3)
    assert first.actions.shape == (60, 7)
    env = make("sawyer/lift", episode_length=60)
    obs, _ = env.reset(seed=first.seed)
    for key, value in obs.items():  # the recorded seed reproduces the first frame of both cameras
        np.testing.assert_array_equal(first.observations[key][0], value, err_msg=key)
    # seeded_from: a new Sawyer env starts from the recorded initial states.
    seeded = make_task("sawyer/lift", seeded_from=str(tmp_path / train_id), episode_length=60)
    recorded = [e.initial_poses["red_block"][:3] for e in episodes]
    for seed in range(4):
        seeded.reset(seed=seed)
        start = seeded.unwrapped.initial_poses["red_block"][:3]
        assert any(np.allclose(start, pose, atol=1e-6) for pose in recorded)
