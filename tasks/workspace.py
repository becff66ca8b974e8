"""What a robot workspace gives the task-agnostic env: the scene, its sensors, and how actions map to control.

Tasks only add props and say when they are solved; a workspace (Jaco, Sawyer) owns the robot, the cameras,
the action space, the controller that turns an action into actuator commands, and the Cartesian motion the
scripted experts drive.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import ClassVar, Protocol

import mujoco
import numpy as np
from dm_control import mjcf


def look_at(position: Sequence[float], target: Sequence[float]) -> list[float]:
    """MJCF camera `xyaxes` for a camera at `position` looking at `target` with world z up."""
    forward = np.asarray(target, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return [*right.round(6), *up.round(6)]


def down_rotation(yaw: float) -> np.ndarray:
    """Rotation of a tool frame whose z axis points down and whose x axis points along `yaw`."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (world frame) that rotates `current` onto `target`."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (target @ current.T).ravel())
    error = np.empty(3)
    mujoco.mju_quat2Vel(error, quat, 1.0)
    return error


def scene_root(model: str, timestep: float, ambient: float, diffuse: float) -> mjcf.RootElement:
    """An empty scene with the settings every workspace shares: elliptic friction cones, and offscreen rendering
    without shadows or multisampling (13x slower on a software renderer otherwise), lit by a dim headlight."""
    root = mjcf.RootElement(model=model)
    root.option.timestep = timestep
    root.option.cone = "elliptic"
    root.option.impratio = 10
    root.visual.quality.shadowsize = 0
    root.visual.quality.offsamples = 0
    root.visual.headlight.ambient = (ambient,) * 3
    root.visual.headlight.diffuse = (diffuse,) * 3
    root.visual.headlight.specular = (0.1, 0.1, 0.1)
    root.visual.map.znear = 0.05
    return root


class Controller(Protocol):
    """Writes `data.ctrl` from a normalised action, once every `period` physics substeps of a step."""

    period: int

    def __call__(self, data: mujoco.MjData, action: np.ndarray) -> None: ...


class ActuatorScaling:
    """Action i in [-1, 1] times actuator i's control limit: joint velocity servos, set once per step (Jaco)."""

    def __init__(self, model: mujoco.MjModel, period: int):
        self.scale = model.actuator_ctrlrange[:, 1].copy()
        self.period = period

    def __call__(self, data: mujoco.MjData, action: np.ndarray) -> None:
        data.ctrl[:] = action * self.scale


