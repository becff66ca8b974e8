"""The Sawyer workspace: published kinematics, Cartesian velocity control, the gripper, sensors and cameras."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from trail.tasks import make
from trail.tasks.definitions import yaw_quat
from trail.tasks.sawyer import ANGULAR_SPEED, LINEAR_SPEED, SawyerWorkspace

TABLE_1B = {
    "pixels_front_left": (64, 64, 3),
    "pixels_front_right": (64, 64, 3),
    "arm_joint_pos": (7,),
    "arm_joint_vel": (7,),
    "wrist_force": (3,),
    "wrist_torque": (3,),
    "hand_grasp": (1,),
    "hand_joint_pos": (1,),
    "tcp_quat": (4,),
    "tcp_pos": (3,),
    "hand_joint_vel": (1,),
}
# Rethink's URDF joint limits (rad) and velocity limits (rad/s), right_j0 .. right_j6.
URDF_LIMITS = [(3.0503, 3.0503), (3.8095, 2.2736), (3.0426, 3.0426), (3.0439, 3.0439), (2.9761, 2.9761),
               (2.9761, 2.9761), (4.7124, 4.7124)]  # fmt: skip
URDF_SPEEDS = [1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545]


def _env(**variant):
    env = make("sawyer/lift", seed=0, **variant)
    obs, _ = env.reset(seed=0, options={"prop_poses": {"red_block": [0.12, 0.12, 0.02, *yaw_quat(0.0)]}})
    return env, env.unwrapped, obs


def _act(*, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0), grip=-1.0) -> np.ndarray:
    return np.array([*linear, *angular, grip], np.float32)


def _pad_gap(base) -> float:
    """Distance between the inner faces of the two finger pads."""
    left = base.data.geom_xpos[base.model.geom("sawyer/left_pad").id]
    right = base.data.geom_xpos[base.model.geom("sawyer/right_pad").id]
    return float(np.linalg.norm(left - right) - 2 * base.model.geom("sawyer/left_pad").size[0])


def test_observation_space_is_table_1b_and_actions_are_7d():
    env, _, obs = _env()
    assert {k: v.shape for k, v in env.observation_space.items()} == TABLE_1B
    assert env.action_space.shape == (7,)
    assert obs["pixels_front_left"].dtype == np.uint8 and obs["tcp_pos"].dtype == np.float32
    np.testing.assert_allclose(obs["tcp_pos"], [0.0, 0.0, 0.2], atol=0.02)  # home: 20 cm above the centre
    # Fingers down: the TCP frame's z axis points at the table.
    _, x, y, _ = obs["tcp_quat"].astype(float)
    assert 1.0 - 2.0 * (x * x + y * y) < -0.99  # R[2, 2] of the quaternion


def test_zero_configuration_matches_the_published_chain():
    """Link 6 and the flange at all-zero joints, in the arm base frame (Rethink's URDF, 5 mm)."""
    _, base, _ = _env()
    model, data = base.model, base.data
    data.qpos[:7] = 0.0
    mujoco.mj_kinematics(model, data)
    origin, frame = data.xpos[model.body("sawyer/base").id], data.xmat[model.body("sawyer/base").id].reshape(3, 3)
    local = {name: frame.T @ (data.xpos[model.body(f"sawyer/{name}").id] - origin) for name in ("l1", "l6", "gripper")}
    np.testing.assert_allclose(local["l1"], [0.081, 0.05, 0.317], atol=0.005)
    np.testing.assert_allclose(local["l6"], [0.99, 0.16, 0.317], atol=0.005)
    np.testing.assert_allclose(local["gripper"], [1.0145, 0.16, 0.317], atol=0.005)


def test_joint_and_velocity_limits_are_rethinks():
    _, base, _ = _env()
    model = base.model
    ranges = model.jnt_range[[model.joint(j).id for j in SawyerWorkspace.arm_joints]]
    np.testing.assert_allclose(-ranges[:, 0], [low for low, _ in URDF_LIMITS])
    np.testing.assert_allclose(ranges[:, 1], [high for _, high in URDF_LIMITS])
    arm = [model.actuator(f"sawyer/j{i}").id for i in range(7)]
    np.testing.assert_allclose(model.actuator_ctrlrange[arm, 1], URDF_SPEEDS)
    np.testing.assert_allclose(model.actuator_actrange[arm], ranges)  # servo targets never leave the joint range
    assert model.opt.timestep == 0.01 and SawyerWorkspace.substeps == 10  # 10 Hz


def test_zero_action_holds_the_tool_still():
    env, _, obs = _env()
    start = obs["tcp_pos"].copy()
    for _ in range(30):
        obs, *_ = env.step(_act())
    np.testing.assert_allclose(obs["tcp_pos"], start, atol=1e-3)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_linear_action_moves_the_tool_along_that_axis_at_the_speed_limit(axis):
    env, _, obs = _env()
    start, quat = obs["tcp_pos"].copy(), obs["tcp_quat"].copy()
    direction = np.eye(3)[axis] * (-1.0 if axis == 2 else 1.0)  # down for z: up is near the top of the reach
    steps = 5
    for _ in range(steps):
        obs, *_ = env.step(_act(linear=0.5 * direction))
    moved = obs["tcp_pos"] - start
    expected = 0.5 * LINEAR_SPEED * steps * 0.1
    assert moved @ direction == pytest.approx(expected, rel=0.1)
    assert np.linalg.norm(moved - (moved @ direction) * direction) < 0.004  # straight
    assert abs(abs(float(obs["tcp_quat"] @ quat)) - 1.0) < 1e-3  # without turning


def test_angular_action_turns_the_tool_about_world_z_in_place():
    env, base, obs = _env()
    start = obs["tcp_pos"].copy()
    _, before = base.workspace.tcp_pose(base.model, base.data)
    for _ in range(5):
        obs, *_ = env.step(_act(angular=(0.0, 0.0, 0.4)))
    _, after = base.workspace.tcp_pose(base.model, base.data)
    turned = np.arctan2(after[1, 0], after[0, 0]) - np.arctan2(before[1, 0], before[0, 0])
    assert turned == pytest.approx(0.4 * ANGULAR_SPEED * 0.5, rel=0.1)
    np.testing.assert_allclose(obs["tcp_pos"], start, atol=0.004)


def test_joint_limits_hold_under_a_saturating_action():
    """Full-speed commands past the reach and past the wrist's range: joints stop at their limits (MuJoCo's are
    soft, and contacts with the table can press a joint a little further) and the rest keep moving."""
    env, base, _ = _env()
    ids = [base.model.joint(j).id for j in SawyerWorkspace.arm_joints]
    low, high = base.model.jnt_range[ids].T
    reached = np.zeros(7, bool)
    for action in (_act(angular=(0, 0, 1)), _act(linear=(0, 0, 1)), _act(linear=(0, -1, 0), angular=(1, 0, 0))):
        for _ in range(60):
            obs, *_ = env.step(action)
            q = obs["arm_joint_pos"]
            assert np.all(q >= low - 0.02) and np.all(q <= high + 0.02)
            reached |= (q < low + 0.03) | (q > high - 0.03)
    assert reached[6]  # the wrist did run into its limit


def test_gripper_opens_85mm_and_squeezes_a_cube():
    env, base, obs = _env()
    assert _pad_gap(base) == pytest.approx(0.085, abs=1e-3)  # open at home
    for _ in range(15):
        obs, *_ = env.step(_act(grip=1.0))
    assert _pad_gap(base) < 0.002 and obs["hand_joint_pos"][0] == pytest.approx(0.0425, abs=1e-3)
    assert obs["hand_grasp"][0] == 0.0  # closed on nothing
    # Put a 4 cm cube between the open jaws and close on it.
    obs, _ = env.reset(seed=0, options={"prop_poses": {"red_block": [0.12, 0.12, 0.02, *yaw_quat(0.0)]}})
    cube = base.model.jnt_qposadr[base.model.joint("red_block_joint").id]
    for _ in range(20):  # lower the open jaws around where the cube's centre will be
        height = obs["tcp_pos"][2]
        obs, *_ = env.step(_act(linear=(0, 0, np.clip((0.02 - height) / 0.025, -1, 1))))
    tcp, _ = base.workspace.tcp_pose(base.model, base.data)
    assert tcp[2] == pytest.approx(0.02, abs=0.002)
    base.data.qpos[cube : cube + 7] = [tcp[0], tcp[1], 0.02, *yaw_quat(0.0)]
    for _ in range(15):
        obs, *_ = env.step(_act(grip=1.0))
    assert _pad_gap(base) == pytest.approx(0.04, abs=0.003)  # stalled on the cube
    assert obs["hand_grasp"][0] > 1.0  # newtons on the pad
    for _ in range(8):
        obs, *_ = env.step(_act(linear=(0, 0, 1), grip=1.0))
    assert base.data.qpos[cube + 2] > 0.1  # lifted with the hand


def test_pads_squeeze_a_26g_cube_at_20n_sinking_under_1mm_and_holding_still():
    env, base, obs = _env()
    model, data = base.model, base.data
    cube = model.jnt_qposadr[model.joint("red_block_joint").id]
    assert model.body_subtreemass[model.body("red_block").id] == pytest.approx(0.0256)
    for _ in range(20):
        obs, *_ = env.step(_act(linear=(0, 0, np.clip((0.02 - obs["tcp_pos"][2]) / 0.025, -1, 1))))
    tcp, _ = base.workspace.tcp_pose(model, data)
    data.qpos[cube : cube + 7] = [tcp[0], tcp[1], 0.02, *yaw_quat(0.0)]
    pads = {model.geom("sawyer/left_pad").id, model.geom("sawyer/right_pad").id}
    block = model.body("red_block").id
    sinks, openings = [], []
    for step in range(25):
        obs, *_ = env.step(_act(grip=1.0))
        contacts = [c for c in data.contact[: data.ncon] if {c.geom1, c.geom2} & pads]
        on_cube = [c for c in contacts if block in (model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2])]
        if step >= 10:  # squeezing by now
            assert obs["hand_grasp"][0] == pytest.approx(20.0, rel=0.02)
            assert on_cube and all(c.solimp[:3].tolist() == [0.99, 0.995, 0.001] for c in contacts)  # the pad's
            sinks.append(max(-c.dist for c in on_cube))
            openings.append(obs["hand_joint_pos"][0])
    assert 0.0 < max(sinks) <= 0.001
    assert np.ptp(openings) < 1e-4  # still: no oscillation of the jaws


