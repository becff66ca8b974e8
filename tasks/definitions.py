"""Workspace-agnostic task definitions: which props, where they start, when the task is solved.

A task never touches the robot. The scripted experts read `PickPlace`, which says what to grasp and
where to put it, and turn it into Cartesian motion for whichever workspace runs the task.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Mapping, Sequence
from typing import ClassVar

import numpy as np
from dm_control import mjcf

from trail.tasks import props as props_lib
from trail.tasks.props import Prop

_PLACEMENT_MARGIN = 0.025  # free space around a task prop's footprint at the start: room for a finger
_DISTRACTOR_MARGIN = (0.015, 0.005)  # distractor to task prop, distractor to distractor (never grasped)
_PLACEMENT_BATCH, _PLACEMENT_BATCHES = 256, 400  # rejection-sampling budget: 102,400 candidate starts


@dataclasses.dataclass(frozen=True)
class PropView:
    """A prop's current pose: world position of its body origin and rotation matrix."""

    prop: Prop
    pos: np.ndarray
    mat: np.ndarray

    @property
    def yaw(self) -> float:
        return float(np.arctan2(self.mat[1, 0], self.mat[0, 0]))

    def local(self, point: np.ndarray) -> np.ndarray:
        """A world point in this prop's body frame."""
        return self.mat.T @ (np.asarray(point) - self.pos)

    @property
    def height(self) -> float:
        """Body-origin height above its resting height on the table."""
        return float(self.pos[2] - self.prop.rest_height)


@dataclasses.dataclass(frozen=True)
class PickPlace:
    """What the scripted expert does: grasp `prop`, then place it with its origin at `place` (or hold it up)."""

    prop: str
    place: np.ndarray | None  # None: lift and hold
    yaw_symmetry: float  # grasp yaw repeats every this many radians (pi/2 for a cube)
    grasp_yaw_offset: float = 0.0  # added to the prop's yaw to get the closing direction


@dataclasses.dataclass(frozen=True)
class MoveTo:
    """What the scripted expert does on a reaching task: bring the tool centre point to `target`."""

    target: np.ndarray


def yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


class TaskDef(abc.ABC):
    """A task: `add_props` builds its props, `sample_poses` draws a start, `success` checks the goal."""

    name: ClassVar[str]
    lift_height: ClassVar[float] = 0.10

    @abc.abstractmethod
    def add_props(self, worldbody: mjcf.Element) -> list[Prop]: ...

    @abc.abstractmethod
    def success(self, props: Mapping[str, PropView], tool: np.ndarray) -> bool:
        """Whether the task is solved, given the props and the robot's tool centre point (world position)."""

    @abc.abstractmethod
    def expert_goal(self, props: Mapping[str, PropView]) -> PickPlace | MoveTo: ...

    def sample_poses(
        self,
        rng: np.random.Generator,
        half: float,
        scene_props: Sequence[Prop],
        distractors: Sequence[Prop] = (),
        distractor_half: float | None = None,
    ) -> dict[str, list[float]]:
        """Uniform positions and yaws, by rejection: exactly uniform over the starts where no footprints overlap.

        Task props start in the workspace square of half-width `half`; distractors anywhere in the (larger, on
        camera) square of half-width `distractor_half`, so that many of them still fit.
        """
        everything = [*scene_props, *distractors]
        count = len(everything)
        halves = np.array([half] * len(scene_props) + [distractor_half or half] * len(distractors))
        radius = np.array([p.footprint for p in everything])
        is_task = np.arange(count) < len(scene_props)
        both, either = is_task[:, None] & is_task[None], is_task[:, None] | is_task[None]
        margin = np.where(both, _PLACEMENT_MARGIN, np.where(either, *_DISTRACTOR_MARGIN))
        rows, cols = np.triu_indices(count, 1)
        needed = (radius[:, None] + radius[None] + margin)[rows, cols]
        for _ in range(_PLACEMENT_BATCHES):
            xy = rng.uniform(-1.0, 1.0, (_PLACEMENT_BATCH, count, 2)) * halves[None, :, None]
            gaps = np.linalg.norm(xy[:, rows] - xy[:, cols], axis=-1)
            feasible = (gaps >= needed).all(axis=1)
            if feasible.any():
                chosen = xy[int(np.argmax(feasible))]
                yaws = rng.uniform(-np.pi, np.pi, count)
                return {
                    p.name: [float(x), float(y), p.rest_height, *yaw_quat(yaw)]
                    for p, (x, y), yaw in zip(everything, chosen, yaws, strict=True)
                }
        raise RuntimeError(
            f"{self.name}: could not place {len(scene_props)} props and {len(distractors)} distractors without "
            "overlap; use fewer distractors"
        )

    # Tasks are frozen singletons, so they hash by type for the scene cache.
    def __hash__(self) -> int:
        return hash(type(self))

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other)