class Workspace(abc.ABC):
    """A robot in a scene; subclasses fill in the class attributes and `build`."""

    name: ClassVar[str]
    cameras: ClassVar[tuple[str, ...]]
    timestep: ClassVar[float]
    substeps: ClassVar[int]
    workspace_half: ClassVar[float]  # task props start in a square of this half-width around the origin
    distractor_half: ClassVar[float]  # distractors start anywhere in this (larger, on-camera) square
    arm_joints: ClassVar[tuple[str, ...]]
    finger_joints: ClassVar[tuple[str, ...]]
    tcp_site: ClassVar[str]
    robot_prefix: ClassVar[str]
    home_arm_qpos: ClassVar[tuple[float, ...]]
    home_finger_qpos: ClassVar[tuple[float, ...]]
    home_noise: ClassVar[float]
    sensors: ClassVar[dict[str, tuple[tuple[str, str], ...]]]
    tcp_key: ClassVar[str]  # the observation key holding the tool centre point's position
    preshape: ClassVar[float] = 0.6  # expert's hand closure while approaching a prop (0 open, 1 squeeze)
    finger_still_speed: ClassVar[float] = 0.1  # finger joint speed below which a closing hand has stalled
    twist_actions: ClassVar[bool] = False  # actions are joint velocities; True: the TCP's twist and a grip

    @abc.abstractmethod
    def build(self, appearance: str | None) -> mjcf.RootElement:
        """The scene with the robot, cameras and sensors; tasks add their props to its worldbody."""

    def add_sensors(self, root: mjcf.RootElement) -> None:
        for key, specs in self.sensors.items():
            for i, (kind, target) in enumerate(specs):
                element = root.find("joint" if kind.startswith("joint") else "site", target)
                if element is None:
                    raise ValueError(f"workspace {self.name}: sensor target {target!r} not in the model")
                frame = kind.startswith("frame")
                ref = "joint" if kind.startswith("joint") else ("objname" if frame else "site")
                extra = {"objtype": "site"} if frame else {}
                root.sensor.add(kind, name=f"{key}_{i}", **{ref: element}, **extra)

    # ---- control -----------------------------------------------------------------------------------------
    @property
    def action_dim(self) -> int:
        return len(self.arm_joints) + len(self.finger_joints)

    @property
    def motion_dims(self) -> int:
        """The leading action entries that move the arm (the rest drive the hand)."""
        return len(self.arm_joints)

    def controller(self, model: mujoco.MjModel) -> Controller:
        """What turns this workspace's actions into `data.ctrl` for one compiled model."""
        return ActuatorScaling(model, self.substeps)

    def dof_indices(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """qpos and dof addresses of the arm joints and of the finger joints."""
        arm = [model.joint(j).id for j in self.arm_joints]
        fingers = [model.joint(j).id for j in self.finger_joints]
        return (model.jnt_qposadr[arm], model.jnt_dofadr[arm], model.jnt_qposadr[fingers], model.jnt_dofadr[fingers])

    def reset_robot(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        arm_q, _, finger_q, _ = self.dof_indices(model)
        noise = rng.uniform(-self.home_noise, self.home_noise, len(arm_q))
        data.qpos[arm_q] = np.asarray(self.home_arm_qpos) + noise
        data.qpos[finger_q] = self.home_finger_qpos

    def tcp_pose(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        site = model.site(self.tcp_site).id
        return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()

    def joint_velocities(
        self, model: mujoco.MjModel, data: mujoco.MjData, twist: np.ndarray, damping: float = 0.05
    ) -> np.ndarray:
        """Arm joint velocities that move the TCP with `twist` (linear, angular), by damped least squares."""
        _, arm_dof, _, _ = self.dof_indices(model)
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, jacr, model.site(self.tcp_site).id)
        jac = np.vstack([jacp, jacr])[:, arm_dof]
        return jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), twist)

    def cartesian_action(
        self, model: mujoco.MjModel, data: mujoco.MjData, twist: np.ndarray, closure: float
    ) -> np.ndarray:
        """The normalised action that moves the TCP with `twist` and shapes the hand to `closure`.

        `closure` 0 is fully open, 1 squeezes at full speed until the fingers stall on the object; values in
        between servo the fingers to that fraction of their range (a pre-grasp shape).
        """
        qdot = self.joint_velocities(model, data, twist)
        arm = qdot / model.actuator_ctrlrange[: len(qdot), 1]
        arm /= max(1.0, np.abs(arm).max())  # keep the direction when a joint saturates
        return np.concatenate([arm, self.finger_action(model, data, closure)]).astype(np.float32)

    def finger_action(self, model: mujoco.MjModel, data: mujoco.MjData, closure: float) -> np.ndarray:
        _, _, finger_q, _ = self.dof_indices(model)
        if closure >= 1.0:
            return np.ones(len(finger_q))
        ids = [model.joint(j).id for j in self.finger_joints]
        low, high = model.jnt_range[ids].T
        return np.clip(4.0 * (low + closure * (high - low) - data.qpos[finger_q]), -1.0, 1.0)

    def solve_ik(
        self, model: mujoco.MjModel, data: mujoco.MjData, position: np.ndarray, rotation: np.ndarray, iters: int = 500
    ) -> np.ndarray:
        """Arm joint angles that put the TCP at a pose (kinematics only; used to derive the home pose)."""
        arm_q, _, _, _ = self.dof_indices(model)
        for _ in range(iters):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            pos, mat = self.tcp_pose(model, data)
            twist = np.concatenate([position - pos, rotation_error(rotation, mat)])
            norm = np.linalg.norm(twist)
            if norm < 1e-6:
                break
            twist *= min(1.0, 0.1 / norm)  # short steps: a full Newton step from far away can overshoot
            q = data.qpos[arm_q] + self.joint_velocities(model, data, twist, damping=0.01)
            data.qpos[arm_q] = self.wrap_joints(model, q)
        return data.qpos[arm_q].copy()

    def wrap_joints(self, model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
        """Arm angles clipped into joint limits, continuous joints wrapped into [-pi, pi)."""
        ids = [model.joint(j).id for j in self.arm_joints]
        limited = model.jnt_limited[ids].astype(bool)
        low, high = model.jnt_range[ids].T
        return np.where(limited, np.clip(q, low, high), (q + np.pi) % (2 * np.pi) - np.pi)
