"""The policy camera's pinhole geometry: base-frame points to frame coordinates and back.

MuJoCo cameras look along their local -z with x right and y up. The policy camera has a
4:3 sensor (Bridge's 640x480 webcam) rendered into a square image, so its horizontal and
vertical focal lengths differ, as in Bridge's 256x256 resize. Coordinates are continuous
frame coordinates (`steerlab.conventions`) whatever the render size: ``u`` grows to the
right, ``v`` downward, and `to_pixels` floors them to the integer pixel.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from steerlab.conventions import FRAME
from steerlab.conventions import to_pixels as to_pixels  # the camera's integer pixels


class Camera:
    """A fixed camera: position (3,), rotation (3, 3) (columns = camera axes), and the
    horizontal / vertical fields of view (deg) that span the square image."""

    def __init__(self, pos, mat, fovy: float, fovx: float | None = None):
        self.pos = np.asarray(pos, dtype=np.float64).reshape(3)
        self.mat = np.asarray(mat, dtype=np.float64).reshape(3, 3)
        self.fovy = float(fovy)
        self.fovx = float(fovx if fovx is not None else fovy)
        # focal lengths in frame pixels
        self.focal = np.array(
            [0.5 * FRAME / math.tan(math.radians(f) / 2) for f in (self.fovx, self.fovy)]
        )

    @classmethod
    def from_model(cls, model: mujoco.MjModel, name: str = "policy_cam") -> Camera:
        """Read a camera fixed to the world body out of a compiled model."""
        cid = model.camera(name).id
        if model.cam_bodyid[cid] != 0:
            raise ValueError(
                f"camera {name!r} is attached to a moving body; "
                "Camera handles world-fixed cameras only"
            )
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, model.cam_quat[cid])
        sensor, focal = model.cam_sensorsize[cid], model.cam_intrinsic[cid, :2]
        if sensor[0] > 0 and sensor[1] > 0:  # intrinsics given: the frustum comes from the sensor
            fovx, fovy = (2 * math.degrees(math.atan(sensor[k] / 2 / focal[k])) for k in (0, 1))
            return cls(model.cam_pos[cid], mat.reshape(3, 3), fovy, fovx)
        return cls(model.cam_pos[cid], mat.reshape(3, 3), model.cam_fovy[cid])

    def project(self, points) -> np.ndarray:
        """(K, 3) base-frame points (m) -> (K, 2) frame coordinates [u, v].

        Points behind the camera come back as NaN.
        """
        p = _as_points(points, 3, "points")
        pc = (p - self.pos) @ self.mat
        depth = -pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack(
                [
                    FRAME / 2 + self.focal[0] * pc[:, 0] / depth,
                    FRAME / 2 - self.focal[1] * pc[:, 1] / depth,
                ],
                axis=1,
            )
        uv[depth <= 1e-9] = np.nan
        return uv

    def unproject(self, pixels, z=None, depth=None) -> np.ndarray:
        """(K, 2) frame coordinates [u, v] -> (K, 3) base-frame points.

        Give exactly one of ``z`` (the height of a horizontal plane, m: scalar or (K,))
        or ``depth`` (distance along the optical axis, m: scalar or (K,)).
        """
        uv = _as_points(pixels, 2, "pixels")
        if (z is None) == (depth is None):
            raise ValueError(
                "unproject: give exactly one of z (plane height) or depth (along the optical axis)"
            )
        ray_cam = np.stack(
            [
                (uv[:, 0] - FRAME / 2) / self.focal[0],
                -(uv[:, 1] - FRAME / 2) / self.focal[1],
                -np.ones(len(uv)),
            ],
            axis=1,
        )
        ray = ray_cam @ self.mat.T  # base-frame direction whose optical-axis depth is 1
        if depth is not None:
            t = np.broadcast_to(np.asarray(depth, dtype=np.float64), (len(uv),))
        else:
            zz = np.broadcast_to(np.asarray(z, dtype=np.float64), (len(uv),))
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (zz - self.pos[2]) / ray[:, 2]
            t = np.where(t > 0, t, np.nan)  # the plane lies behind the camera along this ray
        return self.pos + ray * t[:, None]


def geom_ids(renderer: mujoco.Renderer) -> np.ndarray:
    """``(H, W)`` int geom id seen at each pixel of ``renderer``'s current scene (-1: none)."""
    renderer.enable_segmentation_rendering()
    try:
        seg = renderer.render()
    finally:
        renderer.disable_segmentation_rendering()
    ids, types = seg[..., 0], seg[..., 1]
    return np.where((types == mujoco.mjtObj.mjOBJ_GEOM) & (ids >= 0), ids, -1)


def _as_points(a, dim: int, what: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{what} must have shape (K, {dim}), got {np.shape(a)}")
    return arr
