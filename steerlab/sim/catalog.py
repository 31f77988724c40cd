"""The object catalogue: graspable objects and targets built from MuJoCo primitives.

Every entry is an `ObjectSpec`. Its ``parts`` (boxes, capsules, cylinders, spheres) are
laid out in the object's body frame, whose origin is the centre of the object's
bounding box; the long axis is local x and the grip closes across local y, so a
gripper yaw equal to the object's yaw (mod pi) grasps it. Graspable objects are
34–50 mm across the grip (the WidowX fingers open 30–74 mm). Targets carry a
``footprint`` (disc radius or box half-extents) and a ``surface`` height (where things
rest, relative to the body origin) used by the success predicates. A *colour variant*
("green_spoon") is a graspable entry painted one of `COLOURS`, for the challenge split.

`WEB_OBJECTS` are kinds that exist only in the VLM's web corpus (`steerlab.vlm.corpus`): no
robot task can name one (`get_spec` does not know them), so the robot demonstrations keep to
`TRAIN_OBJECTS` and `TARGETS`, and the held-out kinds are known from the corpus alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

Rgba = tuple[float, float, float, float]

#: colour words a scene may paint objects with: only those that already name training
#: objects ("green block", "yellow block"), so no instruction needs a word training lacks
COLOURS: dict[str, Rgba] = {"green": (0.1, 0.75, 0.2, 1.0), "yellow": (1.0, 0.88, 0.0, 1.0)}
ACCENT_SHADE = 0.6  # an accent part (leaves, a spoon's bowl) is the colour darkened by this factor


@dataclass(frozen=True)
class Part:
    """One primitive geom of an object, in the object's body frame (metres, radians).

    ``kind`` is a MuJoCo geom type (box, capsule, cylinder, sphere); ``size`` uses
    MuJoCo's convention (half-extents / radius, half-length); ``axis`` is the local
    axis ("x", "y" or "z") along which a capsule or cylinder points; ``yaw`` rotates the
    part about local z after that.
    """

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    rgba: Rgba
    axis: str = "z"
    yaw: float = 0.0

    def half_extents(self) -> tuple[float, float, float]:
        """Half-extents (m) of this part's axis-aligned bounding box in the body frame."""
        if self.kind == "box":
            h = list(self.size)
        elif self.kind == "sphere":
            h = [self.size[0]] * 3
        else:  # capsule or cylinder along self.axis
            r, hl = self.size[0], self.size[1] + (self.size[0] if self.kind == "capsule" else 0.0)
            h = [r, r, r]
            h["xyz".index(self.axis)] = hl
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        return (c * h[0] + s * h[1], s * h[0] + c * h[1], h[2])


