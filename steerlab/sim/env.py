"""SteerEnv: the WidowX tabletop as a gymnasium env with Bridge-style delta-pose control.

One control step (5 Hz) applies a 7-D action ``[dx, dy, dz, droll, dpitch, dyaw,
gripper]`` to an accumulated *target* tool pose (SimplerEnv ``use_target``): the
translation is added, the rotation ``Rz @ Ry @ Rx`` of the deltas is applied about the
tool point with base-aligned axes. Damped-least-squares IK turns the target into joint
targets for the position actuators, then 100 physics steps of 2 ms run. Observations
hold only the camera image and the 7-D state; privileged truth comes from
`SteerEnv.privileged`.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from steerlab.conventions import (
    ACTION_DIM,
    ACTION_HIGH,
    ACTION_LOW,
    ACTION_NAMES,
    COORD_MAX,
    FRAME,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    to_pixels,
)
from steerlab.sim.camera import Camera, geom_ids
from steerlab.sim.kinematics import (
    ARM_JOINTS,
    ArmKinematics,
    euler_to_mat,
    finger_gap_to_gripper,
    gripper_to_finger,
    tool_mat,
    tool_rpy,
)
from steerlab.sim.scene import Layout, build_model
from steerlab.sim.tasks import (
    TaskSpec,
    WorldState,
    evaluate,
    sample_layout,
    sample_task,
    scene_instances,
)

SUBSTEPS = 100  # 500 Hz physics per 5 Hz control step
TARGET_LOW = np.array([0.08, -0.32, 0.0])  # clamp on the target tool position (m)
TARGET_HIGH = np.array([0.52, 0.34, 0.32])
RPY_LIMIT = np.array([1.0, 1.0, 1.75])  # clamp on the target's |roll|, |pitch|, |yaw| (rad)
HOME_Q = np.array([0.0, 0.02, 0.18, 0.0, 1.37, 0.0])  # IK seed near the Bridge start pose
SETTLE_STEPS = 100  # physics steps (0.2 s) at reset so objects come to rest
FELL_Z = -0.05  # an object centre below this (m) has gone through the table


class SteerEnv(gym.Env):
    """The scene of one `TaskSpec`. ``max_steps`` defaults to the family's horizon.

    Without a task, one is sampled (`sample_task`) from ``family`` (default put), ``split``
    (default in_distribution) and ``task_seed`` (default 0): what
    ``gymnasium.make("steerlab/WidowXTabletop-v0", **kwargs)`` builds. Each reset then places
    that task's objects anew from its seed. With ``render=False`` images are zeros and
    visibility comes from projection only (boxes -1), for fast expert-only runs.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        task: TaskSpec | None = None,
        image_size: int = 128,
        max_steps: int | None = None,
        render: bool = True,
        *,
        family: str | None = None,
        split: str | None = None,
        task_seed: int | None = None,
        render_mode: str | None = None,
    ):
        if task is None:
            rng = np.random.default_rng(0 if task_seed is None else task_seed)
            task, _ = sample_task(family or "put", rng, split or "in_distribution")
        elif (family, split, task_seed) != (None, None, None):
            raise ValueError(
                "SteerEnv: family, split and task_seed sample a task and cannot go with one "
                f"(got family={family!r}, split={split!r}, task_seed={task_seed!r})"
            )
        if not isinstance(task, TaskSpec):
            raise ValueError(f"SteerEnv: task must be a TaskSpec, got {type(task).__name__}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"SteerEnv: render_mode must be None or 'rgb_array', got {render_mode!r}"
            )
        self.render_mode = render_mode
        if not 16 <= int(image_size) <= 640:
            raise ValueError(f"SteerEnv: image_size must be in 16..640, got {image_size}")
        self.task = task
        self.image_size = int(image_size)
        self.max_steps = int(max_steps if max_steps is not None else task.horizon)
        self.render_images = bool(render)
        self.instances = scene_instances(task)
        self.object_names = [i.name for i in self.instances]
        self.model = build_model(self.instances, pedestal=task.raised)
        self.data = mujoco.MjData(self.model)
        self.kin = ArmKinematics()
        self.camera = Camera.from_model(self.model)
        m = self.model
        self._arm_q = np.array([m.joint(n).qposadr[0] for n in ARM_JOINTS])
        self._lf, self._rf = m.joint("left_finger").qposadr[0], m.joint("right_finger").qposadr[0]
        self._site = m.site("tool").id
        self._bodies = np.array([m.body(n).id for n in self.object_names])
        self._free_q = np.array([m.joint(n).qposadr[0] for n in self.object_names])
        self._ped = m.body("pedestal").mocapid[0] if task.raised else None
        owner = np.full(m.nbody, -1)
        owner[self._bodies] = np.arange(len(self._bodies))
        self._geom_obj = owner[m.geom_bodyid]  # (ngeom,) object index or -1
        self._obj_geoms = np.flatnonzero(self._geom_obj >= 0)
        fingers = [m.body("left_finger_link").id, m.body("right_finger_link").id]
        self._geom_finger = np.select(
            [m.geom_bodyid == fingers[0], m.geom_bodyid == fingers[1]], [0, 1], -1
        )
        self._renderer = (
            mujoco.Renderer(m, self.image_size, self.image_size) if self.render_images else None
        )
        n = self.image_size
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (n, n, 3), np.uint8),
                "state": gym.spaces.Box(-np.inf, np.inf, (7,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(
            ACTION_LOW.astype(np.float32), ACTION_HIGH.astype(np.float32)
        )
        self.layout: Layout | None = None
        self._steps = 0
        self._priv_cache: tuple[int, dict] | None = None
        self._image = np.zeros((n, n, 3), np.uint8)

    # ----------------------------------------------------------------- gym API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Place the layout (``options["layout"]``, else one sampled from the seed) and settle."""
        super().reset(seed=seed)
        layout = (options or {}).get("layout") or sample_layout(self.task, self.np_random)
        missing = set(self.object_names) - set(layout.poses)
        if missing:
            raise ValueError(f"reset: layout has no pose for {sorted(missing)}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for name, adr in zip(self.object_names, self._free_q):
            x, y, z, yaw = layout.poses[name]
            d.qpos[adr : adr + 7] = [x, y, z, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        if self._ped is not None:
            d.mocap_pos[self._ped, :2] = layout.pedestal
        self._target_pos = np.asarray(layout.start, dtype=np.float64).copy()
        self._target_mat = tool_mat([0.0, 0.0, 0.0])
        q, _ = self.kin.solve(self._target_pos, self._target_mat, HOME_Q)
        self._q_target = q
        d.qpos[self._arm_q] = q
        d.qpos[self._lf], d.qpos[self._rf] = 0.037, -0.037
        d.ctrl[:6], d.ctrl[6] = q, gripper_to_finger(GRIPPER_OPEN)
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=SETTLE_STEPS)
        self.layout = layout
        self._steps = 0
        self._priv_cache = None
        self._badqacc = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._start_pos = d.xpos[self._bodies].copy()
        self._ever_grasped = self._grasped()
        return self._observe(), {
            "success": evaluate(self.task, self.world_state()),
            "unstable": False,
            "step": 0,
        }

    def step(self, action):
        if self.layout is None:
            raise RuntimeError("SteerEnv.step called before reset")
        a = check_action(action)  # raises before anything changes
        delta = np.clip(a[:6], ACTION_LOW[:6], ACTION_HIGH[:6])
        grip = float(np.clip(a[6], GRIPPER_CLOSED, GRIPPER_OPEN))
        self._target_pos = np.clip(self._target_pos + delta[:3], TARGET_LOW, TARGET_HIGH)
        rpy = np.clip(tool_rpy(euler_to_mat(delta[3:]) @ self._target_mat), -RPY_LIMIT, RPY_LIMIT)
        self._target_mat = tool_mat(rpy)
        self._q_target, _ = self.kin.solve(self._target_pos, self._target_mat, self._q_target)
        d = self.data
        d.ctrl[:6], d.ctrl[6] = self._q_target, gripper_to_finger(grip)
        mujoco.mj_step(self.model, d, nstep=SUBSTEPS)
        self._steps += 1
        self._priv_cache = None
        unstable = self._unstable()
        grasped = self._grasped()
        self._ever_grasped |= grasped
        result = evaluate(self.task, self.world_state())
        obs = self._observe()
        truncated = self._steps >= self.max_steps
        info = {"success": result, "unstable": unstable, "step": self._steps}
        return obs, float(result["success"]), bool(unstable), bool(truncated and not unstable), info

    def render(self) -> np.ndarray:
        """The latest policy-camera image (H, W, 3) uint8."""
        return self._image

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ----------------------------------------------------------------- state
    def place(self, name: str, pos, yaw: float = 0.0) -> None:
        """Put body ``name`` at ``pos`` (3,) with ``yaw`` (rad), at rest (for tests and demos)."""
        if name not in self.object_names:
            raise ValueError(f"place: no body {name!r} in this scene; bodies: {self.object_names}")
        adr = self._free_q[self.object_names.index(name)]
        self.data.qpos[adr : adr + 7] = [
            *np.asarray(pos, dtype=np.float64),
            np.cos(yaw / 2),
            0.0,
            0.0,
            np.sin(yaw / 2),
        ]
        dof = self.model.jnt_dofadr[self.model.joint(name).id]
        self.data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._priv_cache = None

    @property
    def target_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The controller's accumulated target: position (3,) m and Bridge rpy (3,) rad."""
        return self._target_pos.copy(), tool_rpy(self._target_mat)

    @property
    def steps(self) -> int:
        return self._steps

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured tool position (3,) and rotation (3, 3)."""
        return self.data.site_xpos[self._site].copy(), self.data.site_xmat[self._site].reshape(
            3, 3
        ).copy()

    def finger_gap(self) -> float:
        """Distance between the finger pads (m), 0.030..0.074."""
        return float(self.data.qpos[self._lf] - self.data.qpos[self._rf])

    def state(self) -> np.ndarray:
        """(7,) float32 [x, y, z, roll, pitch, yaw, gripper] of the measured tool."""
        p, r = self.tool_pose()
        return np.concatenate([p, tool_rpy(r), [finger_gap_to_gripper(self.finger_gap())]]).astype(
            np.float32
        )

    def object_bottoms(self) -> np.ndarray:
        """(N,) lowest z of each body's geoms (m)."""
        m, d = self.model, self.data
        g = self._obj_geoms
        zrow = d.geom_xmat[g].reshape(-1, 3, 3)[:, 2, :]  # world z of each geom axis
        size, kind = m.geom_size[g], m.geom_type[g]
        box = (np.abs(zrow) * size).sum(1)
        axial = np.abs(zrow[:, 2])
        cap = axial * size[:, 1] + size[:, 0]
        cyl = axial * size[:, 1] + size[:, 0] * np.sqrt(np.clip(1 - axial**2, 0, 1))
        ext = np.select(
            [
                kind == mujoco.mjtGeom.mjGEOM_BOX,
                kind == mujoco.mjtGeom.mjGEOM_CAPSULE,
                kind == mujoco.mjtGeom.mjGEOM_CYLINDER,
            ],
            [box, cap, cyl],
            size[:, 0],
        )
        low = d.geom_xpos[g, 2] - ext
        out = np.full(len(self._bodies), np.inf)
        np.minimum.at(out, self._geom_obj[g], low)
        return out

    def world_state(self) -> WorldState:
        """What the task predicates read (see `steerlab.sim.tasks.WorldState`)."""
        d = self.data
        return WorldState(
            names=self.object_names,
            specs=[i.spec for i in self.instances],
            pos=d.xpos[self._bodies].copy(),
            quat=d.xquat[self._bodies].copy(),
            bottom=self.object_bottoms(),
            start_pos=self._start_pos,
            ever_grasped=self._ever_grasped.copy(),
            tool_pos=d.site_xpos[self._site].copy(),
        )

    def privileged(self) -> dict:
        """Ground truth for this step, in the episode schema's per-step layout (steerlab.data)."""
        if self._priv_cache is not None and self._priv_cache[0] == self._steps:
            return self._priv_cache[1]
        d = self.data
        pos = d.xpos[self._bodies].copy()
        tool = d.site_xpos[self._site].copy()
        pixels = to_pixels(self.project(pos))
        visible, boxes = self._visibility(pixels)
        target_pos, target_rpy = self.target_pose
        out = {
            "object_names": list(self.object_names),
            "object_pos": pos.astype(np.float32),
            "object_quat": d.xquat[self._bodies].astype(np.float32),
            "object_pixels": pixels,
            "object_visible": visible,
            "object_boxes": boxes,
            "gripper_pixel": to_pixels(self.project(tool))[0],
            "grasped": self._grasped(),
            "tool_pos": tool,
            "finger_gap": self.finger_gap(),
            "object_bottom": self.object_bottoms(),
            "target_pos": target_pos,
            "target_rpy": target_rpy,
        }
        self._priv_cache = (self._steps, out)
        return out

    # ----------------------------------------------------------------- camera
    def project(self, points) -> np.ndarray:
        """(K, 3) base-frame points -> (K, 2) frame coordinates (`steerlab.conventions`)."""
        return self.camera.project(points)

    def unproject(self, pixels, z=None, depth=None) -> np.ndarray:
        """(K, 2) frame coordinates -> (K, 3) points on the plane ``z`` or at ``depth``."""
        return self.camera.unproject(pixels, z=z, depth=depth)

    def segmentation(self) -> np.ndarray:
        """(H, W) int object index per pixel of the policy camera (-1 = not an object)."""
        if self._renderer is None:
            raise RuntimeError("segmentation needs render=True")
        r = self._renderer
        r.update_scene(self.data, camera="policy_cam")
        ids = geom_ids(r)
        return np.where(ids >= 0, self._geom_obj[np.clip(ids, 0, None)], -1)

    # ----------------------------------------------------------------- internals
    def _observe(self) -> dict:
        if self._renderer is not None:
            self._renderer.update_scene(self.data, camera="policy_cam")
            self._image = self._renderer.render()
        return {"image": self._image.copy(), "state": self.state()}

    def _visibility(self, pixels) -> tuple[np.ndarray, np.ndarray]:
        n = len(self._bodies)
        boxes = np.full((n, 4), -1, np.int16)
        if self._renderer is None:
            return (pixels >= 0).all(1) & (pixels < FRAME).all(1), boxes
        seg = self.segmentation()
        # c * (FRAME / n), not conventions.image_box_to_pixels's c * FRAME / n: at sizes such as
        # 49 or 98 a few box edges come out 1 px smaller here (kept so recorded boxes stay the same)
        scale = FRAME / self.image_size
        visible = np.zeros(n, bool)
        for k in range(n):
            rows, cols = np.nonzero(seg == k)
            if len(rows):
                visible[k] = True
                boxes[k] = [
                    int(cols.min() * scale),
                    int(rows.min() * scale),
                    min(COORD_MAX, int((cols.max() + 1) * scale) - 1),
                    min(COORD_MAX, int((rows.max() + 1) * scale) - 1),
                ]
        return visible, boxes

    def _grasped(self) -> np.ndarray:
        """(N,) bool: both fingers touch the body."""
        d = self.data
        out = np.zeros(len(self._bodies), bool)
        if d.ncon == 0:
            return out
        g = d.contact.geom[: d.ncon]
        fing, obj = self._geom_finger[g], self._geom_obj[g]
        touch = np.zeros((len(self._bodies), 2), bool)
        for a, b in ((0, 1), (1, 0)):
            hit = (fing[:, a] >= 0) & (obj[:, b] >= 0)
            touch[obj[hit, b], fing[hit, a]] = True
        return touch.all(1)

    def _unstable(self) -> bool:
        d = self.data
        bad = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        fell = bool((d.xpos[self._bodies, 2] < FELL_Z).any())
        unstable = bad > self._badqacc or not np.isfinite(d.qpos).all() or fell
        self._badqacc = bad
        return bool(unstable)


def check_action(action) -> np.ndarray:
    """The action as a float64 (7,) array; `ValueError` for a wrong shape, NaN/inf or values that
    are not real numbers (complex ones are never cast to their real part)."""
    layout = f"[{', '.join(ACTION_NAMES)}]"
    try:
        a = np.asarray(action)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be a {ACTION_DIM}-D numeric array {layout}: {exc}") from None
    if a.dtype.kind not in "biuf":
        raise ValueError(
            f"action must be a {ACTION_DIM}-D numeric array {layout} of real numbers, got dtype "
            f"{a.dtype}: {a.tolist()}"
        )
    a = a.astype(np.float64)
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"action must have shape ({ACTION_DIM},) {layout}, got shape {a.shape}")
    if not np.isfinite(a).all():
        bad = [i for i in range(ACTION_DIM) if not np.isfinite(a[i])]
        raise ValueError(f"action has non-finite entries at indices {bad}: {a.tolist()}")
    return a
