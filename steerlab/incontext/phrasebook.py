"""The in-context planner's phrasebook: one step of a plan written in each steering style.

A plan step is a `Step`: a *phase* (reach, grasp, move, place, drop) of moving
one object to a `Dest`. `candidates` writes that step as a typed command in every style
the phase allows (subtask, point, motion, combination), from what the `Scene` shows:
points come from the offline pointing step (`resolve_point`), motion directions from the
camera's known view of the table (`ViewAxes`): where the gripper is (its pixel and the
height the robot reports) and where it should go. Commands are built as typed
values and rendered, so every one parses.

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steerlab.commands import Combination, Motion, Point, Subtask, render
from steerlab.commands.templates import PLACE_IN_FIRST, PLACE_SIDE_FIRST, SUBTASK_FORMS
from steerlab.incontext.scene_parse import Scene, resolve_point

PHASES = ("reach", "grasp", "move", "place", "drop")
STYLE_ORDER = ("subtask", "point", "motion", "combination")
CONTAINERS = ("bowl", "pot")
DEAD_ZONE = 0.02  # m on the table plane: smaller displacements need no motion
NEAR = 0.035  # m: the gripper this close (sideways) to a point is over it
BESIDE_GAP = 34  # px beyond a target's box where an object set down beside it goes


@dataclass(frozen=True)
class Dest:
    """Where an object should go: on/in ``label`` (``side`` picks between twins), or ``beside`` it
    ("left"/"right")."""

    label: str
    side: str | None = None
    beside: str | None = None

    def phrase(self) -> str:
        return f"{self.side} {self.label}" if self.side else self.label


@dataclass(frozen=True)
class Step:
    """A phase of moving the object ``obj`` (its visible label) to ``dest``."""

    phase: str
    obj: str
    dest: Dest | None = None

    def __post_init__(self):
        if self.phase not in PHASES:
            raise ValueError(f"Step.phase {self.phase!r} is not one of {PHASES}")


class ViewAxes:
    """The camera's known view of the table: a pixel and a height give a place in the robot's frame.

    Objects are taken to lie on the table (`TABLE_Z`); the gripper at the height the
    robot's state reports (`GRIPPER_Z` if unknown).
    """

    def __init__(self, env):
        self._unproject = env.unproject

    def ground(self, pixel, z: float) -> np.ndarray:
        """The base-frame (x, y) in metres seen at ``pixel`` on the horizontal plane at height
        ``z``."""
        uv = np.asarray(pixel, dtype=np.float64).reshape(1, 2) + 0.5
        return self._unproject(uv, z=z)[0, :2]

    def offset(self, scene: Scene, goal) -> np.ndarray:
        """(forward, left, up) metres from the gripper to the table point seen at pixel ``goal``."""
        z = scene.height if scene.height is not None else GRIPPER_Z
        return np.append(self.ground(goal, TABLE_Z) - self.ground(scene.gripper, z), TABLE_Z - z)

    def distance(self, scene: Scene, goal, horizontal: bool = False) -> float:
        """Metres from the gripper to the table point at pixel ``goal`` (``horizontal``: ignoring
        height)."""
        d = self.offset(scene, goal)
        return float(np.linalg.norm(d[:2] if horizontal else d))


GRIPPER_Z, TABLE_Z = 0.10, 0.02  # m: default gripper height, height of things on the table


def directions(scene: Scene, goal, axes: ViewAxes) -> tuple[str, ...]:
    """Motion words ("forward", "left", ...) that take the gripper toward the table point at pixel
    ``goal``."""
    fwd, left, _ = axes.offset(scene, goal)
    out = []
    if abs(fwd) > DEAD_ZONE:
        out.append("forward" if fwd > 0 else "backward")
    if abs(left) > DEAD_ZONE:
        out.append("left" if left > 0 else "right")
    return tuple(out)


def dest_point(dest: Dest, scene: Scene) -> tuple[int, int]:
    """The pixel of ``dest``: the target's point, or a free spot beside its box."""
    point = resolve_point(f"the {dest.phrase()}", scene)
    if dest.beside is None:
        return point
    box = scene.find(dest.label, dest.side).box
    x = box[0] - BESIDE_GAP if dest.beside == "left" else box[2] + BESIDE_GAP
    return int(np.clip(x, 8, 247)), point[1]