@dataclass(frozen=True)
class ObjectSpec:
    """A catalogue entry. ``sizes`` are the shape's parameters in metres (see `_BUILDERS`)."""

    name: str
    role: str  # "object" (graspable) or "target"
    shape: str
    sizes: tuple[float, ...]
    rgba: Rgba
    mass: float  # kg
    held_out: bool = False
    category: str = "toy"  # "food", "toy", "tool" or "container"
    accent: Rgba | None = None

    def __post_init__(self):
        if self.role not in ("object", "target"):
            raise ValueError(
                f"ObjectSpec {self.name!r}: role must be 'object' or 'target', got {self.role!r}"
            )
        if self.shape not in _BUILDERS:
            raise ValueError(
                f"ObjectSpec {self.name!r}: unknown shape {self.shape!r}; valid: "
                f"{sorted(_BUILDERS)}"
            )

    @property
    def label(self) -> str:
        """The name as written in command text ("green block")."""
        return self.name.replace("_", " ")

    @property
    def parts(self) -> tuple[Part, ...]:
        return _BUILDERS[self.shape](self)[0]

    @property
    def grasp_point(self) -> tuple[float, float, float]:
        """Where the fingers should close, in the body frame."""
        return _BUILDERS[self.shape](self)[1]

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half-extents of the bounding box of all parts, body frame (m)."""
        hi = [0.0, 0.0, 0.0]
        for p in self.parts:
            h = p.half_extents()
            for i in range(3):
                hi[i] = max(hi[i], abs(p.pos[i]) + h[i])
        return (hi[0], hi[1], hi[2])

    @property
    def radius(self) -> float:
        """Radius of the xy footprint circle (m), used to keep layouts apart."""
        hx, hy, _ = self.half_extents
        return math.hypot(hx, hy)

    @property
    def footprint(self) -> tuple[str, tuple[float, ...]]:
        """("disc", (r,)) or ("box", (hx, hy)): the area something must rest within."""
        if self.shape in ("plate", "bowl", "pot"):
            return "disc", (self.sizes[0] - (self.sizes[2] if self.shape != "plate" else 0.0),)
        hx, hy, _ = self.half_extents
        return "box", (hx, hy)

    @property
    def surface(self) -> float:
        """Height of the support surface above the body origin (m): floor top or top face."""
        if self.shape in ("plate", "bowl", "pot"):
            return -self.half_extents[2] + 2 * _FLOOR
        return self.half_extents[2]

    @property
    def wall_top(self) -> float:
        """Highest point above the body origin (m): what a carried object must clear."""
        return self.half_extents[2]


_FLOOR = 0.004  # half-thickness of plate / container floors (m)


def _rod(s: ObjectSpec):
    """sizes = (radius, half_length, accent_length): a capsule along x, an accent cylinder at +x."""
    r, hl, al = s.sizes
    parts = [Part("capsule", (r, hl), (-al / 2, 0.0, 0.0), s.rgba, axis="x")]
    if al > 0:
        parts.append(
            Part(
                "cylinder",
                (0.55 * r, al / 2),
                (hl + r - 0.003, 0.0, 0.0),
                s.accent or s.rgba,
                axis="x",
            )
        )
    return tuple(parts), (-al / 2, 0.0, 0.0)


def _block(s: ObjectSpec):
    """sizes = (half_x, half_y, half_z)."""
    return (Part("box", tuple(s.sizes), (0.0, 0.0, 0.0), s.rgba),), (0.0, 0.0, 0.0)


def _sphere(s: ObjectSpec):
    """sizes = (radius,)."""
    return (Part("sphere", (s.sizes[0],), (0.0, 0.0, 0.0), s.rgba),), (0.0, 0.0, 0.0)


def _banana(s: ObjectSpec):
    """sizes = (radius, segment_half_length, bend): three capsules along a shallow arc."""
    r, hl, bend = s.sizes
    dx, dy = hl * (1 + math.cos(bend)), hl * math.sin(bend)
    parts = (
        Part("capsule", (r, hl), (-dx, -dy / 2, 0.0), s.rgba, axis="x", yaw=bend),
        Part("capsule", (r, hl), (0.0, dy / 2, 0.0), s.rgba, axis="x"),
        Part("capsule", (r, hl), (dx, -dy / 2, 0.0), s.rgba, axis="x", yaw=-bend),
    )
    return parts, (0.0, dy / 2, 0.0)


def _mushroom(s: ObjectSpec):
    """sizes = (stem_radius, stem_half_height, cap_radius, cap_half_height)."""
    sr, sh, cr, ch = s.sizes
    total = sh + ch
    parts = (
        Part("cylinder", (sr, sh), (0.0, 0.0, -total + sh), s.accent or s.rgba),
        Part("cylinder", (cr, ch), (0.0, 0.0, total - ch), s.rgba),
    )
    return parts, (0.0, 0.0, total - ch)


def _handled(s: ObjectSpec):
    """sizes = (handle_hx, handle_hy, handle_hz, head_kind_code, head_a, head_b, head_c).

    A box handle along x with a head at +x: code 0 = cylinder (r=a, half-height b, a
    spoon's bowl), 1 = box (a, b, c half-extents, a hammer or toothbrush head), 2 = a
    capsule shaft (r=a) with a disc head (screw).
    """
    hx, hy, hz, code, a, b, c = s.sizes
    head = s.accent or s.rgba
    if code == 0:
        hz_all = max(hz, b)
        parts = (
            Part("box", (hx, hy, hz), (-a, 0.0, -hz_all + hz), s.rgba),
            Part("cylinder", (a, b), (hx, 0.0, -hz_all + b), head),
        )
        return parts, (-a, 0.0, -hz_all + hz)
    if code == 1:
        hz_all = max(hz, c)
        parts = (
            Part("box", (hx, hy, hz), (-a, 0.0, -hz_all + hz), s.rgba),
            Part("box", (a, b, c), (hx, 0.0, -hz_all + c), head),
        )
        return parts, (-a, 0.0, -hz_all + hz)
    parts = (
        Part("capsule", (hy, hx), (-b, 0.0, 0.0), s.rgba, axis="x"),
        Part("cylinder", (a, b), (hx + hy, 0.0, 0.0), head, axis="x"),
    )
    return parts, (-b, 0.0, 0.0)


def _dish(s: ObjectSpec):
    """sizes = (outer_radius, wall_half_height, wall_half_thickness): floor disc + ring of walls."""
    r, wh, wt = s.sizes
    total = _FLOOR + wh
    parts = [Part("cylinder", (r, _FLOOR), (0.0, 0.0, -total + _FLOOR), s.rgba)]
    n = 16
    seg = 2 * (r - wt) * math.tan(math.pi / n) + 0.002  # a closed ring
    for k in range(n):
        a = 2 * math.pi * k / n
        parts.append(
            Part(
                "box",
                (wt, seg / 2, wh),
                ((r - wt) * math.cos(a), (r - wt) * math.sin(a), total - wh),
                s.accent or s.rgba,
                yaw=a,
            )
        )
    if s.shape == "pot":  # two handles on the sides
        for sign in (1, -1):
            parts.append(
                Part(
                    "box",
                    (0.008, 0.02, 0.005),
                    (sign * (r + 0.008), 0.0, total - 0.008),
                    s.accent or s.rgba,
                )
            )
    return tuple(parts), (0.0, 0.0, 0.0)


def _slab(s: ObjectSpec):
    """sizes = (half_x, half_y, half_z): a flat box (towel)."""
    return (Part("box", tuple(s.sizes), (0.0, 0.0, 0.0), s.rgba),), (0.0, 0.0, 0.0)


def _centred(parts: list[Part]) -> tuple[Part, ...]:
    """``parts`` shifted so that the centre of their bounding box is the body origin."""
    lo = [min(p.pos[i] - p.half_extents()[i] for p in parts) for i in range(3)]
    hi = [max(p.pos[i] + p.half_extents()[i] for p in parts) for i in range(3)]
    c = [(a + b) / 2 for a, b in zip(lo, hi)]
    return tuple(replace(p, pos=tuple(p.pos[i] - c[i] for i in range(3))) for p in parts)


def _upright(s: ObjectSpec):
    """sizes = (radius, body_half_height, lid_half_height): a standing cylinder, an accent lid."""
    r, hh, lid = s.sizes
    parts = [Part("cylinder", (r, hh), (0.0, 0.0, 0.0), s.rgba)]
    if lid > 0:
        parts.append(Part("cylinder", (1.04 * r, lid), (0.0, 0.0, hh + lid), s.accent or s.rgba))
    return _centred(parts), (0.0, 0.0, 0.0)


def _bottle(s: ObjectSpec):
    """sizes = (radius, body_half_height, neck_radius, neck_half_height): body, accent neck."""
    r, hh, nr, nh = s.sizes
    parts = [
        Part("cylinder", (r, hh), (0.0, 0.0, 0.0), s.rgba),
        Part("cylinder", (nr, nh), (0.0, 0.0, hh + nh), s.accent or s.rgba),
    ]
    return _centred(parts), (0.0, 0.0, 0.0)


def _cup(s: ObjectSpec):
    """sizes as a bowl's (outer_radius, wall_half_height, wall_half_thickness), one handle at +x."""
    parts, _ = _dish(s)
    r, wh, _ = s.sizes
    handle = Part("box", (0.006, 0.005, 0.7 * wh), (r + 0.005, 0.0, _FLOOR), s.accent or s.rgba)
    return _centred([*parts, handle]), (0.0, 0.0, 0.0)


def _ring(s: ObjectSpec):
    """sizes = (ring_radius, tube_radius): twelve capsules round a circle, lying flat."""
    R, t = s.sizes
    n = 12
    half = R * math.tan(math.pi / n)
    parts = [
        Part(
            "capsule",
            (t, half),
            (R * math.cos(2 * math.pi * k / n), R * math.sin(2 * math.pi * k / n), 0.0),
            s.rgba,
            axis="y",
            yaw=2 * math.pi * k / n,
        )
        for k in range(n)
    ]
    return tuple(parts), (R, 0.0, 0.0)


def _duck(s: ObjectSpec):
    """sizes = (body_radius,): a body sphere, a head sphere ahead and above, an accent beak."""
    (r,) = s.sizes
    parts = [
        Part("sphere", (r,), (0.0, 0.0, 0.0), s.rgba),
        Part("sphere", (0.55 * r,), (0.65 * r, 0.0, 0.85 * r), s.rgba),
        Part("box", (0.3 * r, 0.2 * r, 0.1 * r), (1.25 * r, 0.0, 0.8 * r), s.accent or s.rgba),
    ]
    return _centred(parts), (0.0, 0.0, 0.0)


def _car(s: ObjectSpec):
    """sizes = (half_x, half_y, half_z): a body box on four black wheels, an accent cabin."""
    hx, hy, hz = s.sizes
    w = 0.45 * hz  # wheel radius
    tyre = (0.08, 0.08, 0.08, 1.0)
    parts = [
        Part("box", (hx, hy, 0.3 * hz), (0.0, 0.0, 0.0), s.rgba),
        Part(
            "box", (0.55 * hx, 0.9 * hy, 0.25 * hz), (-0.1 * hx, 0.0, 0.55 * hz), s.accent or s.rgba
        ),
    ]
    for x in (-0.6 * hx, 0.6 * hx):
        for y in (-hy, hy):
            parts.append(Part("cylinder", (w, 0.15 * hy), (x, y, -0.3 * hz), tyre, axis="y"))
    return _centred(parts), (0.0, 0.0, 0.0)


_BUILDERS = {
    "rod": _rod,
    "block": _block,
    "sphere": _sphere,
    "banana": _banana,
    "mushroom": _mushroom,
    "handled": _handled,
    "plate": _dish,
    "bowl": _dish,
    "pot": _dish,
    "slab": _slab,
    "upright": _upright,
    "bottle": _bottle,
    "cup": _cup,
    "ring": _ring,
    "duck": _duck,
    "car": _car,
}

_GREEN_LEAF = (0.15, 0.55, 0.15, 1.0)

TRAIN_OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec(
        "carrot",
        "object",
        "rod",
        (0.018, 0.034, 0.014),
        (1.0, 0.45, 0.05, 1),
        0.040,
        category="food",
        accent=_GREEN_LEAF,
    ),
    ObjectSpec(
        "spoon",
        "object",
        "handled",
        (0.037, 0.017, 0.009, 0, 0.024, 0.009, 0.0),
        (0.75, 0.75, 0.8, 1),
        0.035,
        category="toy",
    ),
    ObjectSpec(
        "mushroom",
        "object",
        "mushroom",
        (0.012, 0.012, 0.024, 0.010),
        (0.55, 0.33, 0.18, 1),
        0.030,
        category="food",
        accent=(0.93, 0.88, 0.75, 1),
    ),
    ObjectSpec(
        "eggplant",
        "object",
        "rod",
        (0.021, 0.026, 0.012),
        (0.38, 0.1, 0.5, 1),
        0.050,
        category="food",
        accent=_GREEN_LEAF,
    ),
    ObjectSpec(
        "corn",
        "object",
        "rod",
        (0.019, 0.030, 0.016),
        (0.96, 0.74, 0.12, 1),
        0.045,
        category="food",
        accent=(0.6, 0.8, 0.4, 1),
    ),
    ObjectSpec(
        "banana",
        "object",
        "banana",
        (0.017, 0.016, 0.35),
        (0.98, 0.95, 0.45, 1),
        0.040,
        category="food",
    ),
    ObjectSpec(
        "green_block",
        "object",
        "block",
        (0.018, 0.018, 0.018),
        COLOURS["green"],
        0.040,
        category="toy",
    ),
    ObjectSpec(
        "yellow_block",
        "object",
        "block",
        (0.020, 0.020, 0.020),
        COLOURS["yellow"],
        0.050,
        category="toy",
    ),
)

