"""Task props built from MuJoCo primitives: blocks, an open box, a banana, a peg and its fixture.

Each builder adds a body to the scene's worldbody and returns a `Prop`: that body (free-jointed when the prop
moves) plus the geometry a task's success check and a scripted expert need (resting height, footprint, grasp
height).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from dm_control import mjcf

COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.12, 0.10, 1.0),
    "blue": (0.12, 0.30, 0.85, 1.0),
    "green": (0.15, 0.65, 0.20, 1.0),
    "yellow": (0.95, 0.82, 0.15, 1.0),
    "purple": (0.55, 0.20, 0.70, 1.0),
    "orange": (0.95, 0.50, 0.10, 1.0),
    "cyan": (0.10, 0.75, 0.80, 1.0),
    "wood": (0.70, 0.52, 0.30, 1.0),
    "grey": (0.45, 0.47, 0.50, 1.0),
}
DISTRACTOR_COLOURS = ("green", "yellow", "purple", "orange", "cyan")

# Light props and high friction let the Jaco hand's weak (1 N m) finger servos hold them.
_FRICTION = (1.5, 0.01, 0.001)
_DENSITY = 400.0


@dataclasses.dataclass(frozen=True)
class Prop:
    """A prop's MJCF body and the numbers tasks and experts use about it (metres, body frame)."""

    name: str
    body: mjcf.Element
    free: bool
    rest_height: float  # body-origin height above the table when resting upright
    footprint: float  # radius of the circle that holds the prop seen from above
    grasp_height: float = 0.0  # body-frame z at which the hand should close on the prop


def _free_body(worldbody: mjcf.Element, name: str) -> mjcf.Element:
    body = worldbody.add("body", name=name)
    body.add("freejoint", name=f"{name}_joint")
    return body


def block(worldbody: mjcf.Element, name: str, half_size: float = 0.02, colour: str = "red") -> Prop:
    """A free cube of side 2 * half_size."""
    body = _free_body(worldbody, name)
    body.add(
        "geom",
        name=f"{name}_geom",
        type="box",
        size=[half_size] * 3,
        rgba=COLOURS[colour],
        friction=_FRICTION,
        density=_DENSITY,
        condim=4,
        solref=[0.01, 1],
    )
    return Prop(name, body, True, half_size, half_size * np.sqrt(2.0), 0.0)


def open_box(
    worldbody: mjcf.Element, name: str, inner_half: float = 0.045, wall_height: float = 0.04, wall: float = 0.006
) -> Prop:
    """A fixed open-topped container with a square floor of inner side 2 * inner_half."""
    body = worldbody.add("body", name=name)
    rgba = COLOURS["wood"]
    outer = inner_half + wall
    body.add("geom", name=f"{name}_floor", type="box", size=[outer, outer, wall / 2], pos=[0, 0, wall / 2], rgba=rgba)
    half_h = wall_height / 2
    for i, (x, y, sx, sy) in enumerate(
        [
            (outer - wall / 2, 0, wall / 2, outer),
            (-outer + wall / 2, 0, wall / 2, outer),
            (0, outer - wall / 2, outer, wall / 2),
            (0, -outer + wall / 2, outer, wall / 2),
        ]
    ):
        body.add("geom", name=f"{name}_wall{i}", type="box", size=[sx, sy, half_h], pos=[x, y, half_h], rgba=rgba)
    return Prop(name, body, False, 0.0, outer * np.sqrt(2.0), 0.0)


def banana(worldbody: mjcf.Element, name: str = "banana") -> Prop:
    """A curved banana of overlapping flattened ellipsoids along an arc, lying flat; grasped at its middle.

    The flattened cross-section (3.4 cm wide, 2.6 cm tall) keeps it from rolling in the hand or on a block.
    """
    body = _free_body(worldbody, name)
    half_width, half_height, arc_radius, segments = 0.017, 0.013, 0.11, 6
    angles = np.linspace(-0.6, 0.6, segments + 1)
    points = np.stack([arc_radius * np.sin(angles), arc_radius * (1 - np.cos(angles)), np.zeros_like(angles)], 1)
    points[:, 1] -= points[:, 1].mean()  # put the arc's centre of mass near the body origin
    for i in range(segments):
        start, stop = points[i], points[i + 1]
        taper = 0.75 if i in (0, segments - 1) else 1.0
        heading = float(np.arctan2(*(stop - start)[1::-1]))
        body.add(
            "geom",
            name=f"{name}_seg{i}",
            type="ellipsoid",
            pos=(start + stop) / 2,
            quat=[np.cos(heading / 2), 0, 0, np.sin(heading / 2)],
            size=[0.6 * np.linalg.norm(stop - start) + 0.004, half_width * taper, half_height * taper],
            rgba=COLOURS["yellow"],
            friction=_FRICTION,
            density=_DENSITY,
            condim=4,
            solref=[0.01, 1],
        )
    tip = points[0]
    body.add(
        "geom",
        name=f"{name}_stem",
        type="capsule",
        fromto=[*tip, *(tip + np.array([-0.012, 0.008, 0.004]))],
        size=[0.005],
        rgba=(0.35, 0.25, 0.1, 1),
        density=_DENSITY,
        contype=0,
        conaffinity=0,
    )
    return Prop(name, body, True, half_height, 0.07, 0.0)


def peg(worldbody: mjcf.Element, name: str = "peg", half_width: float = 0.016, half_height: float = 0.04) -> Prop:
    """An upright square peg, grasped near its top."""
    body = _free_body(worldbody, name)
    body.add(
        "geom",
        name=f"{name}_geom",
        type="box",
        size=[half_width, half_width, half_height],
        rgba=COLOURS["red"],
        friction=_FRICTION,
        density=_DENSITY,
        condim=4,
        solref=[0.01, 1],
    )
    return Prop(name, body, True, half_height, half_width * np.sqrt(2.0), half_height * 0.45)


def fixture(
    worldbody: mjcf.Element,
    name: str = "fixture",
    hole_half: float = 0.026,
    outer_half: float = 0.05,
    height: float = 0.04,
) -> Prop:
    """A fixed square collar with a square through-hole of side 2 * hole_half."""
    body = worldbody.add("body", name=name)
    rgba = COLOURS["grey"]
    half_h = height / 2
    side = (outer_half - hole_half) / 2
    mid = hole_half + side
    for i, (x, y, sx, sy) in enumerate(
        [(mid, 0, side, outer_half), (-mid, 0, side, outer_half), (0, mid, hole_half, side), (0, -mid, hole_half, side)]
    ):
        body.add("geom", name=f"{name}_wall{i}", type="box", size=[sx, sy, half_h], pos=[x, y, half_h], rgba=rgba)
    return Prop(name, body, False, 0.0, outer_half * np.sqrt(2.0), 0.0)


def target(worldbody: mjcf.Element, name: str = "target", radius: float = 0.02) -> Prop:
    """A fixed, intangible coloured sphere marking a point to reach."""
    body = worldbody.add("body", name=name)
    body.add("geom", name=f"{name}_geom", type="sphere", size=[radius], rgba=(0.1, 0.85, 0.3, 0.8),
             contype=0, conaffinity=0)  # fmt: skip
    return Prop(name, body, False, radius, radius, 0.0)