def candidates(step: Step, scene: Scene, axes: ViewAxes, subtask_form: int = 0) -> dict[str, str]:
    """``{style: command text}`` for ``step`` in every style its phase allows (`STYLE_ORDER` order).

    Motions and combinations need the gripper's place: they are left out while it is out of view.
    ``subtask_form`` picks the subtask's wording (cycled over its forms): a new wording is
    all a subtask-only planner can change. Raises ValueError if the object is not visible.
    """
    obj = scene.find(step.obj) if step.phase != "drop" else None
    if step.phase != "drop" and obj is None:
        raise ValueError(
            f"candidates: the {step.obj} is not visible; visible: "
            f"{[o.label for o in scene.objects]}"
        )
    grip = scene.gripper or (obj.point if obj else (128, 128))
    out: dict[str, object] = {}
    if step.phase in ("reach", "grasp"):
        verb = "reach for" if step.phase == "reach" else "grasp"
        p = resolve_point(f"the {step.obj}", scene)
        dirs = directions(scene, p, axes) if scene.gripper else ()
        out["subtask"] = Subtask(step.phase, obj=step.obj, form=_form(step.phase, subtask_form))
        out["point"] = Point(verb, step.obj, p)
        out["motion"] = Motion(
            dirs or ("down",), gripper=None if step.phase == "reach" else "close"
        )
        out["combination"] = Combination(
            dirs or ("down",), start=grip, verb=verb, obj=step.obj, point=p, form=1
        )
    elif step.phase in ("move", "place"):
        d = step.dest
        p = dest_point(d, scene)
        dirs = directions(scene, p, axes) if scene.gripper else ()
        out["subtask"] = _dest_subtask(step, subtask_form)
        if step.phase == "move":
            out["point"] = Point("move next to" if d.beside else "move above", d.phrase(), p)
            out["motion"] = Motion(("up", *dirs) if dirs else ("up",))
            out["combination"] = Combination(
                dirs or ("up",), start=grip, obj=d.phrase(), point=p, form=0
            )
        else:
            verb = (
                "place it next to"
                if d.beside
                else "put it in"
                if d.label in CONTAINERS
                else "put it on"
            )
            out["point"] = Point(verb, d.phrase(), p)
            out["motion"] = Motion(("down",), gripper="open")
            out["combination"] = Combination(("down",), verb=verb, obj=d.phrase(), point=p, form=5)
    else:  # drop: let go of the wrong object
        out["subtask"] = Subtask("release", obj=step.obj, form=_form("release", subtask_form))
        out["motion"] = Motion(("up",), gripper="open")
    if scene.gripper is None:  # directions need to know where the gripper is
        out = {k: v for k, v in out.items() if k not in ("motion", "combination")}
    return {style: render(out[style]) for style in STYLE_ORDER if style in out}


def _form(skill: str, k: int) -> int:
    """The ``k``-th wording of a skill that has an object slot and no target (cycled)."""
    forms = [i for i, t in enumerate(SUBTASK_FORMS[skill]) if "{obj}" in t and "{target}" not in t]
    return forms[k % len(forms)]


def _dest_subtask(step: Step, k: int) -> Subtask:
    """The subtask of a move or place toward ``step.dest``; ``k`` cycles its wordings."""
    d = step.dest
    table = SUBTASK_FORMS[step.phase]
    if d.beside:
        forms = [i for i, t in enumerate(table) if "{side}" in t]
        return Subtask(
            step.phase, obj=step.obj, target=d.label, side=d.beside, form=forms[k % len(forms)]
        )
    if step.phase == "move":
        forms = [i for i, t in enumerate(table) if "{side}" not in t]
    else:
        lo, hi = (
            (PLACE_IN_FIRST, PLACE_SIDE_FIRST) if d.label in CONTAINERS else (0, PLACE_IN_FIRST)
        )
        forms = list(range(lo, hi))
    return Subtask(step.phase, obj=step.obj, target=d.phrase(), form=forms[k % len(forms)])


def near(scene: Scene, point, axes: ViewAxes, reach: float = NEAR) -> bool:
    """Whether the gripper is over the table point at pixel ``point``, within ``reach`` metres
    sideways."""
    return scene.gripper is not None and axes.distance(scene, point, horizontal=True) <= reach
