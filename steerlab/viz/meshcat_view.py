"""A live meshcat 3-D view of a MuJoCo scene: body poses per step, animations, standalone HTML.

The scene is built from the compiled ``mujoco.MjModel`` (see `steerlab.viz.mujoco_geoms`):
one meshcat node per body, holding its geoms at their local poses, so one update sends
one transform per body that moved. Body poses always come from the viewer's own forward
kinematics on the ``qpos`` and mocap poses it is given, never from a ``data``'s ``xpos`` /
``xmat``, which are zeros until something runs kinematics (a ``SteerEnv`` never reset):
such stale poses would draw every body at zero scale. The server starts on first use and
is shut down by `MeshcatViewer.close`, the ``with`` block, garbage collection, `close_all`,
or the death of this process (the server watches its parent).

Taught in notebook 00_the_widowx_sim.
"""

from __future__ import annotations

import atexit
import os
import weakref
from pathlib import Path

import meshcat
import meshcat.transformations as tf
import mujoco
import numpy as np
from meshcat.animation import Animation

from steerlab.io import atomic_write
from steerlab.viz.meshcat_server import MeshcatServer
from steerlab.viz.mujoco_geoms import DEFAULT_GROUPS, node_names, visible_geoms

#: vertical field of view of the meshcat camera, degrees
CAMERA_FOV_DEG = 40.0
#: default viewing direction (base frame, from the target towards the camera): in front, to the
#: left, above
CAMERA_DIRECTION = np.array([1.0, 0.7, 0.75])

_LIVE: weakref.WeakSet[MeshcatViewer] = weakref.WeakSet()


def close_all() -> int:
    """Close every open `MeshcatViewer` of this process; returns how many were open."""
    viewers = list(_LIVE)
    for viewer in viewers:
        viewer.close()
    return len(viewers)


atexit.register(close_all)


def _to_threejs(p) -> list[float]:
    """A base-frame point (z up) in meshcat's camera frame (three.js, y up): ``[x, z, -y]``."""
    x, y, z = (float(v) for v in p)
    return [x, z, -y]