def test_wrist_force_reads_the_gripper_weight():
    _, _, obs = _env()
    assert np.linalg.norm(obs["wrist_force"]) == pytest.approx(0.925 * 9.81, rel=0.05)


@pytest.mark.parametrize("camera", SawyerWorkspace.cameras)
def test_both_cameras_see_the_whole_working_area(camera):
    _, base, _ = _env()
    model, data = base.model, base.data
    index = model.camera(f"{camera}").id
    position, frame = data.cam_xpos[index], data.cam_xmat[index].reshape(3, 3)
    focal = 32.0 / np.tan(np.deg2rad(model.cam_fovy[index]) / 2)  # pixels, 64-pixel image
    for x in (-0.175, 0.175):
        for y in (-0.175, 0.175):
            local = frame.T @ (np.array([x, y, 0.0]) - position)
            assert local[2] < 0  # in front of the camera (it looks down -z)
            u, v = focal * local[:2] / -local[2]
            assert abs(u) < 30 and abs(v) < 30, (camera, x, y, u, v)


def test_appearance_recolours_the_sawyer():
    frames = {}
    for appearance in ("expert", "agent"):
        _, _, obs = _env(appearance=appearance)
        frames[appearance] = obs["pixels_front_left"].astype(int)
    assert np.abs(frames["expert"] - frames["agent"]).mean() > 2.0
