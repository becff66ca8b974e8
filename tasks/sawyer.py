"""The Sawyer workspace: a Rethink Sawyer arm with a 2F-85-style gripper in a robot cage, two front cameras.

No pip package ships a Sawyer model without heavy unrelated dependencies, so the arm is built here from
MuJoCo primitives along the published kinematic chain (`_CHAIN`), with the URDF's masses and inertias. The
agent commands a Cartesian velocity of the tool centre point plus a gripper position (Table 1(b), 7-D);
`CartesianVelocity` turns it into joint velocities by damped least squares on `mj_jacSite` at 50 Hz (every
second 10 ms substep), and integrated-velocity servos (`intvelocity`, clamped to the joint range) track them.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np
from dm_control import mjcf

from trail.tasks.workspace import Workspace, look_at, scene_root

# Kinematic chain, masses and inertias of the Rethink Sawyer, from the public URDF
# (RethinkRobotics/sawyer_robot, sawyer_description/urdf/sawyer_base.urdf.xacro): for each joint its origin in
# the parent link (xyz in m, URDF roll-pitch-yaw in rad), axis z, position limits (rad), velocity limit (rad/s),
# effort limit (N m), then the child link's mass (kg), centre of mass and inertia (ixx iyy izz ixy ixz iyz).
_HALF_PI = np.pi / 2
_CHAIN = (
    ("j0", (0.0, 0.0, 0.08), (0.0, 0.0, 0.0), (-3.0503, 3.0503), 1.74, 80.0,
     5.3213, (0.024366, 0.010969, 0.14363), (0.053314, 0.057902, 0.023659, 0.0047093, 0.011734, 0.0080179)),
    ("j1", (0.081, 0.05, 0.237), (-_HALF_PI, _HALF_PI, 0.0), (-3.8095, 2.2736), 1.328, 80.0,
     4.505, (-0.0030849, -0.026811, 0.092521), (0.022398, 0.014613, 0.017295, -0.00023986, -0.00029362, -0.0060875)),
    ("j2", (0.0, -0.14, 0.1425), (_HALF_PI, 0.0, 0.0), (-3.0426, 3.0426), 1.957, 40.0,
     1.745, (-0.00016044, -0.014967, 0.13582), (0.025506, 0.0253, 0.0034179, 4.4101e-6, 1.4955e-5, -0.0033204)),
    ("j3", (0.0, -0.042, 0.26), (-_HALF_PI, 0.0, 0.0), (-3.0439, 3.0439), 1.957, 40.0,
     2.5097, (-0.0048135, -0.0281, -0.084154), (0.01016, 0.0065685, 0.0069078, -9.7452e-6, 0.00026624, 0.0030316)),
    ("j4", (0.0, -0.125, -0.1265), (_HALF_PI, 0.0, 0.0), (-2.9761, 2.9761), 3.485, 9.0,
     1.1136, (-0.0018844, 0.0069001, 0.1341), (0.013557, 0.013555, 0.0013658, 1.8109e-5, 0.00013523, 0.0010561)),
    ("j5", (0.0, 0.031, 0.275), (-_HALF_PI, 0.0, 0.0), (-2.9761, 2.9761), 3.485, 9.0,
     1.5625, (0.0061133, -0.023697, 0.076416), (0.0047328, 0.0029676, 0.0031762, 0.00011526, 4.6269e-5, -0.0011557)),
    ("j6", (0.0, -0.11, 0.1053), (-_HALF_PI, -0.17453, np.pi), (-4.7124, 4.7124), 4.545, 9.0,
     0.3292, (-8.0726e-6, 0.0085838, -0.0049566),
     (0.00031105, 0.00021549, 0.00035976, 1.4771e-6, -3.7074e-7, -8.4533e-6)),
)  # fmt: skip
_BASE_INERTIAL = (  # right_arm_base_link
    2.0687,
    (-0.0006241, -2.8025e-5, 0.065404),
    (0.0067599, 0.0067877, 0.0074031, -4.2024e-5, -6.19e-7, 1.5888e-5),
)
_HAND_ORIGIN = ((0.0, 0.0, 0.0245), (0.0, 0.0, _HALF_PI))  # fixed joint right_hand: the tool flange on link 6
# Not in the URDF (its Gazebo damping is for a different actuator model): reflected motor inertia and the joint
# servo. Each joint is a PD servo with velocity feed-forward on its command: an integrated-velocity actuator
# (stiffness on the integrated target) plus a velocity actuator (damping towards the commanded velocity), so a
# joint tracks its command without the lag that damping towards zero velocity would add.
_ARMATURE = (0.5, 0.5, 0.3, 0.3, 0.1, 0.1, 0.05)
_SERVO_KP = (800.0, 800.0, 400.0, 400.0, 80.0, 80.0, 30.0)
_SERVO_KV = (40.0, 40.0, 20.0, 20.0, 5.0, 5.0, 2.5)  # about critical damping with the armature
_FRICTION_LOSS = 0.1  # N m of dry friction per joint
# Primitive shapes of each link (radius of its motor housing and of the capsule to the next joint): a visual and
# collision stand-in for the meshes, sized from Rethink's published drawings to within a centimetre or so.
_LINK_RADIUS = (0.07, 0.065, 0.055, 0.055, 0.045, 0.045, 0.04)
_HOUSING_HALF = (0.06, 0.06, 0.05, 0.05, 0.045, 0.04, 0.02)

# Robotiq 2F-85 (product specification, robotiq.com/products/2f85-140-adaptive-robot-gripper): 85 mm stroke,
# 20-235 N grip force, 20-150 mm/s closing speed, 0.925 kg. Parallel jaws on slides stand in for its linkage.
_STROKE = 0.085
_GRIPPER_MASS, _FINGER_MASS = 0.8, 0.06  # 0.925 kg in all
# The jaw servo saturates at the grip force, so the jaws travel at constant speed (force / damping) until within
# a few millimetres of the commanded opening, and squeeze whatever stops them with that force.
_GRIP_FORCE = 20.0  # N, the spec's lowest force setting: enough to hold the light props with these pads
_GRIP_KP = 5000.0  # N/m on the summed finger travel: saturated beyond 4 mm from the target
_FINGER_DAMPING = 265.0  # N s/m per finger: jaws close at 2 x 20 / 265 = 150 mm/s, the spec's top speed
# kg per finger: the lead-screw drive's reflected motor inertia. MuJoCo scales contact stiffness by the effective
# mass, so a bare 60 g finger under that damping would sink slowly into what it squeezes.
_FINGER_ARMATURE = 1.0
_FINGER_BASE_Z = 0.094  # gripper frame: coupling + housing length, where the fingers start
_FINGERTIP_Z = 0.163  # coupling to fingertip
_PAD_HALF = (0.004, 0.011, 0.019)  # finger pad: thickness, width, length
_PAD_FRICTION = (1.5, 0.02, 0.002)  # silicone pads: sliding, torsional, rolling
# Stiff pad contacts: a 26 g cube squeezed with 20 N by default contact softness at 10 ms steps sinks ~7 mm into
# each pad; with these, under 1 mm. The higher priority makes a pad's solimp, solref, friction and condim those of
# every contact it takes part in, whatever the other geom sets (MuJoCo 4.1 removed geom solmix, the old way).
_PAD_CONTACT = {"solimp": (0.99, 0.995, 0.001), "priority": 1}
_TCP_Z = _FINGERTIP_Z - 0.018  # tool centre point: between the pads, 1.8 cm above the fingertips

# Cartesian velocity limits an action of magnitude 1 maps to (chosen for 10 Hz teleoperation-like control).
LINEAR_SPEED = 0.25  # m/s
ANGULAR_SPEED = 1.5  # rad/s
_LIMIT_MARGIN = 0.02  # rad: joints this close to a limit stop moving towards it; the others take over
_WINDUP = 0.1  # rad: a servo target never leads its joint by more (a blocked arm does not wind up and snap)
_DLS_DAMPING = 0.05
_CONTROL_PERIOD = 2  # substeps per controller update: joint velocities re-solved at 50 Hz

_ROBOT_CONTACT = {"contype": 2, "conaffinity": 1}  # robot geoms hit the world (contype 1), never each other
_APPEARANCE_RGBA = {"expert": (0.08, 0.08, 0.09, 1.0), "agent": (0.88, 0.88, 0.86, 1.0)}
_ROBOT_RGBA = {"red": (0.72, 0.08, 0.07, 1.0), "grey": (0.3, 0.31, 0.33, 1.0), "black": (0.1, 0.1, 0.11, 1.0)}
_ARM = "sawyer/"  # MJCF namescope once attached
_BASE_POS, _BASE_YAW = (0.0, 0.52, 0.0), -_HALF_PI  # behind the working area, arm reaching towards -y


def rpy_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a URDF roll-pitch-yaw: rotations about the fixed x, then y, then z axes."""
    quat = np.empty(4)
    mujoco.mju_euler2Quat(quat, np.array([roll, pitch, yaw]), "XYZ")
    return quat


