"""Arm kinematics: Bridge rotation conventions, forward kinematics and damped-least-squares IK.

Rotations follow Bridge / SimplerEnv: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (transforms3d
``sxyz``), and the tool frame at rpy = 0 is ``DOWN`` (tool x axis pointing straight down,
fingers closing along base y). IK runs on a private arm-only model, so it never touches
the simulation's state.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

#: tool-site rotation (columns = tool axes in the base frame) when rpy = 0
DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
FINGER_RANGE = (0.015, 0.037)  # each finger's slide (m); gap = 2 * slide = 30..74 mm
GAP_RANGE = (2 * FINGER_RANGE[0], 2 * FINGER_RANGE[1])


def arm_xml_path() -> str:
    """Path of the WidowX 250 MJCF shipped in steerlab/assets."""
    return str(Path(__file__).resolve().parent.parent / "assets" / "widowx250.xml")


def euler_to_mat(rpy) -> np.ndarray:
    """(3,) roll, pitch, yaw (rad) -> (3, 3) ``Rz @ Ry @ Rx``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def mat_to_euler(mat: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (3,) roll, pitch, yaw (rad), the inverse of `euler_to_mat`."""
    m = np.asarray(mat)
    return np.array(
        [
            np.arctan2(m[2, 1], m[2, 2]),
            np.arctan2(-m[2, 0], np.hypot(m[0, 0], m[1, 0])),
            np.arctan2(m[1, 0], m[0, 0]),
        ]
    )


def tool_mat(rpy) -> np.ndarray:
    """Tool-site rotation for a Bridge rpy (rpy = 0: pointing down)."""
    return euler_to_mat(rpy) @ DOWN


def tool_rpy(mat: np.ndarray) -> np.ndarray:
    """Bridge rpy of a tool-site rotation."""
    return mat_to_euler(np.asarray(mat) @ DOWN.T)


def finger_gap_to_gripper(gap: float) -> float:
    """Finger gap (m) -> gripper state in [0, 1] (0 closed at 30 mm, 1 open at 74 mm)."""
    lo, hi = GAP_RANGE
    return float(np.clip((gap - lo) / (hi - lo), 0.0, 1.0))


def gripper_to_finger(gripper: float) -> float:
    """Gripper command in [0, 1] -> one finger's slide target (m)."""
    lo, hi = FINGER_RANGE
    return lo + float(np.clip(gripper, 0.0, 1.0)) * (hi - lo)


class ArmKinematics:
    """FK and IK of the tool site over the six arm joints, on a private arm-only model."""

    def __init__(self, damping: float = 1e-3, max_iters: int = 20):
        self.model = mujoco.MjModel.from_xml_path(arm_xml_path())
        self.data = mujoco.MjData(self.model)
        self._site = self.model.site("tool").id
        self._qadr = np.array([self.model.joint(n).qposadr[0] for n in ARM_JOINTS])
        self._dadr = np.array([self.model.joint(n).dofadr[0] for n in ARM_JOINTS])
        self.lower = self.model.jnt_range[[self.model.joint(n).id for n in ARM_JOINTS], 0].copy()
        self.upper = self.model.jnt_range[[self.model.joint(n).id for n in ARM_JOINTS], 1].copy()
        self.damping = damping
        self.max_iters = max_iters
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def fk(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(6,) joint angles -> tool position (3,) and rotation (3, 3) in the base frame."""
        self.data.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self._site].copy(), self.data.site_xmat[self._site].reshape(
            3, 3
        ).copy()

    def error(self, q, pos, mat) -> np.ndarray:
        """(6,) pose error [position (m); rotation vector (rad)] of ``q`` against the target."""
        p, r = self.fk(q)
        return _pose_error(p, r, pos, mat)

    def solve(self, pos, mat, q0, tol: float = 2e-4) -> tuple[np.ndarray, float]:
        """Damped least squares from ``q0`` toward tool pose (pos (3,), mat (3, 3)).

        Each iteration: ``dq = J^T (J J^T + damping I)^-1 e``, capped at 0.5 rad, then
        clipped to the joint ranges. Returns (q (6,), final error norm); stops when the
        error norm drops below ``tol`` (position m + rotation rad together).
        """
        q = np.clip(np.asarray(q0, dtype=np.float64).copy(), self.lower, self.upper)
        pos = np.asarray(pos, dtype=np.float64)
        mat = np.asarray(mat, dtype=np.float64)
        err = np.inf
        for _ in range(self.max_iters):
            p, r = self.fk(q)
            e = _pose_error(p, r, pos, mat)
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._site)
            jac = np.vstack([self._jacp[:, self._dadr], self._jacr[:, self._dadr]])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + self.damping * np.eye(6), e)
            norm = np.linalg.norm(dq)
            if norm > 0.5:
                dq *= 0.5 / norm
            q = np.clip(q + dq, self.lower, self.upper)
        else:
            err = float(np.linalg.norm(self.error(q, pos, mat)))
        return q, err


def _pose_error(p, r, pos, mat) -> np.ndarray:
    """Position difference and rotation vector taking ``r`` to ``mat`` (base frame)."""
    dr = mat @ r.T
    angle_cos = np.clip((np.trace(dr) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(angle_cos)
    axis = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]])
    s = np.linalg.norm(axis)
    rot = axis * (angle / s) if s > 1e-9 else (0.5 * axis)
    return np.concatenate([pos - p, rot])
