"""Operator commands: parsing, the screen-aligned axes, and the actions they become on each workspace."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trail.tasks import make
from trail.teleop.commands import Command, CommandMapper


def test_parse_clips_into_range_and_refuses_non_finite_values():
    assert Command.parse({"x": 3, "y": -2, "grip": -1, "yaw": 0.5}) == Command(1.0, -1.0, 0.0, 0.5, 0.0)
    assert Command.parse({}) == Command()
    with pytest.raises(ValueError, match="z=nan"):
        Command.parse({"z": math.nan})
    both = Command(x=0.8, grip=1.0).plus(Command(x=0.5, z=-0.2))
    assert both == Command(x=1.0, z=-0.2, grip=1.0)


@pytest.mark.parametrize("task", ["jaco/lift", "sawyer/lift"])
def test_every_camera_looks_along_plus_y_with_plus_x_to_its_right(task):
    """What makes a command's x screen-right and its y into the screen, on both workspaces."""
    env = make(task, observation="features").unwrapped
    env.reset(seed=0)
    rights, forwards = [], []
    for camera in env.workspace.cameras:
        axes = env.data.cam_xmat[env.model.camera(camera).id].reshape(3, 3)
        rights.append(axes[:2, 0] / np.linalg.norm(axes[:2, 0]))
        forwards.append(-axes[:2, 2] / np.linalg.norm(axes[:2, 2]))
    assert np.mean(rights, axis=0) @ [1.0, 0.0] > 0.8 and np.mean(forwards, axis=0) @ [0.0, 1.0] > 0.6


def test_a_sawyer_command_is_its_action():
    env = make("sawyer/lift", observation="features").unwrapped
    env.reset(seed=0)
    mapper = CommandMapper(env)
    mapper.reset()
    action = mapper(Command(x=0.5, y=-1.0, z=0.25, yaw=-0.75, grip=1.0))
    np.testing.assert_array_equal(action, np.array([0.5, -1.0, 0.25, 0.0, 0.0, -0.75, 1.0], np.float32))
    assert mapper(Command())[-1] == -1.0  # grip 0: jaws open


def _drive(env, mapper: CommandMapper, command: Command, steps: int) -> tuple[np.ndarray, float, np.ndarray]:
    start, rotation = env.workspace.tcp_pose(env.model, env.data)
    yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    for _ in range(steps):
        env.step(mapper(command))
    end, rotation = env.workspace.tcp_pose(env.model, env.data)
    return end - start, math.atan2(rotation[1, 0], rotation[0, 0]) - yaw, rotation


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_jaco_command_moves_the_tool_along_its_axis_with_the_fingers_down(axis):
    env = make("jaco/lift", observation="features").unwrapped
    env.reset(seed=3)
    mapper = CommandMapper(env)
    mapper.reset()
    command = Command(*np.eye(3)[axis])
    moved, turned, rotation = _drive(env, mapper, command, 10)  # half a second
    assert moved @ np.eye(3)[axis] > 0.95 * np.linalg.norm(moved) and np.linalg.norm(moved) > 0.05
    assert abs(turned) < 0.05 and rotation[2, 2] < -0.99


def test_a_jaco_yaw_command_turns_the_hand_in_place():
    env = make("jaco/lift", observation="features").unwrapped
    env.reset(seed=3)
    mapper = CommandMapper(env)
    mapper.reset()
    moved, turned, rotation = _drive(env, mapper, Command(yaw=1.0), 10)
    assert 0.2 < turned < 0.6 and np.linalg.norm(moved) < 0.02 and rotation[2, 2] < -0.99


def _operate(task: str, seed: int) -> bool:
    """An operator that sees the block and only sends commands: over it, turn to it, down, close, lift."""
    env = make(task, observation="features").unwrapped
    env.reset(seed=seed)
    mapper = CommandMapper(env)
    mapper.reset()
    speed = 0.25 if env.workspace.twist_actions else 0.15  # m/s at a full command
    phase, closing, lifted = "over", 0, None
    for _ in range(env.episode_length):
        block = env.prop_view("red_block")
        tool, rotation = env.workspace.tcp_pose(env.model, env.data)
        grasp = block.pos + np.array([0.0, 0.0, block.prop.grasp_height])
        yaw = (block.yaw - math.atan2(rotation[1, 0], rotation[0, 0]) + math.pi / 4) % (math.pi / 2) - math.pi / 4
        grip = 0.0
        if phase == "over":
            goal = grasp + np.array([0.0, 0.0, 0.06])
            phase = "down" if np.linalg.norm(goal - tool) < 0.01 else phase
        elif phase == "down":
            goal = grasp
            phase = "close" if np.linalg.norm(goal - tool) < 0.008 else phase
        elif phase == "close":
            goal, grip, closing = grasp, 1.0, closing + 1
            phase = "lift" if closing > 25 else phase
        else:
            lifted = grasp + np.array([0.0, 0.0, 0.15]) if lifted is None else lifted
            goal, grip = lifted, 1.0
        x, y, z = np.clip(6.0 * (goal - tool) / speed, -1.0, 1.0)
        _, _, _, _, info = env.step(mapper(Command(x, y, z, float(np.clip(3.0 * yaw, -1.0, 1.0)), grip)))
    return bool(info["success"])


@pytest.mark.parametrize("task", ["jaco/lift", "sawyer/lift"])
def test_commands_alone_are_enough_to_lift_the_block(task):
    assert _operate(task, seed=1)