def _span(indices: np.ndarray) -> slice | np.ndarray:
    """A slice for consecutive indices (basic indexing is several times cheaper per update), else the indices."""
    first, count = int(indices[0]), len(indices)
    return slice(first, first + count) if np.array_equal(indices, np.arange(first, first + count)) else indices


class CartesianVelocity:
    """Twist action -> joint velocities (damped least squares, joint-limit aware); gripper action -> jaw position."""

    period = _CONTROL_PERIOD

    def __init__(self, model: mujoco.MjModel, workspace: SawyerWorkspace):
        ids = [model.joint(j).id for j in workspace.arm_joints]
        self.model, self.site = model, model.site(workspace.tcp_site).id
        self.dt = model.opt.timestep * self.period
        self.qpos, self.dof = _span(model.jnt_qposadr[ids]), _span(model.jnt_dofadr[ids])
        self.low, self.high = model.jnt_range[ids].T + np.array([[_LIMIT_MARGIN], [-_LIMIT_MARGIN]])
        arm = np.array([model.actuator(f"{_ARM}{name}").id for name, *_ in _CHAIN])
        self.arm, self.targets = _span(arm), _span(model.actuator_actadr[arm])
        self.arm_damping = _span(np.array([model.actuator(f"{_ARM}{name}_damping").id for name, *_ in _CHAIN]))
        self.inverse_qdot_max = 1.0 / model.actuator_ctrlrange[arm, 1]
        self.grip = model.actuator(f"{_ARM}grip").id
        self.grip_low, self.grip_high = model.actuator_ctrlrange[self.grip]
        self.twist_scale = np.array([LINEAR_SPEED] * 3 + [ANGULAR_SPEED] * 3)
        self.jac = np.zeros((6, model.nv))  # rows 0-2 translational, 3-5 rotational
        self.jacp, self.jacr = self.jac[:3], self.jac[3:]
        self.damping = _DLS_DAMPING**2 * np.eye(6)
        self.solution = np.zeros(6)

    def _least_squares(self, jac: np.ndarray, twist: np.ndarray) -> np.ndarray:
        normal = jac @ jac.T + self.damping  # symmetric positive definite: Cholesky in MuJoCo's C
        mujoco.mju_cholFactor(normal, 0.0)
        mujoco.mju_cholSolve(self.solution, normal, twist)
        return jac.T @ self.solution

    def joint_velocities(self, data: mujoco.MjData, twist: np.ndarray) -> np.ndarray:
        mujoco.mj_jacSite(self.model, data, self.jacp, self.jacr, self.site)
        jac = self.jac[:, self.dof]
        qdot = self._least_squares(jac, twist)
        q = data.qpos[self.qpos] + qdot * self.dt  # where this update would take the joints
        below, above = q < self.low, q > self.high
        if below.any() or above.any():  # freeze the joints heading out of range and solve again with the rest
            blocked = (below & (qdot < 0)) | (above & (qdot > 0))
            qdot = self._least_squares(jac * ~blocked, twist)
        peak = (np.abs(qdot) * self.inverse_qdot_max).max()
        return qdot / peak if peak > 1.0 else qdot  # saturate, keeping the direction

    def __call__(self, data: mujoco.MjData, action: np.ndarray) -> None:
        data.ctrl[self.arm] = data.ctrl[self.arm_damping] = self.joint_velocities(data, action[:6] * self.twist_scale)
        q, targets = data.qpos[self.qpos], data.act[self.targets]  # basic slices: views into MjData
        np.maximum(np.minimum(targets, q + _WINDUP, out=targets), q - _WINDUP, out=targets)
        data.ctrl[self.grip] = self.grip_low + 0.5 * (action[6] + 1.0) * (self.grip_high - self.grip_low)


