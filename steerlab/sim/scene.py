"""The tabletop scene: MJCF assembly (table, arm, camera, objects) and seeded layouts.

`build_model` turns a list of `Instance` (a unique name + a catalogue entry) into a
compiled MuJoCo model: the WidowX from ``steerlab/assets/widowx250.xml`` at the table
origin, the Bridge over-the-shoulder camera ``policy_cam``, every instance as a free
body, and optionally a pedestal (a mocap box) for the raised-target split. A `Layout`
says where everything starts; `place_on_table` samples non-overlapping poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from steerlab.sim.camera import Camera
from steerlab.sim.catalog import ObjectSpec, Part
from steerlab.sim.kinematics import arm_xml_path

#: where object centres may be placed (base frame, m)
WORKSPACE_X = (0.20, 0.42)
WORKSPACE_Y = (-0.15, 0.20)
START_EE = (0.30, 0.0, 0.15)
PEDESTAL_HEIGHT = 0.08  # m; higher than every training support surface
PEDESTAL_HALF = 0.055  # half-extent of the pedestal's square top (m)
#: Bridge-dataset camera pose (facts §3) with the C920's 640x480 intrinsics (fx = fy = 623.588
#: px: fovy 42.1 deg, hfov 54.3 deg). Rendered into a square image this reproduces Bridge's
#: resize of 640x480 frames to 256x256.
CAMERA = dict(
    pos="0 -0.16 0.336",
    xyaxes="0.4472 -0.8944 0 0.5963 0.2981 0.7454",
    sensorsize="0.0064 0.0048",
    focalpixel="623.588 623.588",
    resolution="640 480",
)
TABLE_RGBA = "0.6 0.48 0.36 1"


@dataclass(frozen=True)
class Instance:
    """One body in the scene: ``name`` is unique in the scene (e.g. "plate_left")."""

    name: str
    spec: ObjectSpec


@dataclass
class Layout:
    """Initial poses: ``poses[name] = (x, y, z, yaw)`` of each instance's body origin (m, rad).

    ``pedestal`` is (x, y) of the raised-target pedestal or None; ``start`` the EE start
    position (m).
    """

    poses: dict[str, tuple[float, float, float, float]]
    pedestal: tuple[float, float] | None = None
    start: tuple[float, float, float] = START_EE


def _part_xml(name: str, p: Part, mass: float) -> str:
    size = " ".join(f"{v:.5g}" for v in p.size)
    pos = " ".join(f"{v:.5g}" for v in p.pos)
    rgba = " ".join(f"{v:.3g}" for v in p.rgba)
    # a capsule / cylinder points along its local z: turn it onto the requested axis, then yaw
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    axis = {"x": (c, s, 0.0), "y": (-s, c, 0.0), "z": (0.0, 0.0, 1.0)}[p.axis]
    orient = (
        f'zaxis="{axis[0]:.6g} {axis[1]:.6g} {axis[2]:.6g}"'
        if p.kind in ("capsule", "cylinder")
        else (f'euler="0 0 {p.yaw:.6g}"' if p.yaw else "")
    )
    return (
        f'<geom name="{name}" type="{p.kind}" size="{size}" pos="{pos}" {orient} rgba="{rgba}" '
        f'mass="{mass:.6g}" class="obj"/>'
    )


def _volume(p: Part) -> float:
    if p.kind == "box":
        return 8 * p.size[0] * p.size[1] * p.size[2]
    if p.kind == "sphere":
        return 4 / 3 * math.pi * p.size[0] ** 3
    if p.kind == "cylinder":
        return math.pi * p.size[0] ** 2 * 2 * p.size[1]
    return math.pi * p.size[0] ** 2 * 2 * p.size[1] + 4 / 3 * math.pi * p.size[0] ** 3


def body_xml(inst: Instance) -> str:
    """A free body whose geoms are the spec's parts; mass shared out by volume."""
    parts = inst.spec.parts
    vols = [_volume(p) for p in parts]
    geoms = "\n      ".join(
        _part_xml(f"{inst.name}/{k}", p, inst.spec.mass * v / sum(vols))
        for k, (p, v) in enumerate(zip(parts, vols))
    )
    z = inst.spec.half_extents[2]
    return (
        f'<body name="{inst.name}" pos="0.3 0 {z:.4f}">\n      <freejoint '
        f'name="{inst.name}"/>\n      {geoms}\n    </body>'
    )