class MeshcatViewer:
    """meshcat view of ``model``; draws geoms in ``groups`` (MuJoCo's viewer default 0, 1, 2).

    ``data`` (optional) gives the initial pose (its ``qpos`` and mocap poses); otherwise
    ``qpos0``. The camera looks at the bounding box of everything that can move (arm and
    objects) from the front-left, unless `set_camera` says otherwise. A ``data`` of another
    model, or with NaN or inf in its ``qpos`` or mocap poses, is refused with a ValueError.
    Use as a context manager, or call `close` when done.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData | None = None,
        *,
        groups=DEFAULT_GROUPS,
        prefix: str = "steerlab",
    ):
        if not isinstance(model, mujoco.MjModel):
            raise ValueError(f"model: expected a mujoco.MjModel, got {type(model).__name__}")
        if not prefix or "/" in prefix:
            raise ValueError(f"prefix {prefix!r}: must be a non-empty name without '/'")
        self.model = model
        self.prefix = prefix
        self.geoms = visible_geoms(model, groups)
        self._body_names = node_names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody, "body")
        drawn = sorted({spec.body_id for spec in self.geoms})
        fixed = (model.body_weldid == 0) & (model.body_mocapid < 0)
        self.moving_bodies = [b for b in drawn if not fixed[b]]
        self._scratch = mujoco.MjData(model)
        posed = self._posed(self._scratch if data is None else data)
        self._start = posed.qpos.copy(), posed.mocap_pos.copy(), posed.mocap_quat.copy()
        self._initial = self._transforms(posed, drawn)
        self._fov = CAMERA_FOV_DEG
        self._target, self._camera = self._default_camera(posed)
        self._server: MeshcatServer | None = None
        self._vis: meshcat.Visualizer | None = None
        self._sent: dict[int, np.ndarray] = {}

    # ----- server and scene --------------------------------------------------------

    @property
    def vis(self) -> meshcat.Visualizer:
        """The meshcat ``Visualizer`` at the scene root (base frame); starts the server on first
        use."""
        self._start_server()
        return self._vis

    @property
    def url(self) -> str:
        """The live viewer's address, ``http://127.0.0.1:<port>/static/``."""
        self._start_server()
        return self._server.web_url

    def _start_server(self) -> None:
        if self._vis is None:
            self._server = MeshcatServer.start()
            _LIVE.add(self)
            self._vis = meshcat.Visualizer(window=self._server.window)[self.prefix]
            self._build()

    @property
    def server(self) -> MeshcatServer | None:
        """The running server, or None before first use and after `close`."""
        return self._server

    def _build(self) -> None:
        vis = self._vis
        for b, T in self._initial.items():
            vis["bodies"][self._body_names[b]].set_transform(T)
            self._sent[b] = T
        for spec in self.geoms:
            node = vis["bodies"][self._body_names[spec.body_id]][spec.name]
            node.set_transform(spec.local)
            for part, geometry in spec.parts:
                node[part].set_object(geometry, spec.material())
        for helper in ("/Grid", "/Axes"):  # the grid would z-fight with the table at the pivot
            vis[helper].set_property("visible", False)
        self._send_camera()

    def _default_camera(self, posed: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(target, position): the bounding box of the moving geoms (else of all non-plane ones),
        seen whole."""
        moving = set(self.moving_bodies)
        solid = [
            s for s in self.geoms if self.model.geom_type[s.geom_id] != mujoco.mjtGeom.mjGEOM_PLANE
        ]
        ids = [s.geom_id for s in solid if s.body_id in moving] or [s.geom_id for s in solid]
        if not ids:
            return np.zeros(3), CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
        centres, radii = posed.geom_xpos[ids], self.model.geom_rbound[ids][:, None]
        lo, hi = (centres - radii).min(0), (centres + radii).max(0)
        target, radius = (lo + hi) / 2, max(np.linalg.norm(hi - lo) / 2, 1e-3)
        distance = radius / np.sin(np.radians(CAMERA_FOV_DEG) / 2)
        return target, target + distance * CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)

    def set_camera(self, position, target=None, fov: float | None = None) -> None:
        """Place the camera at ``position`` (base frame, m) looking at ``target`` (default: keep),
        with vertical field of view ``fov`` in degrees (default: keep).

        meshcat 0.3.2 orbits around the world origin, so the scene root is shifted to put
        ``target`` there; everything under `vis` stays in base-frame coordinates.
        """
        position = np.asarray(position, dtype=float)
        target = self._target if target is None else np.asarray(target, dtype=float)
        for name, v in (("position", position), ("target", target)):
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"set_camera {name}: expected 3 finite numbers, got {v.tolist()}")
        if np.allclose(position, target):
            raise ValueError("set_camera: position and target coincide")
        if fov is not None and not 1.0 <= float(fov) <= 170.0:
            raise ValueError(f"set_camera fov {fov}: expected degrees in 1..170")
        self._target, self._camera = target, position
        self._fov = self._fov if fov is None else float(fov)
        if self._vis is not None:
            self._send_camera()

    def view_from(self, camera: str, data: mujoco.MjData | None = None) -> None:
        """Look through the MuJoCo camera named ``camera``: its pose in ``data`` (default the
        initial pose) and its fovy.

        The orbit pivot becomes the point of the optical axis nearest the current target
        (or 0.5 m ahead when the target is behind the camera).
        """
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            names = [
                mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i)
                for i in range(self.model.ncam)
            ]
            raise ValueError(f"view_from: no camera {camera!r}; the model has {names}")
        posed = self._pose(*self._start) if data is None else self._posed(data)
        mujoco.mj_camlight(self.model, posed)
        position = posed.cam_xpos[cid].copy()
        forward = -posed.cam_xmat[cid].reshape(3, 3)[:, 2]  # MuJoCo cameras look along their -z
        depth = float(np.dot(self._target - position, forward))
        distance = depth if depth > 1e-3 else 0.5
        self.set_camera(
            position, position + distance * forward, fov=float(self.model.cam_fovy[cid])
        )

    @property
    def camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, target) of the camera in the base frame, metres."""
        return self._camera.copy(), self._target.copy()

    def _send_camera(self) -> None:
        self._vis.set_transform(tf.translation_matrix(-self._target))
        cam = self._vis["/Cameras/default/rotated/<object>"]
        cam.set_property("position", _to_threejs(self._camera - self._target))
        cam.set_property("fov", self._fov)

    # ----- poses -------------------------------------------------------------------

    def _posed(self, data) -> mujoco.MjData:
        """The scratch ``MjData`` after forward kinematics on ``data``'s ``qpos`` and mocap poses.

        Refuses (ValueError) anything but an ``MjData`` of this model with finite values.
        """
        m = self.model
        shapes = {"qpos": (m.nq,), "mocap_pos": (m.nmocap, 3), "mocap_quat": (m.nmocap, 4)}
        found = {k: getattr(data, k, None) for k in shapes}
        if not isinstance(data, mujoco.MjData) or any(
            v is None or v.shape != shapes[k] for k, v in found.items()
        ):
            got = type(data).__name__
            if isinstance(data, mujoco.MjData):
                got += f" with nq={data.qpos.shape[0]}, {data.mocap_pos.shape[0]} mocap bodies"
            raise ValueError(
                f"data: expected a mujoco.MjData of this model (nq={m.nq}, {m.nmocap} mocap "
                f"bodies), got {got}"
            )
        for k, v in found.items():
            bad = np.flatnonzero(~np.isfinite(v.ravel()))
            if bad.size:
                raise ValueError(
                    f"data: {k} holds NaN or inf (flat index {bad[0]}); cannot draw it"
                )
        return self._pose(data.qpos, data.mocap_pos, data.mocap_quat)

    def _pose(self, qpos, mocap_pos, mocap_quat) -> mujoco.MjData:
        s = self._scratch
        s.qpos[:], s.mocap_pos[:], s.mocap_quat[:] = qpos, mocap_pos, mocap_quat
        mujoco.mj_kinematics(self.model, s)
        return s

    @staticmethod
    def _transforms(posed: mujoco.MjData, bodies) -> dict[int, np.ndarray]:
        out = {}
        for b in bodies:
            T = np.eye(4)
            T[:3, :3] = posed.xmat[b].reshape(3, 3)
            T[:3, 3] = posed.xpos[b]
            out[b] = T
        return out

    def body_transforms(self, data: mujoco.MjData, bodies=None) -> dict[int, np.ndarray]:
        """World pose (4x4, metres) of each body in ``bodies`` (default: the moving drawn ones).

        From forward kinematics on ``data.qpos`` and its mocap poses; ``data.xpos`` / ``xmat``
        are not read, so a ``data`` whose kinematics never ran draws correctly too.
        """
        bodies = self.moving_bodies if bodies is None else bodies
        return self._transforms(self._posed(data), bodies)

    def update(self, data: mujoco.MjData) -> int:
        """Send the pose of every moving body that changed since the last update; returns how
        many."""
        transforms = self.body_transforms(data)
        vis = self.vis
        sent = 0
        for b, T in transforms.items():
            if not np.array_equal(self._sent.get(b), T):
                vis["bodies"][self._body_names[b]].set_transform(T)
                self._sent[b] = T
                sent += 1
        return sent

    # ----- animation ---------------------------------------------------------------

    def recording(self, fps: float = 5.0, loop: bool = True) -> Recording:
        """A context that collects poses with ``rec.add(data)`` and plays them as an animation on
        exit."""
        return Recording(self, fps=fps, loop=loop)

    def record(self, qpos_frames, fps: float = 5.0, loop: bool = True) -> int:
        """Play a sequence of ``qpos`` arrays (T, nq) as a meshcat animation; returns T.

        Poses come from forward kinematics on a scratch ``MjData``; mocap bodies (not in
        ``qpos``) keep the pose they had in the ``data`` given to the constructor.
        """
        frames = np.asarray(qpos_frames, dtype=float)
        if frames.ndim != 2 or frames.shape[1] != self.model.nq or len(frames) == 0:
            raise ValueError(
                f"qpos_frames: expected shape (T >= 1, nq={self.model.nq}), got {frames.shape}"
            )
        bad = np.flatnonzero(~np.all(np.isfinite(frames), axis=1))
        if bad.size:
            raise ValueError(f"qpos_frames: frame {bad[0]} holds NaN or inf")
        with self.recording(fps=fps, loop=loop) as rec:
            for q in frames:
                posed = self._pose(q, *self._start[1:])
                rec.frames.append(self._transforms(posed, self.moving_bodies))
        return len(frames)

    # ----- output ------------------------------------------------------------------

    def static_html(self) -> str:
        """A standalone HTML page (~0.9 MB: it inlines meshcat's JS) with the scene and its
        animation."""
        return self.vis.static_html()

    def save_html(self, path: str | os.PathLike) -> Path:
        """Write `static_html` to ``path`` atomically; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        html = self.static_html().encode("utf-8")
        atomic_write(path, lambda f: f.write(html))
        return path

    def show(self, height: int = 400, static: bool = False):
        """An IPython display object: the live viewer iframe, or with ``static`` a self-contained
        snapshot.

        The live view needs the browser to reach this machine's 127.0.0.1; the static one
        works anywhere (and keeps the animation) but no longer follows `update`.
        """
        if int(height) <= 0:
            raise ValueError(f"height {height}: must be a positive number of pixels")
        return (
            self.vis.render_static(height=int(height))
            if static
            else self.vis.jupyter_cell(height=int(height))
        )

    def close(self) -> None:
        """Kill the server process and release its ports; using the viewer again starts a fresh
        one."""
        server, self._server, self._vis = self._server, None, None
        self._sent = {}
        if server is not None:
            server.close()
        _LIVE.discard(self)

    def __enter__(self) -> MeshcatViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: modules may already be gone
            pass

    def __repr__(self) -> str:
        state = f"serving {self._server.web_url}" if self._server else "not started"
        counts = f"{len(self.geoms)} geoms, {len(self.moving_bodies)} moving bodies"
        return f"<MeshcatViewer {counts}, {state}>"


class Recording:
    """Poses collected frame by frame (`add`), sent as one meshcat animation when the block ends."""

    def __init__(self, viewer: MeshcatViewer, fps: float = 5.0, loop: bool = True):
        if not fps > 0:
            raise ValueError(f"fps {fps}: must be positive")
        self.viewer, self.fps, self.loop = viewer, float(fps), loop
        self.frames: list[dict[int, np.ndarray]] = []

    def add(self, data: mujoco.MjData) -> None:
        """Append the pose of every moving body in ``data`` (from its ``qpos`` and mocap poses) as
        the next frame."""
        self.frames.append(self.viewer.body_transforms(data))

    def animation(self) -> Animation:
        """The collected frames as a meshcat ``Animation`` (frame i at time i / fps)."""
        anim = Animation(default_framerate=self.fps)
        root = self.viewer.vis
        names = self.viewer._body_names
        for i, transforms in enumerate(self.frames):
            with anim.at_frame(root, i) as frame:
                for b, T in transforms.items():
                    frame["bodies"][names[b]].set_transform(T)
        return anim

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None and self.frames:
            self.viewer.vis.set_animation(
                self.animation(), play=True, repetitions=float("inf") if self.loop else 1
            )
