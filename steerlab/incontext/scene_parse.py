"""The offline planner's scene understanding: visible objects and their pixels, read off a
segmentation image.

A VLM reads object names and positions off the camera image; offline, the renderer's
segmentation image stands in for that (as SAM 2 masks stand in for it in the paper's
labelling, docs/design.md). `parse_scene` turns an ``(H, W)`` map of body indices plus the
bodies' visible names into a `Scene`: per visible object a point on the object and a
box, in the 0..255 pixel frame of every command. The gripper's pixel (the stand-in for a
gripper detector: the tool point projected into the camera), its finger opening and its
height (the robot's own state) complete the picture. No object pose is read anywhere.
`resolve_point` and `resolve_placeholders` are the offline pointing step: ``<the carrot on the
left>`` -> ``[x, y]``.

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.conventions import COORD_MAX, FRAME, image_box_to_pixels, image_to_pixels

HOLD_OPENING = (
    0.04,
    0.85,
)  # finger opening (0 closed .. 1 open) of fingers stopped by something held
HOLD_REACH = 14  # px: the gripper point within this distance of an object's box when it holds it
_WORDS = re.compile(r"[a-z]+")


@dataclass(frozen=True)
class SceneObject:
    """One visible body: its index in the scene, visible name, a pixel on it, its box, its share of
    the image."""

    index: int
    label: str
    point: tuple[int, int]  # [x, y] in 0..255, on the object's visible part
    box: tuple[int, int, int, int]  # [x0, y0, x1, y1] in 0..255, inclusive
    area: float  # fraction of the image it covers

    def contains(self, point, margin: int = 0) -> bool:
        """Whether ``point`` lies in this object's box grown by ``margin`` px (shrunk if
        negative)."""
        x0, y0, x1, y1 = self.box
        return x0 - margin <= point[0] <= x1 + margin and y0 - margin <= point[1] <= y1 + margin

    def distance(self, point) -> float:
        """Pixel distance from ``point`` to this object's box (0 inside)."""
        x0, y0, x1, y1 = self.box
        dx = max(x0 - point[0], 0, point[0] - x1)
        dy = max(y0 - point[1], 0, point[1] - y1)
        return float(np.hypot(dx, dy))


@dataclass(frozen=True)
class Scene:
    """What the planner sees at one step: visible objects, the gripper's pixel and opening, what it
    holds."""

    objects: tuple[SceneObject, ...]
    gripper: tuple[int, int] | None
    opening: float | None  # 0 closed .. 1 open
    holding: int | None  # index of the object held, if any
    height: float | None = (
        None  # the gripper's height above the table (m), from the robot's own state
    )

    def find(self, label: str, side: str | None = None) -> SceneObject | None:
        """The visible object named ``label``; with twins, ``side`` ("left"/"right") picks by image
        column."""
        found = [o for o in self.objects if o.label == label]
        if not found:
            return None
        if side not in (None, "left", "right"):
            raise ValueError(f"Scene.find: side must be None, 'left' or 'right', got {side!r}")
        found.sort(key=lambda o: o.point[0])
        return found[-1] if side == "right" else found[0]

    def by_index(self, index: int) -> SceneObject | None:
        return next((o for o in self.objects if o.index == index), None)

    def describe(self) -> str:
        """One line per visible object, then the gripper: the scene part of a reasoning."""
        lines = [f"the {o.label} at [{o.point[0]}, {o.point[1]}]" for o in self.objects]
        if self.gripper is not None:
            held = self.by_index(self.holding) if self.holding is not None else None
            state = (
                f"holding the {held.label}"
                if held
                else ("open" if (self.opening or 0) > HOLD_OPENING[1] else "empty")
            )
            lines.append(f"the gripper at [{self.gripper[0]}, {self.gripper[1]}], {state}")
        return "; ".join(lines)


def parse_scene(
    segmentation, labels, gripper=None, opening=None, height=None, min_pixels: int = 2
) -> Scene:
    """A `Scene` from a segmentation image.

    segmentation: (H, W) int, body index per pixel (-1 = background or robot).
    labels: visible name of each body index ("plate" for both twins of a spatial task).
    gripper: the gripper's [x, y] in 0..255 or None; opening: finger opening 0..1 or None;
    height: the gripper's height (m) from the robot's state, or None.
    Bodies with fewer than ``min_pixels`` pixels are not visible.
    """
    seg = np.asarray(segmentation)
    if seg.ndim != 2 or 0 in seg.shape or not np.issubdtype(seg.dtype, np.integer):
        raise ValueError(
            f"parse_scene: segmentation must be a non-empty (H, W) integer array, got {seg.shape} "
            f"{seg.dtype}"
        )
    labels = list(labels)
    if seg.max() >= len(labels):
        raise ValueError(
            f"parse_scene: segmentation holds body index {int(seg.max())} but only {len(labels)} "
            "labels"
        )
    h, w = seg.shape
    objects = []
    for k, label in enumerate(labels):
        rows, cols = np.nonzero(seg == k)
        if len(rows) < min_pixels:
            continue
        # the mask pixel nearest the mask's centroid: on the object even for a banana or a ring
        near = int(np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2))
        point = (
            int(image_to_pixels(cols[near] + 0.5, w)),
            int(image_to_pixels(rows[near] + 0.5, h)),
        )
        box = image_box_to_pixels((cols.min(), rows.min(), cols.max(), rows.max()), w, h)
        objects.append(SceneObject(k, str(label), point, box, len(rows) / seg.size))
    return build_scene(objects, gripper, opening, height)