TARGETS: tuple[ObjectSpec, ...] = (
    ObjectSpec(
        "plate",
        "target",
        "plate",
        (0.065, 0.003, 0.003),
        (0.95, 0.95, 0.92, 1),
        0.15,
        category="container",
        accent=(0.8, 0.8, 0.75, 1),
    ),
    ObjectSpec(
        "bowl",
        "target",
        "bowl",
        (0.075, 0.017, 0.003),
        (0.45, 0.75, 0.95, 1),
        0.20,
        category="container",
    ),
    ObjectSpec(
        "pot",
        "target",
        "pot",
        (0.078, 0.024, 0.003),
        (0.3, 0.3, 0.33, 1),
        0.40,
        category="container",
        accent=(0.2, 0.2, 0.22, 1),
    ),
    ObjectSpec(
        "towel",
        "target",
        "slab",
        (0.060, 0.060, 0.003),
        (0.2, 0.4, 0.9, 1),
        0.05,
        category="container",
    ),
)

HELD_OUT_OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec(
        "watermelon",
        "object",
        "sphere",
        (0.023,),
        (0.2, 0.6, 0.25, 1),
        0.050,
        held_out=True,
        category="food",
    ),
    ObjectSpec(
        "toothbrush",
        "object",
        "handled",
        (0.050, 0.017, 0.008, 1, 0.014, 0.018, 0.013),
        (0.9, 0.9, 0.95, 1),
        0.030,
        held_out=True,
        category="tool",
        accent=(0.2, 0.5, 0.95, 1),
    ),
    ObjectSpec(
        "screw",
        "object",
        "handled",
        (0.028, 0.018, 0.0, 2, 0.024, 0.006, 0.0),
        (0.6, 0.6, 0.62, 1),
        0.050,
        held_out=True,
        category="tool",
        accent=(0.45, 0.45, 0.5, 1),
    ),
    ObjectSpec(
        "hammer",
        "object",
        "handled",
        (0.045, 0.017, 0.012, 1, 0.016, 0.036, 0.018),
        (0.6, 0.4, 0.2, 1),
        0.055,
        held_out=True,
        category="tool",
        accent=(0.35, 0.35, 0.4, 1),
    ),
)


