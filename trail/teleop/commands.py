"""Operator commands (tool translation, yaw, grip) and the action each one becomes in a workspace.

Both workspaces' cameras look along world +y with +x to the right, so a command's x is screen-right, y is
into the screen and z is up. On the Sawyer, whose actions are a Cartesian twist and a jaw position, a
command is its action. On the Jaco, whose actions are joint velocities, the workspace's damped least squares
turns the command's twist (plus a term that keeps the fingers pointing down) into them, as the scripted
expert does.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from trail.demos.store import COMMAND_AXES
from trail.tasks.env import ManipulationEnv
from trail.tasks.workspace import down_rotation, rotation_error

# Jaco: the tool speeds a full command asks for (the scripted expert moves at 0.12-0.2 m/s).
JACO_LINEAR_SPEED = 0.15  # m/s
JACO_YAW_SPEED = 1.0  # rad/s
ORIENTATION_GAIN = 3.0  # 1/s: how fast the Jaco's fingers are turned back to pointing down
AXES = COMMAND_AXES

# The page's keyboard bindings: key (KeyboardEvent.code) -> (axis, value while held). Space toggles the grip.
KEYS: dict[str, tuple[str, float]] = {
    "KeyD": ("x", 1.0),
    "KeyA": ("x", -1.0),
    "KeyW": ("y", 1.0),
    "KeyS": ("y", -1.0),
    "KeyR": ("z", 1.0),
    "KeyF": ("z", -1.0),
    "KeyQ": ("yaw", 1.0),
    "KeyE": ("yaw", -1.0),
}
KEY_HELP = (
    ("W / S", "away from / towards the camera"),
    ("A / D", "left / right"),
    ("R / F", "up / down"),
    ("Q / E", "turn the hand left / right"),
    ("Space", "close / open the hand"),
    ("Shift", "held: a third of the speed"),
    ("P", "pause / resume"),
    ("Enter", "keep the finished episode"),
    ("Backspace", "discard the episode"),
    ("Escape", "restart the episode from its first frame"),
)


@dataclasses.dataclass(frozen=True)
class Command:
    """One control step's operator input: x, y, z and yaw in [-1, 1] (fractions of full speed), grip in [0, 1]."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    grip: float = 0.0

    @classmethod
    def parse(cls, message: Mapping[str, Any]) -> Command:
        """The command in a page's message, clipped into range; missing axes are 0, bad values a ValueError."""
        values = {}
        for axis in AXES:
            value = float(message.get(axis, 0.0))
            if not math.isfinite(value):
                raise ValueError(f"command {axis}={value}: expected a finite number")
            values[axis] = min(max(value, 0.0 if axis == "grip" else -1.0), 1.0)
        return cls(**values)

    def plus(self, other: Command) -> Command:
        """Two devices' commands together (keyboard and SpaceMouse), clipped into range; the grip is the larger."""
        clip = lambda v: min(max(v, -1.0), 1.0)  # noqa: E731
        return Command(
            clip(self.x + other.x), clip(self.y + other.y), clip(self.z + other.z), clip(self.yaw + other.yaw),
            max(self.grip, other.grip),
        )  # fmt: skip

    def as_list(self) -> list[float]:
        return [self.x, self.y, self.z, self.yaw, self.grip]


class CommandMapper:
    """Turns commands into `env`'s actions; `reset` after every env reset (the Jaco's target yaw restarts)."""

    def __init__(self, env: ManipulationEnv):
        self.env = env
        self.period = env.workspace.timestep * env.workspace.substeps  # seconds a control step lasts
        self.twist_actions = env.workspace.twist_actions  # the Sawyer: an action is the TCP's twist and a grip
        self.yaw = 0.0

    def reset(self) -> None:
        _, tcp_mat = self.env.workspace.tcp_pose(self.env.model, self.env.data)
        self.yaw = float(np.arctan2(tcp_mat[1, 0], tcp_mat[0, 0]))

    def __call__(self, command: Command) -> np.ndarray:
        env = self.env
        if self.twist_actions:
            motion = [command.x, command.y, command.z, 0.0, 0.0, command.yaw]
            return np.array([*motion, *env.workspace.finger_action(env.model, env.data, command.grip)], np.float32)
        self.yaw += command.yaw * JACO_YAW_SPEED * self.period
        _, tcp_mat = env.workspace.tcp_pose(env.model, env.data)
        hold = ORIENTATION_GAIN * rotation_error(down_rotation(self.yaw), tcp_mat)
        linear = JACO_LINEAR_SPEED * np.array([command.x, command.y, command.z])
        twist = np.concatenate([linear, np.clip(hold, -1.5, 1.5)])
        return env.workspace.cartesian_action(env.model, env.data, twist, command.grip)  # float32, in [-1, 1]