def build_scene(objects, gripper=None, opening=None, height=None) -> Scene:
    """A `Scene` of ``objects`` (`SceneObject`) and the robot's view of itself (see `parse_scene`):
    what the gripper holds is the smallest object within `HOLD_REACH` px of the gripper's pixel
    while the fingers are stopped part-way (`HOLD_OPENING`)."""
    if gripper is not None:
        gripper = _check_pixel(gripper, "gripper")
    if opening is not None and not 0.0 - 1e-6 <= float(opening) <= 1.0 + 1e-6:
        raise ValueError(f"parse_scene: opening must be in 0..1, got {opening!r}")
    holding = None
    if (
        gripper is not None
        and opening is not None
        and HOLD_OPENING[0] < float(opening) < HOLD_OPENING[1]
    ):
        small = [o for o in objects if o.distance(gripper) <= HOLD_REACH]
        if small:  # the smallest nearby object: a held block, not the plate under it
            holding = min(small, key=lambda o: (o.area, o.distance(gripper))).index
    return Scene(
        tuple(objects),
        gripper,
        None if opening is None else float(opening),
        holding,
        None if height is None else float(height),
    )


def scene_from_env(env, obs: dict | None = None) -> Scene:
    """The `Scene` of a `steerlab.sim.SteerEnv` now: its segmentation render, visible names,
    gripper.

    Names are the catalogue labels (twins share one: "plate"); the gripper pixel is the
    tool point projected into the camera; opening and height are ``obs["state"][6]`` and
    ``[2]``: the robot's own state, never an object's pose.
    """
    labels = [inst.spec.label for inst in env.instances]
    return parse_scene(env.segmentation(), labels, *robot_view(env, obs))


def robot_view(env, obs: dict | None = None) -> tuple[tuple[int, int] | None, float, float]:
    """``(gripper pixel or None, finger opening 0..1, gripper height m)`` of a `SteerEnv`: the
    tool point projected by the known camera (None out of the picture) and the robot's own state
    (``obs["state"][6]`` and ``[2]``); no object is read."""
    tool = np.asarray(env.tool_pose()[0], dtype=np.float64)[None]
    uv = env.project(tool)[0]
    seen = np.isfinite(uv).all() and (0 <= uv).all() and (uv < FRAME).all()
    gripper = (int(uv[0]), int(uv[1])) if seen else None  # out of the picture: not seen
    state = obs["state"] if obs is not None else env.state()
    return gripper, float(np.clip(state[6], 0.0, 1.0)), float(state[2])


def resolve_point(description: str, scene: Scene) -> tuple[int, int]:
    """The pixel a ``description`` ("the orange carrot", "the plate on the left", "the gripper")
    means.

    The visible object whose label's words all appear in the description wins (the longest
    label when several do); "left"/"right" pick between twins. Raises ValueError naming
    what is visible when nothing matches.
    """
    if not isinstance(description, str) or not description.strip():
        raise ValueError(f"resolve_point: description must be non-empty text, got {description!r}")
    words = set(_WORDS.findall(description.lower()))
    side = "left" if "left" in words else "right" if "right" in words else None
    labels = sorted(
        {o.label for o in scene.objects if set(o.label.split()) <= words}, key=len, reverse=True
    )
    if labels:
        return scene.find(labels[0], side).point
    if "gripper" in words and scene.gripper is not None:
        return scene.gripper
    visible = ", ".join(sorted({o.label for o in scene.objects})) or "nothing"
    raise ValueError(f"resolve_point: nothing visible matches {description!r}; visible: {visible}")


def resolve_placeholders(command: str, scene: Scene) -> str:
    """``command`` with each ``<description>`` replaced by `resolve_point`'s ``[x, y]``."""
    return fill_placeholders(command, [resolve_point(d, scene) for d in find_placeholders(command)])


def _check_pixel(p, what: str) -> tuple[int, int]:
    try:
        x, y = (int(v) for v in p)
    except (TypeError, ValueError):
        raise ValueError(f"parse_scene: {what} must be [x, y], got {p!r}") from None
    if not (0 <= x < FRAME and 0 <= y < FRAME):
        raise ValueError(f"parse_scene: {what} {p!r} is outside 0..{COORD_MAX}")
    return x, y
