"""MuJoCo geoms to meshcat geometry: shapes, colours and local poses from a compiled ``MjModel``.

Every shape comes out in the geom's own frame with MuJoCo's conventions (z is the axis
of cylinders and capsules, sizes are half-extents); the three.js differences (cylinders
along y, no capsule or plane primitive) are absorbed here, so a caller only places
each geom at ``geom_pos``/``geom_quat`` inside its body.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import meshcat.geometry as g
import meshcat.transformations as tf
import mujoco
import numpy as np

#: geom groups drawn by default, as MuJoCo's own viewer does; collision-only geoms usually live
#: in group 3
DEFAULT_GROUPS = (0, 1, 2)

#: edge length (m) given to an infinite plane (MJCF size 0)
INFINITE_PLANE_EXTENT = 4.0

_PLANE_THICKNESS = 0.002  # m; the slab hangs below z = 0 so its top face is the plane
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
_Y_TO_Z = tf.rotation_matrix(np.pi / 2, [1, 0, 0])  # three.js cylinder axis y -> MuJoCo z


class _Posed(g.Geometry):
    """A meshcat geometry with an extra fixed transform (4x4) applied before its intrinsic one."""

    def __init__(self, inner: g.Geometry, matrix: np.ndarray):
        super().__init__()
        self.inner = inner
        self.uuid = inner.uuid
        self.matrix = np.asarray(matrix, dtype=float)

    def lower(self, object_data):
        return self.inner.lower(object_data)

    def intrinsic_transform(self):
        return self.matrix @ self.inner.intrinsic_transform()


@dataclass
class GeomSpec:
    """One drawable geom: name, owning body, pose in the body frame (4x4), parts and material."""

    geom_id: int
    name: str
    body_id: int
    local: np.ndarray  # 4x4, geom frame in its body frame
    parts: list[tuple[str, g.Geometry]]  # (part name, geometry already in the geom frame)
    color: int  # 0xRRGGBB
    opacity: float  # 0..1

    def material(self) -> g.MeshPhongMaterial:
        return g.MeshPhongMaterial(
            color=self.color, opacity=self.opacity, transparent=self.opacity < 1.0
        )


def rgba_to_color(rgba) -> tuple[int, float]:
    """``[r, g, b, a]`` in 0..1 to (0xRRGGBB int, opacity)."""
    rgba = np.clip(np.asarray(rgba, dtype=float), 0.0, 1.0)
    r, g_, b = (int(round(c * 255)) for c in rgba[:3])
    return (r << 16) | (g_ << 8) | b, float(rgba[3])


def pose_matrix(pos, quat_wxyz) -> np.ndarray:
    """A 4x4 homogeneous transform from a position (3,) and a wxyz quaternion (4,)."""
    T = tf.quaternion_matrix(np.asarray(quat_wxyz, dtype=float))
    T[:3, 3] = pos
    return T


def geom_rgba(model: mujoco.MjModel, gid: int) -> np.ndarray:
    """The colour MuJoCo draws: the material's when the geom keeps the default rgba."""
    rgba = model.geom_rgba[gid]
    matid = model.geom_matid[gid]
    if matid >= 0 and np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        return model.mat_rgba[matid].copy()
    return rgba.copy()