def _on_top(top: PropView, base: PropView, base_half_height: float, xy_tolerance: float, z_tolerance: float) -> bool:
    """`top` rests on `base`: centred within `xy_tolerance` and its origin at resting height over it."""
    offset = top.pos - base.pos
    expected = base_half_height + top.prop.rest_height
    return bool(np.linalg.norm(offset[:2]) < xy_tolerance and abs(offset[2] - expected) < z_tolerance)


class Lift(TaskDef):
    """Lift the red cube 10 cm above the table."""

    name = "lift"

    def add_props(self, worldbody):
        return [props_lib.block(worldbody, "red_block", 0.02, "red")]

    def success(self, props, tool):
        return props["red_block"].height > self.lift_height

    def expert_goal(self, props):
        return PickPlace("red_block", None, np.pi / 2)


class Box(TaskDef):
    """Put the red cube into the open box."""

    name = "box"
    inner_half, wall_height = 0.045, 0.04

    def add_props(self, worldbody):
        return [
            props_lib.block(worldbody, "red_block", 0.02, "red"),
            props_lib.open_box(worldbody, "box", self.inner_half, self.wall_height),
        ]

    def success(self, props, tool):
        cube, box = props["red_block"], props["box"]
        local = box.local(cube.pos)
        return bool(np.abs(local[:2]).max() < self.inner_half and local[2] < self.wall_height)

    def expert_goal(self, props):
        box = props["box"]
        return PickPlace("red_block", box.pos + np.array([0.0, 0.0, self.wall_height + 0.02]), np.pi / 2)


class Stack(TaskDef):
    """Put the red cube on the blue cube."""

    name = "stack"
    base_half = 0.025

    def add_props(self, worldbody):
        return [
            props_lib.block(worldbody, "red_block", 0.02, "red"),
            props_lib.block(worldbody, "blue_block", self.base_half, "blue"),
        ]

    def success(self, props, tool):
        return _on_top(props["red_block"], props["blue_block"], self.base_half, 0.02, 0.01)

    def expert_goal(self, props):
        base = props["blue_block"]
        return PickPlace("red_block", base.pos + np.array([0.0, 0.0, self.base_half + 0.02 + 0.008]), np.pi / 2)


class StackBanana(TaskDef):
    """Put the banana on the block."""

    name = "stack_banana"
    base_half = 0.03

    def add_props(self, worldbody):
        return [props_lib.banana(worldbody, "banana"), props_lib.block(worldbody, "blue_block", self.base_half, "blue")]

    def success(self, props, tool):
        return _on_top(props["banana"], props["blue_block"], self.base_half, self.base_half, 0.015)

    def expert_goal(self, props):
        base = props["blue_block"]
        height = self.base_half + props["banana"].prop.rest_height + 0.01
        return PickPlace("banana", base.pos + np.array([0.0, 0.0, height]), np.pi, np.pi / 2)


class Insertion(TaskDef):
    """Insert the peg at least 2 cm deep into the fixture's hole."""

    name = "insertion"
    hole_half, fixture_height, depth = 0.026, 0.04, 0.02

    def add_props(self, worldbody):
        return [
            props_lib.peg(worldbody, "peg"),
            props_lib.fixture(worldbody, "fixture", self.hole_half, 0.05, self.fixture_height),
        ]

    def success(self, props, tool):
        peg, fixture = props["peg"], props["fixture"]
        local = fixture.local(peg.pos)
        bottom = local[2] - peg.prop.rest_height
        return bool(np.abs(local[:2]).max() < self.hole_half and bottom < self.fixture_height - self.depth)

    def expert_goal(self, props):
        fixture = props["fixture"]
        height = props["peg"].prop.rest_height + 0.005  # peg bottom 5 mm above the table, inside the hole
        return PickPlace("peg", fixture.pos + np.array([0.0, 0.0, height]), np.pi / 2)


class Reach(TaskDef):
    """Bring the pinch site within 2 cm of the target sphere (the loop's learning check, from features)."""

    name = "reach"
    tolerance, low, high = 0.02, 0.05, 0.15  # target centre height range above the table

    def add_props(self, worldbody):
        return [props_lib.target(worldbody, "target", 0.02)]

    def sample_poses(self, rng, half, scene_props, distractors=(), distractor_half=None):
        poses = super().sample_poses(rng, half, scene_props, distractors, distractor_half)
        poses["target"][2] = float(rng.uniform(self.low, self.high))
        return poses

    def success(self, props, tool):
        return bool(np.linalg.norm(tool - props["target"].pos) < self.tolerance)

    def expert_goal(self, props):
        return MoveTo(props["target"].pos)


TASKS: dict[str, TaskDef] = {t.name: t for t in (Lift(), Box(), Stack(), StackBanana(), Insertion(), Reach())}