class SawyerWorkspace(Workspace):
    """Sawyer arm behind a 35 x 35 cm working area in a cage; 6-DOF Cartesian velocity + gripper at 10 Hz."""

    name = "sawyer"
    cameras = ("front_left", "front_right")
    timestep = 0.01
    substeps = 10
    workspace_half = 0.15  # task props start 2.5 cm inside the 35 x 35 cm working area
    distractor_half = 0.16
    arm_joints = tuple(f"{_ARM}{name}" for name, *_ in _CHAIN)
    finger_joints = (f"{_ARM}left_finger", f"{_ARM}right_finger")
    tcp_site = f"{_ARM}tcp"
    robot_prefix = _ARM
    # TCP 20 cm above the working-area centre, fingers down, closing along x (`Workspace.solve_ik` from
    # Rethink's neutral pose, 0 -1.18 0 2.18 0 0.57 3.3161).
    home_arm_qpos = (-0.3005, -1.35, -0.0172, 1.9579, 0.0046, 0.963, 2.9962)
    home_finger_qpos = (0.0, 0.0)
    home_noise = 0.02
    tcp_key = "tcp_pos"
    preshape = 0.25  # jaws 64 mm apart: clear of a 5 cm block
    finger_still_speed = 0.005  # m/s
    twist_actions = True
    # Table 1(b), in its order.
    sensors: ClassVar[dict[str, tuple[tuple[str, str], ...]]] = {
        "arm_joint_pos": tuple(("jointpos", j) for j in arm_joints),
        "arm_joint_vel": tuple(("jointvel", j) for j in arm_joints),
        "wrist_force": (("force", f"{_ARM}wrist"),),
        "wrist_torque": (("torque", f"{_ARM}wrist"),),
        "hand_grasp": (("touch", f"{_ARM}left_pad"),),
        "hand_joint_pos": (("jointpos", f"{_ARM}left_finger"),),
        "tcp_quat": (("framequat", f"{_ARM}tcp"),),
        "tcp_pos": (("framepos", f"{_ARM}tcp"),),
        "hand_joint_vel": (("jointvel", f"{_ARM}left_finger"),),
    }

    @property
    def action_dim(self) -> int:
        return 7

    @property
    def motion_dims(self) -> int:
        return 6

    def controller(self, model: mujoco.MjModel) -> CartesianVelocity:
        return CartesianVelocity(model, self)

    def reset_robot(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        super().reset_robot(model, data, rng)
        arm_q, _, _, _ = self.dof_indices(model)
        actuators = [model.actuator(f"{_ARM}{name}").id for name, *_ in _CHAIN]
        data.act[model.actuator_actadr[actuators]] = data.qpos[arm_q]  # servo targets start where the arm is

    def cartesian_action(
        self, model: mujoco.MjModel, data: mujoco.MjData, twist: np.ndarray, closure: float
    ) -> np.ndarray:
        motion = np.asarray(twist) / np.array([LINEAR_SPEED] * 3 + [ANGULAR_SPEED] * 3)
        motion /= max(1.0, float(np.abs(motion).max()))
        return np.concatenate([motion, self.finger_action(model, data, closure)]).astype(np.float32)

    def finger_action(self, model: mujoco.MjModel, data: mujoco.MjData, closure: float) -> np.ndarray:
        return np.array([2.0 * min(max(closure, 0.0), 1.0) - 1.0])  # a jaw position: -1 open, 1 closed

    # ---- model ---------------------------------------------------------------------------------------------
    def build(self, appearance: str | None) -> mjcf.RootElement:
        robot = mjcf.RootElement(model="sawyer")
        robot.compiler.angle = "radian"
        materials = {
            name: robot.asset.add("material", name=name, rgba=_APPEARANCE_RGBA.get(appearance, rgba), specular=0.3)
            for name, rgba in _ROBOT_RGBA.items()
        }
        parent = robot.worldbody.add("body", name="base", gravcomp=1)
        mass, com, inertia = _BASE_INERTIAL
        parent.add("inertial", mass=mass, pos=com, fullinertia=inertia)
        parent.add(
            "geom",
            name="pedestal",
            type="cylinder",
            size=(0.09, 0.04),
            pos=(0, 0, 0.04),
            material=materials["grey"],
            **_ROBOT_CONTACT,
        )
        dampers = []
        for i, (name, xyz, rpy, limits, speed, effort, mass, com, inertia) in enumerate(_CHAIN):
            body = parent.add("body", name=f"l{i}", pos=xyz, quat=rpy_quat(*rpy), gravcomp=1)
            body.add("inertial", mass=mass, pos=com, fullinertia=inertia)
            joint = body.add(
                "joint", name=name, axis=(0, 0, 1), range=limits, armature=_ARMATURE[i], frictionloss=_FRICTION_LOSS
            )
            robot.actuator.add(
                "intvelocity",
                name=name,
                joint=joint,
                kp=_SERVO_KP[i],
                ctrlrange=(-speed, speed),
                actrange=limits,
                forcerange=(-effort, effort),
            )
            dampers.append(dict(name=f"{name}_damping", joint=joint, kv=_SERVO_KV[i], ctrlrange=(-speed, speed)))
            following = _CHAIN[i + 1][1] if i + 1 < len(_CHAIN) else _HAND_ORIGIN[0]
            radius, housing = _LINK_RADIUS[i], _HOUSING_HALF[i]
            body.add(
                "geom",
                name=f"l{i}_housing",
                type="cylinder",
                size=(radius, housing),
                material=materials["grey" if i % 2 else "red"],
                **_ROBOT_CONTACT,
            )
            body.add(
                "geom",
                name=f"l{i}_link",
                type="capsule",
                fromto=(0, 0, 0, *following),
                size=(0.8 * radius,),
                material=materials["red"],
                **_ROBOT_CONTACT,
            )
            parent = body
        for damper in dampers:  # after all the servos: each block of controls is contiguous
            robot.actuator.add("velocity", **damper)
        self._add_gripper(robot, parent, materials["black"], materials["grey"])
        if appearance is not None:
            for material in robot.find_all("material"):
                material.specular = 0.3 if appearance == "agent" else 0.1
        root = self._cage()
        site = root.worldbody.add("site", name="robot_mount", pos=_BASE_POS, quat=rpy_quat(0.0, 0.0, _BASE_YAW))
        site.attach(robot)
        self.add_sensors(root)
        return root

    def _add_gripper(self, robot: mjcf.RootElement, flange: mjcf.Element, black, grey) -> None:
        gripper = flange.add("body", name="gripper", pos=_HAND_ORIGIN[0], quat=rpy_quat(*_HAND_ORIGIN[1]), gravcomp=1)
        gripper.add("inertial", mass=_GRIPPER_MASS, pos=(0, 0, 0.05), diaginertia=(1.2e-3, 1.2e-3, 6e-4))
        gripper.add("site", name="wrist", size=(0.01,), rgba=(0, 0, 0, 0))
        gripper.add(
            "geom",
            name="coupling",
            type="cylinder",
            size=(0.0375, 0.007),
            pos=(0, 0, 0.007),
            material=grey,
            **_ROBOT_CONTACT,
        )
        gripper.add(
            "geom",
            name="housing",
            type="box",
            size=(0.043, 0.03, 0.04),
            pos=(0, 0, 0.054),
            material=black,
            **_ROBOT_CONTACT,
        )
        gripper.add("site", name="tcp", pos=(0, 0, _TCP_Z), size=(0.005,), rgba=(0, 0, 0, 0))
        pad_x = _STROKE / 2 + _PAD_HALF[0]  # pad centre when open: inner faces 85 mm apart
        pad_z = _FINGERTIP_Z - _FINGER_BASE_Z - _PAD_HALF[2]
        for side, sign in (("left", 1.0), ("right", -1.0)):
            finger = gripper.add("body", name=f"{side}_finger", pos=(0, 0, _FINGER_BASE_Z), gravcomp=1)
            finger.add("inertial", mass=_FINGER_MASS, pos=(sign * pad_x, 0, pad_z), diaginertia=(2e-5, 2e-5, 1e-5))
            finger.add(
                "joint",
                name=f"{side}_finger",
                type="slide",
                axis=(-sign, 0, 0),
                range=(0, _STROKE / 2),
                damping=_FINGER_DAMPING,
                armature=_FINGER_ARMATURE,
            )
            finger.add(
                "geom",
                name=f"{side}_link",
                type="box",
                size=(0.006, _PAD_HALF[1], 0.03),
                pos=(sign * (pad_x + _PAD_HALF[0] + 0.006), 0, 0.03),
                material=black,
                **_ROBOT_CONTACT,
            )
            finger.add(
                "geom",
                name=f"{side}_pad",
                type="box",
                size=_PAD_HALF,
                pos=(sign * pad_x, 0, pad_z),
                material=grey,
                friction=_PAD_FRICTION,
                condim=4,
                **_PAD_CONTACT,
                **_ROBOT_CONTACT,
            )
            finger.add(
                "site",
                name=f"{side}_pad",
                type="box",
                pos=(sign * pad_x, 0, pad_z),
                size=np.add(_PAD_HALF, 0.002),
                rgba=(0, 0, 0, 0),
            )
        tendon = robot.tendon.add("fixed", name="grip")
        for side in ("left", "right"):
            tendon.add("joint", joint=f"{side}_finger", coef=1.0)
        robot.equality.add(
            "joint",
            joint1="right_finger",
            joint2="left_finger",
            polycoef=(0, 1, 0, 0, 0),
            solimp=_PAD_CONTACT["solimp"],
        )  # as stiff as the pads, or they would fight it
        robot.actuator.add(
            "position",
            name="grip",
            tendon=tendon,
            kp=_GRIP_KP,
            ctrlrange=(0, _STROKE),
            forcerange=(-_GRIP_FORCE, _GRIP_FORCE),
        )

    def _cage(self) -> mjcf.RootElement:
        root = scene_root("sawyer_workspace", self.timestep, ambient=0.4, diffuse=0.4)
        root.compiler.angle = "radian"
        root.option.integrator = "implicitfast"  # the joint damping and stiff servos stay stable at 10 ms
        table = root.asset.add("material", name="table", rgba=(0.62, 0.62, 0.6, 1), reflectance=0)
        mat = root.asset.add("material", name="mat", rgba=(0.8, 0.78, 0.72, 1), reflectance=0)
        frame = root.asset.add("material", name="frame", rgba=(0.7, 0.72, 0.75, 1), specular=0.4)
        panel = root.asset.add("material", name="panel", rgba=(0.55, 0.6, 0.66, 1), reflectance=0)
        root.worldbody.add("geom", name="table", type="plane", size=(0.8, 0.8, 0.05), pos=(0, 0.2, 0), material=table)
        # The 35 x 35 cm working area, marked on the table (visual only: props rest on the table plane).
        root.worldbody.add(
            "geom",
            name="working_area",
            type="box",
            size=(0.175, 0.175, 0.0005),
            pos=(0, 0, 0.0005),
            material=mat,
            contype=0,
            conaffinity=0,
        )
        for i, (x, y) in enumerate(((-0.42, -0.3), (0.42, -0.3), (-0.42, 0.66), (0.42, 0.66))):
            root.worldbody.add(
                "geom", name=f"post_{i}", type="box", size=(0.02, 0.02, 0.45), pos=(x, y, 0.45), material=frame
            )
        for i, y in enumerate((-0.3, 0.66)):
            root.worldbody.add(
                "geom",
                name=f"top_bar_{i}",
                type="box",
                size=(0.44, 0.02, 0.02),
                pos=(0, y, 0.9),
                material=frame,
                contype=0,
                conaffinity=0,
            )
        # Back and side panels close the cage, so the cameras see the cage and not the void behind it.
        for name, size, pos in (
            ("back_panel", (0.42, 0.005, 0.45), (0, 0.67, 0.45)),
            ("left_panel", (0.005, 0.48, 0.45), (-0.43, 0.18, 0.45)),
            ("right_panel", (0.005, 0.48, 0.45), (0.43, 0.18, 0.45)),
        ):
            root.worldbody.add(
                "geom", name=name, type="box", size=size, pos=pos, material=panel, contype=0, conaffinity=0
            )
        root.worldbody.add(
            "light",
            name="top",
            pos=(0, 0, 1.6),
            dir=(0, 0.1, -1),
            castshadow=False,
            diffuse=(0.45, 0.45, 0.45),
            directional=True,
        )
        target = (0.0, 0.02, 0.03)
        for name, x in (("front_left", -0.3), ("front_right", 0.3)):
            position = (x, -0.42, 0.46)
            root.worldbody.add("camera", name=name, pos=position, xyaxes=look_at(position, target), fovy=48)
        return root