def scene_xml(instances: list[Instance], pedestal: bool = False) -> str:
    """The scene's MJCF text (it includes ``widowx250.xml``)."""
    names = [i.name for i in instances]
    if len(set(names)) != len(names):
        raise ValueError(f"scene instance names must be unique, got {names}")
    bodies = "\n    ".join(body_xml(i) for i in instances)
    ped = ""
    if pedestal:
        h = PEDESTAL_HEIGHT / 2
        ped = (
            f'<body name="pedestal" mocap="true" pos="0.3 0 {h}">'
            f'<geom name="pedestal" type="box" size="{PEDESTAL_HALF} {PEDESTAL_HALF} {h}" '
            'rgba="0.5 0.52 0.58 1" class="obj"/></body>'
        )
    cam = " ".join(f'{k}="{v}"' for k, v in CAMERA.items())
    return f"""<mujoco model="steerlab_scene">
  <include file="widowx250.xml"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="640"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
  </visual>
  <default>
    <default class="obj">
      <geom contype="1" conaffinity="3" condim="6" friction="1 0.01 0.0005" solref="0.01 1"/>
    </default>
  </default>
  <worldbody>
    <light name="top" directional="true" pos="0 0 1.5" dir="0 0 -1" diffuse="0.55 0.55 0.55"
           specular="0 0 0" castshadow="false"/>
    <light name="side" directional="true" pos="0 0 1.5" dir="-1 -0.5 -1" diffuse="0.25 0.25 0.25"
           specular="0 0 0" castshadow="false"/>
    <geom name="table" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" rgba="{TABLE_RGBA}"
          class="obj"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" rgba="0.3 0.3 0.32 1"
          contype="0" conaffinity="0"/>
    <camera name="policy_cam" {cam}/>
    {ped}
    {bodies}
  </worldbody>
</mujoco>
"""


def build_model(instances: list[Instance], pedestal: bool = False) -> mujoco.MjModel:
    """Compile the scene for these instances (the arm MJCF is passed in as an asset)."""
    arm = Path(arm_xml_path()).read_bytes()
    return mujoco.MjModel.from_xml_string(
        scene_xml(instances, pedestal), assets={"widowx250.xml": arm}
    )


def policy_camera() -> Camera:
    """The fixed policy camera every scene has (what `SteerEnv.camera` reads), without building an
    env."""
    return Camera.from_model(build_model([]))


def _obb_overlap(a, b, margin: float) -> bool:
    """Do two yawed rectangles ``(cx, cy, hx, hy, yaw)`` come within ``margin`` of each other?"""
    axes = []
    for _, _, _, _, yaw in (a, b):
        c, s = math.cos(yaw), math.sin(yaw)
        axes += [(c, s), (-s, c)]
    d = (b[0] - a[0], b[1] - a[1])
    for ax in axes:
        ra = sum(h * abs(ax[0] * u + ax[1] * v) for h, (u, v) in zip(a[2:4], _frame(a[4])))
        rb = sum(h * abs(ax[0] * u + ax[1] * v) for h, (u, v) in zip(b[2:4], _frame(b[4])))
        if abs(d[0] * ax[0] + d[1] * ax[1]) > ra + rb + margin:
            return False
    return True


def _frame(yaw: float):
    c, s = math.cos(yaw), math.sin(yaw)
    return (c, s), (-s, c)


def place_on_table(
    items: list[tuple[str, ObjectSpec]],
    rng: np.random.Generator,
    occupied: list[tuple[float, float, float, float, float]] | None = None,
    region: tuple[tuple[float, float], tuple[float, float]] = (WORKSPACE_X, WORKSPACE_Y),
    margin: float = 0.03,
    tries: int = 400,
) -> dict[str, tuple[float, float, float, float]]:
    """Sample (x, y, z, yaw) for each item, resting on the table, at least ``margin`` apart.

    ``occupied`` lists rectangles ``(cx, cy, hx, hy, yaw)`` already taken. Round targets
    get yaw 0. Raises `RuntimeError` if no layout is found in ``tries`` attempts per item.
    """
    taken = list(occupied or [])
    poses: dict[str, tuple[float, float, float, float]] = {}
    (x0, x1), (y0, y1) = region
    for name, spec in items:
        hx, hy, hz = spec.half_extents
        for _ in range(tries):
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            yaw = 0.0 if spec.footprint[0] == "disc" else float(rng.uniform(-math.pi, math.pi))
            box = (x, y, hx, hy, yaw)
            if not any(_obb_overlap(box, t, margin) for t in taken):
                taken.append(box)
                poses[name] = (float(x), float(y), float(hz + 0.001), yaw)
                break
        else:
            raise RuntimeError(
                f"could not place {name!r} on the table without overlap after {tries} tries"
            )
    return poses


def footprint_box(spec: ObjectSpec, pose) -> tuple[float, float, float, float, float]:
    """The rectangle ``(cx, cy, hx, hy, yaw)`` an instance covers at ``pose``."""
    hx, hy, _ = spec.half_extents
    return (pose[0], pose[1], hx, hy, pose[3])