def _web(name, role, shape, sizes, rgba, mass, category, accent=None) -> ObjectSpec:
    return ObjectSpec(
        name, role, shape, sizes, (*rgba, 1.0), mass, category=category, accent=accent
    )


_SILVER, _BLACK = (0.72, 0.72, 0.76, 1.0), (0.1, 0.1, 0.1, 1.0)

#: kinds of the web corpus only (never in a robot task): food, toys, tools, containers
WEB_OBJECTS: tuple[ObjectSpec, ...] = (
    _web("apple", "object", "sphere", (0.021,), (0.8, 0.08, 0.08), 0.05, "food"),
    _web("orange", "object", "sphere", (0.024,), (1.0, 0.55, 0.0), 0.06, "food"),
    _web("lemon", "object", "rod", (0.017, 0.012, 0.0), (1.0, 0.95, 0.25), 0.04, "food"),
    _web("cucumber", "object", "rod", (0.015, 0.045, 0.0), (0.1, 0.38, 0.12), 0.05, "food"),
    _web("bread", "object", "rod", (0.021, 0.035, 0.0), (0.82, 0.58, 0.3), 0.05, "food"),
    _web("cookie", "object", "upright", (0.024, 0.004, 0.0), (0.62, 0.4, 0.2), 0.02, "food"),
    _web(
        "cupcake",
        "object",
        "mushroom",
        (0.017, 0.012, 0.022, 0.009),
        (1.0, 0.6, 0.8),
        0.03,
        "food",
        accent=(0.5, 0.3, 0.15, 1),
    ),
    _web("egg", "object", "sphere", (0.016,), (0.97, 0.95, 0.86), 0.03, "food"),
    _web("pepper", "object", "banana", (0.01, 0.014, 0.4), (0.85, 0.08, 0.05), 0.02, "food"),
    _web("donut", "object", "ring", (0.014, 0.008), (0.85, 0.55, 0.3), 0.03, "food"),
    _web("duck", "object", "duck", (0.02,), (1.0, 0.85, 0.1), 0.03, "toy", (1.0, 0.45, 0.0, 1)),
    _web("car", "object", "car", (0.04, 0.02, 0.025), (0.15, 0.3, 0.85), 0.06, "toy", _SILVER),
    _web("ball", "object", "sphere", (0.02,), (0.75, 0.95, 0.2), 0.03, "toy"),
    _web("die", "object", "block", (0.013, 0.013, 0.013), (0.96, 0.96, 0.96), 0.02, "toy"),
    _web("marker", "object", "rod", (0.008, 0.04, 0.012), (0.9, 0.1, 0.5), 0.02, "toy", _BLACK),
    _web(
        "knife",
        "object",
        "handled",
        (0.03, 0.01, 0.008, 1, 0.045, 0.012, 0.003),
        (0.1, 0.1, 0.1),
        0.04,
        "tool",
        _SILVER,
    ),
    _web(
        "screwdriver",
        "object",
        "rod",
        (0.012, 0.022, 0.045),
        (0.9, 0.15, 0.1),
        0.04,
        "tool",
        _SILVER,
    ),
    _web(
        "wrench",
        "object",
        "handled",
        (0.045, 0.009, 0.004, 1, 0.012, 0.02, 0.004),
        (0.5, 0.52, 0.56),
        0.06,
        "tool",
    ),
    _web(
        "key",
        "object",
        "handled",
        (0.02, 0.005, 0.002, 0, 0.013, 0.002, 0.0),
        (0.85, 0.7, 0.2),
        0.01,
        "tool",
    ),
    _web("tape", "object", "ring", (0.022, 0.01), (0.55, 0.5, 0.45), 0.04, "tool"),
    _web(
        "battery",
        "object",
        "rod",
        (0.011, 0.02, 0.006),
        (0.12, 0.12, 0.12),
        0.02,
        "tool",
        (0.8, 0.5, 0.15, 1),
    ),
    _web(
        "mug",
        "object",
        "cup",
        (0.03, 0.03, 0.003),
        (0.8, 0.15, 0.15),
        0.2,
        "container",
    ),
    _web(
        "can",
        "object",
        "upright",
        (0.02, 0.045, 0.004),
        (0.85, 0.1, 0.1),
        0.05,
        "container",
        _SILVER,
    ),
    _web(
        "bottle",
        "object",
        "bottle",
        (0.022, 0.045, 0.01, 0.018),
        (0.1, 0.5, 0.3),
        0.06,
        "container",
        (0.9, 0.9, 0.9, 1),
    ),
    _web(
        "jar",
        "object",
        "upright",
        (0.03, 0.03, 0.008),
        (0.7, 0.85, 0.9),
        0.1,
        "container",
        (0.9, 0.75, 0.1, 1),
    ),
    _web("box", "target", "block", (0.045, 0.035, 0.03), (0.62, 0.45, 0.28), 0.1, "container"),
    _web("tray", "target", "slab", (0.075, 0.05, 0.005), (0.12, 0.12, 0.14), 0.2, "container"),
    _web(
        "basket",
        "target",
        "bowl",
        (0.07, 0.025, 0.004),
        (0.6, 0.4, 0.15),
        0.2,
        "container",
    ),
    _web("book", "target", "slab", (0.05, 0.035, 0.009), (0.1, 0.55, 0.35), 0.2, "container"),
    _web("board", "target", "slab", (0.07, 0.045, 0.006), (0.85, 0.68, 0.45), 0.2, "container"),
    _web("phone", "object", "block", (0.035, 0.017, 0.004), (0.08, 0.08, 0.1), 0.1, "tool"),
)
WEB_NAMES: tuple[str, ...] = tuple(s.name for s in WEB_OBJECTS)