def geom_parts(model: mujoco.MjModel, gid: int) -> list[tuple[str, g.Geometry]] | None:
    """meshcat geometry for geom ``gid`` in its own frame, or None (with a warning) for
    unsupported types."""
    kind = model.geom_type[gid]
    size = model.geom_size[gid]
    T = mujoco.mjtGeom
    if kind == T.mjGEOM_BOX:
        return [("shape", g.Box(2 * size))]
    if kind == T.mjGEOM_SPHERE:
        return [("shape", g.Sphere(float(size[0])))]
    if kind == T.mjGEOM_ELLIPSOID:
        return [("shape", g.Ellipsoid(size[:3].copy()))]
    if kind == T.mjGEOM_CYLINDER:
        return [
            ("shape", _Posed(g.Cylinder(height=2 * float(size[1]), radius=float(size[0])), _Y_TO_Z))
        ]
    if kind == T.mjGEOM_CAPSULE:
        radius, half = float(size[0]), float(size[1])
        return [
            ("cylinder", _Posed(g.Cylinder(height=2 * half, radius=radius), _Y_TO_Z)),
            ("cap_top", _Posed(g.Sphere(radius), tf.translation_matrix([0, 0, half]))),
            ("cap_bottom", _Posed(g.Sphere(radius), tf.translation_matrix([0, 0, -half]))),
        ]
    if kind == T.mjGEOM_PLANE:
        half_x = size[0] if size[0] > 0 else INFINITE_PLANE_EXTENT / 2
        half_y = size[1] if size[1] > 0 else INFINITE_PLANE_EXTENT / 2
        slab = g.Box([2 * half_x, 2 * half_y, _PLANE_THICKNESS])
        return [("shape", _Posed(slab, tf.translation_matrix([0, 0, -_PLANE_THICKNESS / 2])))]
    if kind == T.mjGEOM_MESH:
        return [("shape", _mesh_geometry(model, int(model.geom_dataid[gid])))]
    if kind == T.mjGEOM_HFIELD:
        return [("shape", _hfield_geometry(model, int(model.geom_dataid[gid])))]
    warnings.warn(
        f"geom {gid} ({_name(model, mujoco.mjtObj.mjOBJ_GEOM, gid, 'geom')!r}) has type "
        f"{mujoco.mjtGeom(kind).name}, which the meshcat view does not draw; skipped",
        stacklevel=3,
    )
    return None


def _mesh_geometry(model: mujoco.MjModel, mesh_id: int) -> g.TriangularMeshGeometry:
    """The compiled mesh: vertices are already centred in the geom frame (geom_pos absorbs the
    offset)."""
    v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
    f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
    return g.TriangularMeshGeometry(model.mesh_vert[v0 : v0 + nv], model.mesh_face[f0 : f0 + nf])


def _hfield_geometry(model: mujoco.MjModel, hid: int) -> g.TriangularMeshGeometry:
    """The height-field surface as a triangle mesh (its base box is not drawn)."""
    nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
    rx, ry, top, _ = model.hfield_size[hid]
    adr = model.hfield_adr[hid]
    heights = model.hfield_data[adr : adr + nrow * ncol].reshape(nrow, ncol) * top
    ys, xs = np.meshgrid(np.linspace(-ry, ry, nrow), np.linspace(-rx, rx, ncol), indexing="ij")
    vertices = np.stack([xs, ys, heights], axis=-1).reshape(-1, 3)
    idx = np.arange(nrow * ncol).reshape(nrow, ncol)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )
    return g.TriangularMeshGeometry(vertices, faces)


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, idx: int, prefix: str) -> str:
    """The element's name with '/' replaced (meshcat paths), or ``<prefix><idx>`` when unnamed."""
    name = mujoco.mj_id2name(model, obj, idx)
    return name.replace("/", "_") if name else f"{prefix}{idx}"


def node_names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int, prefix: str) -> list[str]:
    """Unique meshcat node names for ``count`` elements of one kind (duplicates get their index
    appended)."""
    names = [_name(model, obj, i, prefix) for i in range(count)]
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
    return [n if seen[n] == 1 else f"{n}_{i}" for i, n in enumerate(names)]


def visible_geoms(model: mujoco.MjModel, groups=DEFAULT_GROUPS) -> list[GeomSpec]:
    """Every geom in one of ``groups`` with nonzero alpha, converted; unsupported types are
    skipped with a warning."""
    groups = tuple(int(x) for x in groups)
    if any(x < 0 or x >= mujoco.mjNGROUP for x in groups):
        raise ValueError(f"groups {groups}: geom groups run from 0 to {mujoco.mjNGROUP - 1}")
    names = node_names(model, mujoco.mjtObj.mjOBJ_GEOM, model.ngeom, "geom")
    specs = []
    for gid in range(model.ngeom):
        rgba = geom_rgba(model, gid)
        if model.geom_group[gid] not in groups or rgba[3] <= 0:
            continue
        parts = geom_parts(model, gid)
        if parts is None:
            continue
        color, opacity = rgba_to_color(rgba)
        specs.append(
            GeomSpec(
                geom_id=gid,
                name=names[gid],
                body_id=int(model.geom_bodyid[gid]),
                local=pose_matrix(model.geom_pos[gid], model.geom_quat[gid]),
                parts=parts,
                color=color,
                opacity=opacity,
            )
        )
    return specs
