"""A teleoperation session: one env stepped with the operator's commands, its episodes kept or discarded.

Kept episodes are staged at once, one lossless `.npz` each, under `<root>/.trail-teleop/<dataset>/`, so an
interrupted session loses none of them: the same command run again resumes with the episodes kept so far.
The Minari datasets are written only when every split has its episodes, and the staging goes then.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from trail.demos.checks import episode_problem, space_problem
from trail.demos.episodes import DemoError, Episode, EpisodeSteps
from trail.demos.record import HOLDOUT_SEED_OFFSET
from trail.demos.store import dataset_ids, write_dataset
from trail.envs import make_task
from trail.errors import first_line
from trail.observations import CAMERA_PREFIX
from trail.teleop.commands import Command, CommandMapper

STAGING = ".trail-teleop"
ALGORITHM = "trail.teleop"
READY, RUNNING, PAUSED, ENDED, DONE = "ready", "running", "paused", "ended", "done"


@dataclasses.dataclass(frozen=True)
class Split:
    """One dataset the session fills: its id, how many episodes it wants, and its first seed."""

    name: str  # "train" or "holdout"
    dataset_id: str
    wanted: int
    first_seed: int


def splits(task: str, variant: Mapping[str, Any], episodes: int, holdout: int, seed: int) -> list[Split]:
    """The train split `trail/<task>/teleop-v0` (seeds from `seed`) and, if `holdout`, the holdout split
    `.../teleop-holdout-v0` (seeds from seed + 1,000,000): the scripted datasets' names, a human's version."""
    base = dataset_ids(task, dict(variant))[0].rsplit("/", 1)[0]  # trail/<task>[-<variant>]
    wanted = [Split("train", f"{base}/teleop-v0", episodes, seed)]
    if holdout:
        wanted.append(Split("holdout", f"{base}/teleop-holdout-v0", holdout, seed + HOLDOUT_SEED_OFFSET))
    return wanted


class Staging:
    """Kept episodes on disk, one `.npz` per episode and split, each written whole or not at all."""

    def __init__(self, root: Path, dataset_id: str):
        self.path = root / STAGING / dataset_id.replace("/", "--")

    def files(self, split: str) -> list[Path]:
        return sorted((self.path / split).glob("episode-*.npz"))

    def save(self, split: str, index: int, episode: Episode) -> Path:
        folder = self.path / split
        folder.mkdir(parents=True, exist_ok=True)
        final = folder / f"episode-{index:05d}.npz"
        partial = folder / f".episode-{index:05d}.npz.tmp-{os.getpid()}"
        arrays = {f"observations/{key}": value for key, value in episode.observations.items()}
        with partial.open("wb") as file:
            np.savez(
                file, **arrays, actions=episode.actions, rewards=episode.rewards, terminations=episode.terminations,
                truncations=episode.truncations, successes=episode.successes,
                commands=episode.commands if episode.commands is not None else np.zeros((0, 5), np.float32),
                seed=np.int64(episode.seed), initial_poses=np.array(json.dumps(episode.initial_poses)),
            )  # fmt: skip
            file.flush()
            os.fsync(file.fileno())
        os.replace(partial, final)
        return final

    def load(self, split: str) -> list[Episode]:
        """The kept episodes of `split`; DemoError naming a staged file that is damaged or not an episode."""
        return [self._load(path) for path in self.files(split)]

    @staticmethod
    def _load(path: Path) -> Episode:
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            episode = Episode(
                observations={k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("observations/")},
                actions=arrays["actions"], rewards=arrays["rewards"], terminations=arrays["terminations"],
                truncations=arrays["truncations"], successes=arrays["successes"], seed=int(arrays["seed"]),
                initial_poses=json.loads(str(arrays["initial_poses"])), commands=arrays["commands"],
            )  # fmt: skip
        except Exception as error:  # a damaged zip, a missing array, a torn header: open-ended, like any decoder's
            raise DemoError(f"staged episode {path} cannot be read ({first_line(error)}); remove it to record "
                                  "that episode again") from None  # fmt: skip
        problem = episode_problem(episode)
        if problem is not None:
            raise DemoError(f"staged episode {path} is not an episode: {problem}; remove it to record it again")
        return episode

    def clear(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
        parent = self.path.parent
        if parent.is_dir() and not any(parent.iterdir()):
            parent.rmdir()


class TeleopSession:
    """The env, the episode being recorded, and the kept ones. Not thread-safe: one thread makes and calls it
    (MuJoCo's GL context belongs to the thread that rendered first)."""

    def __init__(
        self,
        task: str,
        variant: Mapping[str, Any],
        wanted: list[Split],
        root: Path,
        *,
        view_size: int = 256,
    ):
        self.task, self.variant, self.wanted, self.root = task, dict(variant), wanted, root
        self.staging = Staging(root, wanted[0].dataset_id)
        self.kept = {split.name: self.staging.load(split.name) for split in wanted}
        for split in wanted:
            if len(self.kept[split.name]) > split.wanted:
                raise DemoError(
                    f"{self.staging.path / split.name} holds {len(self.kept[split.name])} kept {split.name} episodes, "
                    f"more than the {split.wanted} asked for"
                )
        self.resumed = sum(len(v) for v in self.kept.values())
        self.discarded = 0
        self.view_size = view_size
        render = {"render_mode": "rgb_array", "render_size": view_size} if view_size else {}
        self.env = make_task(task, **self.variant, **render).unwrapped
        for split in wanted:
            for index, episode in enumerate(self.kept[split.name]):
                problem = space_problem(episode, self.env.observation_space, self.env.action_space)
                if problem is not None:
                    self.env.close()
                    raise DemoError(f"{self.staging.files(split.name)[index]} was not recorded on {task} with "
                                          f"variant {self.variant}: {problem}")  # fmt: skip
        self.mapper = CommandMapper(self.env)
        self.period = self.mapper.period
        self._next_seed = {
            split.name: max((e.seed + 1 for e in self.kept[split.name]), default=split.first_seed) for split in wanted
        }
        self.state = DONE
        self.pause_reason = ""
        if not self.done:
            self._begin(self._next_seed[self.split.name])

    # ---- what the page shows --------------------------------------------------------------------------------
    @property
    def split(self) -> Split:
        """The split being filled: train first, then holdout."""
        return next((s for s in self.wanted if len(self.kept[s.name]) < s.wanted), self.wanted[-1])

    @property
    def done(self) -> bool:
        return all(len(self.kept[s.name]) >= s.wanted for s in self.wanted)

    def status(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "state": self.state,
            "pause_reason": self.pause_reason,
            "split": self.split.name,
            "dataset": self.split.dataset_id,
            "seed": self.seed,
            "step": len(self.steps),
            "episode_length": self.env.episode_length,
            "success": self.steps.successes[-1],
            "return": float(sum(self.steps.rewards)),
            "kept": {s.name: len(self.kept[s.name]) for s in self.wanted},
            "wanted": {s.name: s.wanted for s in self.wanted},
            "discarded": self.discarded,
            "period_ms": 1000.0 * self.period,
        }

    def view(self) -> np.ndarray:
        """The operator's view: the cameras side by side at `view_size`, or the observation frames themselves."""
        if self.view_size:
            return self.env.render()
        frame = self.steps.frames[-1]
        return np.concatenate([frame[f"{CAMERA_PREFIX}{c}"] for c in self.env.workspace.cameras], axis=1)

    # ---- what the operator does ---------------------------------------------------------------------------
    def step(self, command: Command) -> None:
        """One control step with `command`; the episode ends when the env truncates (or terminates).

        A ready episode starts only with a command that moves or grips: a still step, queued for the episode
        that a discard or restart has just replaced, must not start the next one."""
        if self.state not in (READY, RUNNING) or (self.state == READY and command == Command()):
            return
        self.state = RUNNING
        action = self.mapper(command)
        step = self.env.step(action)
        self.steps.add(action, step)
        self.commands.append(command.as_list())
        if step[2] or step[3]:  # terminated or truncated
            self.state = ENDED

    def pause(self, reason: str = "paused") -> None:
        if self.state in (READY, RUNNING):
            self.state, self.pause_reason = PAUSED, reason

    def resume(self) -> None:
        if self.state == PAUSED:
            self.state, self.pause_reason = (RUNNING if len(self.steps) else READY), ""

    def restart(self) -> None:
        """The episode again from its first frame (the same seed, so the same initial state)."""
        if self.state != DONE:
            self._begin(self.seed)

    def discard(self) -> None:
        if self.state != DONE:
            self.discarded += 1
            self._begin(self.seed + 1)

    def keep(self) -> bool:
        """Stage the finished episode and start the next; False if the episode has not ended."""
        if self.state != ENDED:
            return False
        split = self.split
        episode = self.episode()
        self.staging.save(split.name, len(self.kept[split.name]), episode)
        self.kept[split.name].append(episode)
        self._next_seed[split.name] = self.seed + 1
        if self.done:
            self.state = DONE
        else:
            self._begin(self._next_seed[self.split.name])
        return True

    def episode(self) -> Episode:
        commands = np.asarray(self.commands, dtype=np.float32).reshape(-1, 5)
        return self.steps.episode(self.seed, self.initial_poses, commands)

    def write(self, force: bool = False, latency: Mapping[str, float] | None = None) -> list[Path]:
        """Write every split's Minari dataset (once all are complete) and remove the staging."""
        if not self.done:
            raise DemoError("the session's datasets are not complete yet")
        written = []
        for split in self.wanted:
            episodes = self.kept[split.name]
            metadata = {
                "trail_first_seed": split.first_seed,
                "trail_successes": sum(e.success for e in episodes),
                "trail_teleop_latency_ms": dict(latency or {}),
                "trail_written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            }
            written.append(
                write_dataset(
                    split.dataset_id, episodes, self.root, task=self.task, variant=self.variant, force=force,
                    metadata=metadata, algorithm=ALGORITHM,
                    description=f"Teleoperated episodes of {self.task}, variant {self.variant}, pixels lossless.",
                )
            )  # fmt: skip
        self.staging.clear()
        return written

    def close(self) -> None:
        self.env.close()

    def _begin(self, seed: int) -> None:
        self.seed = seed
        observation, info = self.env.reset(seed=seed)
        self.initial_poses = {name: list(pose) for name, pose in self.env.initial_poses.items()}
        self.mapper.reset()
        self.steps = EpisodeSteps(observation, info)
        self.commands: list[list[float]] = []
        self.state, self.pause_reason = READY, ""