ALL_SPECS: tuple[ObjectSpec, ...] = TRAIN_OBJECTS + TARGETS + HELD_OUT_OBJECTS
_BY_NAME = {s.name: s for s in ALL_SPECS}

TRAIN_OBJECT_NAMES: tuple[str, ...] = tuple(s.name for s in TRAIN_OBJECTS)
TARGET_NAMES: tuple[str, ...] = tuple(s.name for s in TARGETS)
HELD_OUT_NAMES: tuple[str, ...] = tuple(s.name for s in HELD_OUT_OBJECTS)


def colour_of(name: str) -> str | None:
    """The colour word a name starts with ("green_block" -> "green"), or None."""
    head = name.split("_", 1)[0]
    return head if head in COLOURS and "_" in name else None


def recolour(spec: ObjectSpec, colour: str, name: str | None = None) -> ObjectSpec:
    """``spec`` painted ``colour`` (its accent a darker shade), same shape; renamed if ``name``."""
    if colour not in COLOURS:
        raise ValueError(f"recolour: unknown colour {colour!r}; valid: {', '.join(COLOURS)}")
    rgba = COLOURS[colour]
    accent = None if spec.accent is None else (*(ACCENT_SHADE * c for c in rgba[:3]), 1.0)
    return replace(spec, name=name or spec.name, rgba=rgba, accent=accent)


def variant_base(name: str) -> str | None:
    """The entry a colour variant paints ("green_spoon" -> "spoon"): a graspable entry whose
    name holds no colour. None for every other name, catalogue entries included."""
    if not isinstance(name, str) or name in _BY_NAME or colour_of(name) is None:
        return None
    base = _BY_NAME.get(name.split("_", 1)[1])
    return (
        base.name
        if base is not None and base.role == "object" and colour_of(base.name) is None
        else None
    )


def get_spec(name: str) -> ObjectSpec:
    """The catalogue entry called ``name``, or the colour variant ``<colour>_<object>`` (see
    `variant_base`); a `ValueError` lists the valid names otherwise."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        pass
    base = variant_base(name)
    if base is not None:
        return recolour(_BY_NAME[base], colour_of(name), name=name)
    raise ValueError(
        f"unknown object or target {name!r}; valid names: {', '.join(sorted(_BY_NAME))}, or "
        f"<colour>_<object> with a colour in {', '.join(COLOURS)} for an object whose name holds "
        "no colour"
    )
