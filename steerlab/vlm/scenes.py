"""Web-corpus scenes: seeded tabletops of any catalogue kinds, rendered through the policy camera.

A scene holds 2-6 objects and 0-2 supports (plates, trays, baskets, ...) drawn from every kind
of `steerlab.vlm.lexicon.KINDS`, sometimes an object resting on a support, sometimes two of a
kind or an object painted another colour; the arm stands in a random pose. Each scene also
varies the camera (within a few centimetres and degrees of the policy camera), the lights and
the table's colour. `SceneRenderer` compiles one MuJoCo model holding every kind once (and a
second copy of each graspable kind), moves the bodies a scene needs onto the table and the rest
out of sight, and renders with the same scene XML, camera intrinsics and renderer as `SteerEnv`.
Ground truth per object: its kind, colour word, centre (body origin) and its projection into the
0..255 pixel frame, the pixels it covers in the render, and what it rests on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from steerlab.conventions import FRAME
from steerlab.sim.camera import Camera, geom_ids, to_pixels
from steerlab.sim.catalog import COLOURS, colour_of, recolour
from steerlab.sim.kinematics import ARM_JOINTS, FINGER_RANGE, ArmKinematics, tool_mat
from steerlab.sim.scene import (
    TABLE_RGBA,
    Instance,
    build_model,
    footprint_box,
    place_on_table,
)
from steerlab.vlm.lexicon import KINDS, SPECS

#: side of the camera render (`SteerEnv`'s default image_size); networks resize it
RENDER_SIZE = 128
#: fewest render pixels an object must show to count as visible (asked about, listed)
MIN_AREA = 20
HOME_Q = np.array([0.0, 0.02, 0.18, 0.0, 1.37, 0.0])  # IK seed near the Bridge start pose
_HIDDEN_Z = -5.0  # bodies a scene does not use wait here, under the floor ...
_HIDDEN_GROUP = 5  # ... in a geom group the renderer does not draw (MuJoCo draws groups 0-2)
_OBJECTS = tuple(k for k, s in SPECS.items() if s.role == "object")
_SUPPORTS = tuple(k for k, s in SPECS.items() if s.role == "target")


@dataclass(frozen=True)
class SceneObject:
    """One object of a rendered scene.

    name: unique in the scene ("apple", "apple_2"); kind: its `KINDS` key; colour: its colour
    word (its kind's, or the paint of a recoloured one); pos: body origin (3,) in the base frame
    (m), the centre of its bounding box; pixel: ``pos`` projected, ``[x, y]`` in 0..255 (-1 when
    outside the frame); area: render pixels it covers; support: the name it rests on, or None.
    """

    name: str
    kind: str
    colour: str
    pos: tuple[float, float, float]
    pixel: tuple[int, int]
    area: int
    support: str | None = None

    @property
    def visible(self) -> bool:
        return self.area >= MIN_AREA and self.pixel[0] >= 0

    @property
    def label(self) -> str:
        return KINDS[self.kind].name


@dataclass
class Scene:
    """A rendered scene: ``image (RENDER_SIZE, RENDER_SIZE, 3)`` uint8, its objects and camera."""

    seed: int
    image: np.ndarray
    objects: list[SceneObject]
    camera: Camera

    def visible(self) -> list[SceneObject]:
        return [o for o in self.objects if o.visible]


@dataclass(frozen=True)
class _Extent:
    """What `place_on_table` and `footprint_box` read of a kind's `ObjectSpec`, computed once
    (the spec computes its parts anew at every read)."""

    half_extents: tuple[float, float, float]
    footprint: tuple[str, tuple[float, ...]]
    radius: float
    surface: float


_EXTENT = {k: _Extent(s.half_extents, s.footprint, s.radius, s.surface) for k, s in SPECS.items()}


@dataclass(frozen=True)
class Placement:
    """Where one body goes: scene name, kind, paint (a `COLOURS` word or None), pose
    ``(x, y, z, yaw)`` (m, rad) and the support's scene name (None: the table)."""

    name: str
    kind: str
    tint: str | None
    pose: tuple[float, float, float, float]
    support: str | None


def sample_placements(rng: np.random.Generator, tries: int = 20) -> list[Placement]:
    """A seeded layout: 0-2 supports, then 2-6 objects, each on the table or (sometimes) on a
    support. Raises RuntimeError when no layout fits in ``tries`` draws."""
    for _ in range(tries):
        supports = [
            str(k) for k in rng.choice(_SUPPORTS, size=int(rng.integers(0, 3)), replace=False)
        ]
        kinds = [str(k) for k in rng.choice(_OBJECTS, size=int(rng.integers(2, 7)), replace=False)]
        if rng.random() < 0.3:  # two of a kind
            kinds.append(kinds[int(rng.integers(len(kinds)))])
        names, seen = [], {}
        for k in kinds:
            seen[k] = seen.get(k, 0) + 1
            names.append(k if seen[k] == 1 else f"{k}_{seen[k]}")
        try:
            return _place(supports, list(zip(names, kinds)), rng)
        except RuntimeError:
            continue
    raise RuntimeError(f"sample_placements: no layout fits after {tries} draws")


def _place(supports: list[str], objects: list[tuple[str, str]], rng) -> list[Placement]:
    poses = place_on_table([(k, _EXTENT[k]) for k in supports], rng, tries=60)
    occupied = [footprint_box(_EXTENT[k], poses[k]) for k in supports]
    out = [Placement(k, k, None, poses[k], None) for k in supports]
    on_support: dict[str, str] = {}
    for name, kind in objects:
        room = [s for s in supports if s not in on_support.values() and _fits(kind, s)]
        if room and rng.random() < 0.5:
            on_support[name] = str(rng.choice(room))
    for name, kind in objects:
        ext = _EXTENT[kind]
        paint = rng.random() < 0.1 and colour_of(kind) is None  # a "green block" stays green
        tint = str(rng.choice(list(COLOURS))) if paint else None
        if name in on_support:
            s = on_support[name]
            sx, sy, sz, _ = poses[s]
            z = sz + _EXTENT[s].surface + ext.half_extents[2] + 0.001
            pose = (sx + rng.uniform(-0.01, 0.01), sy + rng.uniform(-0.01, 0.01), z)
            out.append(Placement(name, kind, tint, (*pose, rng.uniform(-math.pi, math.pi)), s))
            continue
        pose = place_on_table([(name, ext)], rng, occupied, tries=60)[name]
        occupied.append(footprint_box(ext, pose))
        out.append(Placement(name, kind, tint, pose, None))
    return out


def _fits(kind: str, support: str) -> bool:
    """Whether ``kind`` fits on ``support``'s footprint (and is low enough to rest there)."""
    shape, size = _EXTENT[support].footprint
    room = size[0] if shape == "disc" else min(size)
    return _EXTENT[kind].radius < 0.9 * room and _EXTENT[kind].half_extents[2] < 0.03


class SceneRenderer:
    """Renders seeded web scenes; one compiled model and renderer, reused for every scene."""

    def __init__(self, size: int = RENDER_SIZE):
        names = list(SPECS) + [f"{k}_2" for k in _OBJECTS]
        self.instances = [Instance(n, SPECS[n.removesuffix("_2")]) for n in names]
        self.model = build_model(self.instances)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.size = int(size)
        self.renderer = mujoco.Renderer(m, self.size, self.size)
        self.kin = ArmKinematics()
        self.cam_id = m.camera("policy_cam").id
        self.base_cam = (m.cam_pos[self.cam_id].copy(), m.cam_quat[self.cam_id].copy())
        self.base_light = (m.light_diffuse.copy(), m.light_dir.copy())
        self.table = m.geom("table").id
        self.body = {n: m.body(n).id for n in names}
        self.qadr = {n: m.joint(n).qposadr[0] for n in names}
        self.arm_q = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self.fingers = (m.joint("left_finger").qposadr[0], m.joint("right_finger").qposadr[0])
        owner = np.full(m.nbody, -1)
        for k, n in enumerate(names):
            owner[self.body[n]] = k
        self.geom_owner = owner[m.geom_bodyid]  # (ngeom,) instance index or -1
        self.names = names
        self.base_rgba = m.geom_rgba.copy()

    def close(self) -> None:
        self.renderer.close()

    def render(self, seed: int) -> Scene:
        """The scene of ``seed`` (the same seed gives the same scene)."""
        rng = np.random.default_rng(seed)
        placements = sample_placements(rng)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        m.geom_rgba[:] = self.base_rgba
        m.geom_group[self.geom_owner >= 0] = _HIDDEN_GROUP  # unused bodies are not drawn
        for k, n in enumerate(self.names):
            d.qpos[self.qadr[n] : self.qadr[n] + 7] = [3.0 + 0.3 * k, 0.0, _HIDDEN_Z, 1, 0, 0, 0]
        for p in placements:
            m.geom_group[m.geom_bodyid == self.body[p.name]] = 0
            x, y, z, yaw = p.pose
            adr = self.qadr[p.name]
            d.qpos[adr : adr + 7] = [x, y, z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            if p.tint is not None:
                geoms = np.flatnonzero(m.geom_bodyid == self.body[p.name])
                m.geom_rgba[geoms] = [q.rgba for q in recolour(SPECS[p.kind], p.tint).parts]
        self._arm(rng)
        self._look(rng)
        mujoco.mj_forward(m, d)
        camera = Camera.from_model(m)
        self.renderer.update_scene(d, camera="policy_cam")
        image = self.renderer.render().copy()
        area = self._areas()
        objects = []
        order = sorted(placements, key=lambda p: SPECS[p.kind].role != "object")
        for p in order:  # objects first, then supports
            pos = d.xpos[self.body[p.name]].copy()
            uv = camera.project(pos)[0]
            inside = bool(np.all((uv >= 0) & (uv < FRAME)))
            pixel = to_pixels(uv) if inside else (-1, -1)
            objects.append(
                SceneObject(
                    p.name,
                    p.kind,
                    p.tint or KINDS[p.kind].colour,
                    tuple(float(v) for v in pos),
                    (int(pixel[0]), int(pixel[1])),
                    int(area[self.names.index(p.name)]),
                    p.support,
                )
            )
        return Scene(int(seed), image, objects, camera)

    def _arm(self, rng: np.random.Generator) -> None:
        """A random reachable tool pose above the table, the fingers at a random opening."""
        target = np.array([rng.uniform(0.16, 0.44), rng.uniform(-0.2, 0.2), rng.uniform(0.1, 0.28)])
        rpy = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-1.2, 1.2)]
        q, _ = self.kin.solve(target, tool_mat(rpy), HOME_Q)
        self.data.qpos[self.arm_q] = q
        slide = rng.uniform(*FINGER_RANGE)
        self.data.qpos[self.fingers[0]], self.data.qpos[self.fingers[1]] = slide, -slide

    def _look(self, rng: np.random.Generator) -> None:
        """Jitter the camera pose, the lights and the table colour around their defaults."""
        m = self.model
        pos, quat = self.base_cam
        m.cam_pos[self.cam_id] = pos + np.clip(rng.normal(0, 0.012, 3), -0.025, 0.025)
        axis = rng.normal(size=3)
        angle = math.radians(float(np.clip(rng.normal(0, 1.5), -3.0, 3.0)))
        turn = np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis / np.linalg.norm(axis)]
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, turn, quat)
        m.cam_quat[self.cam_id] = out
        diffuse, direction = self.base_light
        m.light_diffuse[:] = diffuse * rng.uniform(0.7, 1.3, (len(diffuse), 1))
        dirs = direction + rng.normal(0, 0.25, direction.shape)
        m.light_dir[:] = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        m.vis.headlight.ambient[:] = rng.uniform(0.2, 0.4)
        base = np.array([float(v) for v in TABLE_RGBA.split()[:3]])
        table = np.clip(base * rng.uniform(0.8, 1.15) + rng.normal(0, 0.05, 3), 0, 1)
        m.geom_rgba[self.table, :3] = table

    def _areas(self) -> np.ndarray:
        """``(instances,)`` render pixels each body covers."""
        ids = geom_ids(self.renderer)
        geom = ids[ids >= 0]
        owner = self.geom_owner[geom]
        return np.bincount(owner[owner >= 0], minlength=len(self.names))
