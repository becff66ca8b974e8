"""`ManipulationEnv`: a gymnasium env that runs one task in one workspace on raw MuJoCo.

The MJCF scene is built once with `dm_control.mjcf` and compiled to a `mujoco.MjModel`; each step is
`ctrl = a * ctrlrange`, `substeps` physics steps, one render per camera with a reused `mujoco.Renderer`,
and observation slices read straight from `sensordata`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from trail.observations import CAMERA_PREFIX
from trail.tasks import props as props_lib
from trail.tasks.definitions import PropView, TaskDef
from trail.tasks.workspace import Workspace

TASK_STATE = "task_state"  # features mode: position + quaternion of every prop, in `props` order
# features mode: each prop's position relative to the pinch site (the vector a reaching policy needs, which
# an MLP otherwise has to learn as a difference of two absolute inputs)
PROP_OFFSETS = "prop_offsets"
# features mode with an `appearance` variant: 1.0 for the expert's body, 0.0 for the agent's. Pixels show the
# body colour; in features mode this key is that colour, a task-irrelevant feature (the diagnostic's spurious bit).
BODY_APPEARANCE = "body_appearance"
OBSERVATIONS = ("pixels", "features", "features+pixels")  # the last: both, e.g. a camera for D only
APPEARANCES = (None, "expert", "agent")
MAX_DISTRACTORS = len(props_lib.DISTRACTOR_COLOURS)


@functools.lru_cache(maxsize=32)
def _scene_xml(workspace: Workspace, task: TaskDef, distractors: int, appearance: str | None):
    """MJCF XML + assets of a scene, and its props, cached so making many envs compiles but never rebuilds."""
    root = workspace.build(appearance)
    task_props = tuple(task.add_props(root.worldbody))
    extra = tuple(
        props_lib.block(root.worldbody, f"distractor_{i}", 0.02, props_lib.DISTRACTOR_COLOURS[i])
        for i in range(distractors)
    )
    return root.to_xml_string(), root.get_assets(), task_props, extra


class ManipulationEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Sparse-reward manipulation from pixels: reward 1.0 on every step the task is solved."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        task: TaskDef,
        workspace: Workspace,
        *,
        name: str,
        seed: int | None = None,
        distractors: int = 0,
        appearance: str | None = None,
        initial_states: Sequence[dict[str, Sequence[float]]] | None = None,
        episode_length: int = 200,
        image_size: int = 64,
        observation: str = "pixels",
        render_mode: str | None = None,
        render_size: int = 256,
    ):
        self.task, self.workspace, self.name = task, workspace, name
        self.render_mode, self.episode_length, self.image_size = render_mode, episode_length, image_size
        self.distractors, self.appearance, self.observation = distractors, appearance, observation
        xml, assets, self._task_props, self._distractor_props = _scene_xml(workspace, task, distractors, appearance)
        self.props: dict[str, props_lib.Prop] = {p.name: p for p in (*self._task_props, *self._distractor_props)}
        self.model = mujoco.MjModel.from_xml_string(xml, assets)
        self.model.vis.global_.offwidth = max(image_size, render_size if render_mode else 0)
        self.model.vis.global_.offheight = self.model.vis.global_.offwidth
        self.data = mujoco.MjData(self.model)
        self._controller = workspace.controller(self.model)
        self._prop_body = {name: self.model.body(name).id for name in self.props}
        self._prop_qpos = {
            name: self.model.jnt_qposadr[self.model.joint(f"{name}_joint").id]
            for name, p in self.props.items()
            if p.free
        }
        self._sensor_index = {
            key: np.concatenate([self._sensor_slice(f"{key}_{i}") for i in range(len(specs))])
            for key, specs in workspace.sensors.items()
        }
        self._camera_ids = [self.model.camera(c).id for c in workspace.cameras]
        self._task_state_bodies = np.array([self._prop_body[name] for name in self.props])
        self._initial_states = list(initial_states) if initial_states is not None else None
        if self._initial_states:
            recorded = set(self._initial_states[0])
            if recorded != set(self.props):
                raise ValueError(
                    f"seeded_from states have props {sorted(recorded)}, but {name} with distractors={distractors} has "
                    f"{sorted(self.props)}"
                )
        self._renderer: mujoco.Renderer | None = None
        self._video_renderer: mujoco.Renderer | None = None
        self._pending_seed = seed
        self._step_count = 0
        self._initial_poses: dict[str, list[float]] = {}

        pixels = {
            f"{CAMERA_PREFIX}{c}": gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
            for c in workspace.cameras
            if observation in ("pixels", "features+pixels")
        }
        proprio = {
            key: gym.spaces.Box(-np.inf, np.inf, (len(index),), np.float32) for key, index in self._sensor_index.items()
        }
        if observation != "pixels":  # low-dimensional features: proprio + every prop's pose (and a camera or not)
            proprio[TASK_STATE] = gym.spaces.Box(-np.inf, np.inf, (7 * len(self.props),), np.float32)
            proprio[PROP_OFFSETS] = gym.spaces.Box(-np.inf, np.inf, (3 * len(self.props),), np.float32)
            if appearance is not None:
                proprio[BODY_APPEARANCE] = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Dict({**pixels, **proprio})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (workspace.action_dim,), np.float32)
        if seed is not None:
            self.action_space.seed(seed)

    def _sensor_slice(self, sensor: str) -> np.ndarray:
        index = self.model.sensor(sensor).id
        start = self.model.sensor_adr[index]
        return np.arange(start, start + self.model.sensor_dim[index])

    # ---- gymnasium API -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.workspace.reset_robot(self.model, self.data, self.np_random)
        if options and "prop_poses" in options:
            poses = {k: list(map(float, v)) for k, v in options["prop_poses"].items()}
        elif self._initial_states:
            poses = self._initial_states[int(self.np_random.integers(len(self._initial_states)))]
        else:
            ws = self.workspace
            poses = self.task.sample_poses(
                self.np_random, ws.workspace_half, self._task_props, self._distractor_props, ws.distractor_half
            )
        self._set_poses(poses)
        mujoco.mj_forward(self.model, self.data)
        self._initial_poses = self.prop_poses()
        self._step_count = 0
        return self._observation(), {"success": self.success()}

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}, expected {self.action_space.shape}")
        action = np.clip(action, -1.0, 1.0)
        # step2 -> step(period - 1) -> step1 per control update leaves positions, sensors and the scene consistent
        # with the final state, and gives the controller the fresh kinematics of each update's start.
        period = self._controller.period
        for _ in range(self.workspace.substeps // period):
            self._controller(self.data, action)
            mujoco.mj_step2(self.model, self.data)
            if period > 1:
                mujoco.mj_step(self.model, self.data, nstep=period - 1)
            mujoco.mj_step1(self.model, self.data)
        self._step_count += 1
        diverged = not np.isfinite(self.data.qpos).all()
        success = not diverged and self.success()
        truncated = diverged or self._step_count >= self.episode_length
        info: dict[str, Any] = {"success": success}
        if diverged:
            info["physics_error"] = True
        return self._observation(), float(success), False, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        size = self.model.vis.global_.offwidth
        if self._video_renderer is None:
            self._video_renderer = self._make_renderer(size)
        return np.concatenate([self._render(self._video_renderer, c) for c in self._camera_ids], axis=1)

    def close(self) -> None:
        for renderer in (self._renderer, self._video_renderer):
            if renderer is not None:
                renderer.close()
        self._renderer = self._video_renderer = None

    # ---- state the tasks, experts and recorders read --------------------------------------------------------
    def prop_view(self, name: str) -> PropView:
        body = self._prop_body[name]
        return PropView(self.props[name], self.data.xpos[body].copy(), self.data.xmat[body].reshape(3, 3).copy())

    def prop_poses(self) -> dict[str, list[float]]:
        """Position + quaternion (w, x, y, z) of every prop, as stored in demonstration metadata."""
        return {
            name: [*map(float, self.data.xpos[b]), *map(float, self.data.xquat[b])]
            for name, b in self._prop_body.items()
        }

    @property
    def initial_poses(self) -> dict[str, list[float]]:
        """Prop poses right after the last reset (what `seeded_from` and demo metadata store)."""
        return self._initial_poses

    @property
    def elapsed_steps(self) -> int:
        """Steps taken since the last reset."""
        return self._step_count

    def success(self) -> bool:
        tool, _ = self.workspace.tcp_pose(self.model, self.data)
        return bool(self.task.success({name: self.prop_view(name) for name in self.props}, tool))

    # ---- internals ------------------------------------------------------------------------------------------
    def _set_poses(self, poses: dict[str, Sequence[float]]) -> None:
        for name, pose in poses.items():
            if name not in self.props:
                raise ValueError(f"prop pose for {name!r}, but {self.name} has props {sorted(self.props)}")
            if name in self._prop_qpos:
                adr = self._prop_qpos[name]
                self.data.qpos[adr : adr + 7] = pose
            else:
                body = self._prop_body[name]
                self.model.body_pos[body], self.model.body_quat[body] = pose[:3], pose[3:]

    def _make_renderer(self, size: int) -> mujoco.Renderer:
        renderer = mujoco.Renderer(self.model, size, size)
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            renderer.scene.flags[flag] = False
        return renderer

    def _render(self, renderer: mujoco.Renderer, camera: int) -> np.ndarray:
        renderer.update_scene(self.data, camera=camera)
        return renderer.render()

    def _observation(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.observation != "features":
            if self._renderer is None:
                self._renderer = self._make_renderer(self.image_size)
            for name, camera in zip(self.workspace.cameras, self._camera_ids, strict=True):
                obs[f"{CAMERA_PREFIX}{name}"] = self._render(self._renderer, camera)
        sensordata = self.data.sensordata
        for key, index in self._sensor_index.items():
            obs[key] = sensordata[index].astype(np.float32)
        if self.observation != "pixels":
            bodies = self._task_state_bodies
            obs[TASK_STATE] = (
                np.concatenate([self.data.xpos[bodies], self.data.xquat[bodies]], 1).ravel().astype(np.float32)
            )
            obs[PROP_OFFSETS] = (self.data.xpos[bodies] - obs[self.workspace.tcp_key]).ravel().astype(np.float32)
            if self.appearance is not None:
                obs[BODY_APPEARANCE] = np.full(1, self.appearance == "expert", np.float32)
        return obs
