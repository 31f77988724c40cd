"""The steering-command language: six typed command styles and `render` (their words: `templates`).

Every command is a frozen dataclass. Fields that carry meaning (skill, objects, points,
directions, gripper) are separated from the *surface* fields ``form`` (which template of
the style words it) and, for motions, ``terse`` ("close gripper" vs "close the gripper"),
so paraphrases of one meaning differ only in surface fields (`meaning` drops them) and
``parse(render(c)) == c`` holds for every command built here (`steerlab.commands.parse`).

Text conventions: lowercase; pixel points ``[x, y]`` with integers 0..255 (x = column
from the left, y = row from the top of the policy image); traces are comma-separated
points; object phrases are 1-4 words of letters (``'`` and ``-`` allowed) that are not
grammar words (`RESERVED`), written after "the"; only a side ("left", "right") may open a
longer phrase as an adjective ("the left plate").

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

from steerlab.commands.lexer import format_point
from steerlab.commands.templates import (  # noqa: F401  (re-exported: the grammar's vocabulary)
    ARTICLES,
    AXES,
    COMBINATION_FORMS,
    DIRECTION_ALIASES,
    DIRECTIONS,
    GRIPPER_ACTIONS,
    MOTION_VERBS,
    OPPOSITE,
    PLACE_IN_FIRST,
    PLACE_SIDE_FIRST,
    POINT_FORMS,
    POINT_VERBS,
    RESERVED,
    ROTATION_ALIASES,
    ROTATIONS,
    SIDES,
    SKILLS,
    STOP_PHRASES,
    STYLES,
    SUBTASK_FORMS,
    TASK_VERBS,
    TRACE_FORMS,
)
from steerlab.conventions import COORD_MAX

Pixel = tuple[int, int]
_SLOT_RE = re.compile(r"\{(\w+)\}")
_WORD_RE = re.compile(r"[a-z][a-z'-]*")


def check_phrase(phrase: object, where: str) -> str:
    """Return ``phrase`` if it is a valid object phrase, else raise ValueError naming ``where``."""
    if not isinstance(phrase, str):
        raise ValueError(f"{where}: object phrase must be a str, got {type(phrase).__name__}")
    words = phrase.split(" ")
    if not 1 <= len(words) <= 4 or not all(_WORD_RE.fullmatch(w) for w in words):
        raise ValueError(
            f"{where}: {phrase!r} is not 1-4 lowercase words separated by single spaces"
        )
    bad = [
        w
        for k, w in enumerate(words)
        if w in RESERVED and not (k == 0 and w in SIDES and len(words) > 1)
    ]
    if bad:
        raise ValueError(f"{where}: {phrase!r} uses grammar word(s) {bad}; rename the object")
    return phrase


def _check_pixel(p: object, where: str) -> Pixel:
    if not (isinstance(p, tuple) and len(p) == 2 and all(type(v) is int for v in p)):
        raise ValueError(f"{where}: a pixel is a tuple of two ints, got {p!r}")
    if not all(0 <= v <= COORD_MAX for v in p):
        raise ValueError(f"{where}: pixel {p} is outside 0..{COORD_MAX}")
    return p


def _check_unique(items: tuple, allowed: tuple, where: str) -> None:
    if not isinstance(items, tuple):
        raise ValueError(f"{where}: must be a tuple, got {type(items).__name__}")
    for k, item in enumerate(items):
        if item not in allowed:
            raise ValueError(f"{where}: {item!r} is not one of {allowed}")
        if item in items[:k] or OPPOSITE.get(item) in items[:k]:
            raise ValueError(
                f"{where}: {item!r} repeats or contradicts an earlier entry in {items}"
            )


def _check_form(obj, table: tuple[str, ...]) -> None:
    """``obj.form`` indexes ``table`` and the template's slots are exactly the set fields."""
    name = type(obj).__name__
    if not isinstance(obj.form, int) or not 0 <= obj.form < len(table):
        raise ValueError(f"{name}.form: {obj.form!r} is not in 0..{len(table) - 1}")
    slots = set(_SLOT_RE.findall(table[obj.form]))
    for f in dataclasses.fields(obj):
        if f.name in ("form", "gripper", "skill"):
            continue
        present = getattr(obj, f.name) not in (None, ())
        if present != (f.name in slots):
            raise ValueError(
                f"{name}: form {obj.form} ({table[obj.form]!r}) "
                f"{'has no slot for' if present else 'needs'} field {f.name!r}"
            )


def _check_gripper(g: object, where: str) -> None:
    if g is not None and g not in GRIPPER_ACTIONS:
        raise ValueError(f"{where}: gripper must be None, 'open' or 'close', got {g!r}")


@dataclass(frozen=True)
class Task:
    """A task-level instruction ("put the carrot on the plate"); ``text`` is normalised."""

    text: str

    def __post_init__(self):
        if not isinstance(self.text, str):
            raise ValueError(f"Task.text must be a str, got {type(self.text).__name__}")
        text = " ".join(self.text.lower().split()).rstrip(". ")
        words = text.replace(",", " ").split()
        if len(words) < 2 or words[0] not in TASK_VERBS:
            raise ValueError(
                f"Task.text {self.text!r}: want a verb from TASK_VERBS and at least one more word"
            )
        if not all(_WORD_RE.fullmatch(w) for w in words):
            raise ValueError(
                f"Task.text {self.text!r}: only letters, spaces and commas are allowed"
            )
        object.__setattr__(self, "text", text)


@dataclass(frozen=True)
class Subtask:
    """One skill of a task ("reach for the carrot"); ``form`` picks the wording in
    `SUBTASK_FORMS`."""

    skill: str
    obj: str | None = None
    target: str | None = None
    form: int = 0
    side: str | None = None

    def __post_init__(self):
        if self.skill not in SUBTASK_FORMS:
            raise ValueError(f"Subtask.skill {self.skill!r} is not one of {SKILLS}")
        if self.side is not None and self.side not in SIDES:
            raise ValueError(f"Subtask.side must be None or one of {SIDES}, got {self.side!r}")
        _check_form(self, SUBTASK_FORMS[self.skill])
        for name in ("obj", "target"):
            if getattr(self, name) is not None:
                check_phrase(getattr(self, name), f"Subtask.{name}")


@dataclass(frozen=True)
class Motion:
    """An atomic motion: directions, rotations and a gripper action, any of them empty.

    ``form`` indexes `MOTION_VERBS` when there are directions, `STOP_PHRASES` when the
    motion is empty ("stop") and is 0 otherwise; ``terse`` drops "the" before "gripper".
    """

    directions: tuple[str, ...] = ()
    rotations: tuple[str, ...] = ()
    gripper: str | None = None
    form: int = 0
    terse: bool = False

    def __post_init__(self):
        _check_unique(self.directions, DIRECTIONS, "Motion.directions")
        _check_unique(self.rotations, ROTATIONS, "Motion.rotations")
        _check_gripper(self.gripper, "Motion.gripper")
        empty = not (self.directions or self.rotations or self.gripper)
        choices = MOTION_VERBS if self.directions else STOP_PHRASES if empty else ("",)
        if not isinstance(self.form, int) or not 0 <= self.form < len(choices):
            raise ValueError(
                f"Motion.form {self.form!r} is not in 0..{len(choices) - 1} for this motion"
            )
        if self.terse and self.gripper is None:
            raise ValueError("Motion.terse only applies to a motion with a gripper action")


@dataclass(frozen=True)
class Trace:
    """A gripper path of >= 2 pixels, optionally toward a goal and ending with a gripper action."""

    points: tuple[Pixel, ...]
    goal: str | None = None
    gripper: str | None = None
    form: int = 0

    def __post_init__(self):
        if not isinstance(self.points, tuple) or len(self.points) < 2:
            raise ValueError(
                f"Trace.points: a trace needs a tuple of at least 2 pixels, got {self.points!r}"
            )
        for k, p in enumerate(self.points):
            _check_pixel(p, f"Trace.points[{k}]")
        if self.goal is not None:
            check_phrase(self.goal, "Trace.goal")
        _check_gripper(self.gripper, "Trace.gripper")
        _check_form(self, TRACE_FORMS)


@dataclass(frozen=True)
class Point:
    """A verb phrase, an object and its pixel ("grasp the object at [144, 123]")."""

    verb: str
    obj: str
    point: Pixel
    gripper: str | None = None
    form: int = 0

    def __post_init__(self):
        if self.verb not in POINT_VERBS:
            raise ValueError(f"Point.verb {self.verb!r} is not one of POINT_VERBS")
        check_phrase(self.obj, "Point.obj")
        _check_pixel(self.point, "Point.point")
        _check_gripper(self.gripper, "Point.gripper")
        _check_form(self, POINT_FORMS)


@dataclass(frozen=True)
class Combination:
    """A motion joined to points or a trace ("move left from [x1, y1] to the carrot at [x2,
    y2]")."""

    directions: tuple[str, ...]
    start: Pixel | None = None
    verb: str | None = None
    obj: str | None = None
    target: str | None = None
    point: Pixel | None = None
    points: tuple[Pixel, ...] | None = None
    gripper: str | None = None
    form: int = 0

    def __post_init__(self):
        if not self.directions:
            raise ValueError("Combination.directions: a combination needs at least one direction")
        _check_unique(self.directions, DIRECTIONS, "Combination.directions")
        _check_form(self, COMBINATION_FORMS)
        if self.verb is not None and self.verb not in POINT_VERBS:
            raise ValueError(f"Combination.verb {self.verb!r} is not one of POINT_VERBS")
        for name in ("obj", "target"):
            if getattr(self, name) is not None:
                check_phrase(getattr(self, name), f"Combination.{name}")
        for name in ("start", "point"):
            if getattr(self, name) is not None:
                _check_pixel(getattr(self, name), f"Combination.{name}")
        if self.points is not None:
            Trace(self.points)  # same rules as a trace's points
        _check_gripper(self.gripper, "Combination.gripper")


Command = Task | Subtask | Motion | Trace | Point | Combination
_STYLE_OF = {
    Task: "task",
    Subtask: "subtask",
    Motion: "motion",
    Trace: "trace",
    Point: "point",
    Combination: "combination",
}
_TABLES = {Trace: TRACE_FORMS, Point: POINT_FORMS, Combination: COMBINATION_FORMS}


def style_of(cmd: Command) -> str:
    """The style name of a command (one of `STYLES`)."""
    try:
        return _STYLE_OF[type(cmd)]
    except KeyError:
        raise ValueError(f"not a command: {cmd!r}") from None


def meaning(cmd: Command) -> tuple:
    """``cmd`` without its surface fields: paraphrases of one command have equal meanings."""
    fields = {
        f.name: getattr(cmd, f.name)
        for f in dataclasses.fields(cmd)
        if f.name not in ("form", "terse")
    }
    return (style_of(cmd), tuple(sorted(fields.items(), key=lambda kv: kv[0])))


def _join_list(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def gripper_phrase(action: str, terse: bool = False) -> str:
    """ "open the gripper" / "close gripper"."""
    return f"{action} {'gripper' if terse else 'the gripper'}"


def _fill(template: str, cmd) -> str:
    def slot(m: re.Match) -> str:
        name, value = m.group(1), getattr(cmd, m.group(1))
        if name in ("obj", "target", "goal"):
            return f"the {value}"
        if name in ("point", "start"):
            return format_point(value)
        if name == "points":
            return ", ".join(format_point(p) for p in value)
        if name == "directions":
            return _join_list(list(value))
        return value  # verb, side

    text = _SLOT_RE.sub(slot, template)
    if getattr(cmd, "gripper", None) and "{gripper}" not in template:
        text += " and " + gripper_phrase(cmd.gripper)
    return text


def render(cmd: Command) -> str:
    """The command as text, lowercase, no trailing period."""
    if isinstance(cmd, Task):
        return cmd.text
    if isinstance(cmd, Subtask):
        return _fill(SUBTASK_FORMS[cmd.skill][cmd.form], cmd)
    if isinstance(cmd, Motion):
        if not (cmd.directions or cmd.rotations or cmd.gripper):
            return STOP_PHRASES[cmd.form]
        clauses = (
            [f"{MOTION_VERBS[cmd.form]} {_join_list(list(cmd.directions))}"]
            if cmd.directions
            else []
        )
        clauses += list(cmd.rotations)
        if cmd.gripper:
            clauses.append(gripper_phrase(cmd.gripper, cmd.terse))
        return _join_list(clauses)
    if type(cmd) in _TABLES:
        return _fill(_TABLES[type(cmd)][cmd.form], cmd)
    raise ValueError(f"render: not a command: {cmd!r}")


def place_group(skill: str, form: int) -> str:
    """Which preposition a place form uses ("on", "in" or "side"); "" for other skills."""
    if skill != "place":
        return ""
    return "side" if form >= PLACE_SIDE_FIRST else "in" if form >= PLACE_IN_FIRST else "on"


def forms_for(cls: type, **fields) -> list[int]:
    """Forms of ``cls`` (Trace, Point, Combination or a Subtask skill via ``skill=``) that fit
    ``fields``.

    ``fields`` names the slot fields that will be set, e.g. ``forms_for(Point)`` or
    ``forms_for(Combination, start=True, obj=True, point=True)`` (a combination's
    directions are implied); values only need to be truthy.
    """
    table = SUBTASK_FORMS[fields.pop("skill")] if cls is Subtask else _TABLES[cls]
    if cls is Point:
        fields = {"verb": True, "obj": True, "point": True}
    want = {k for k, v in fields.items() if v and k != "gripper"} | (
        {"directions"} if cls is Combination else set()
    )
    return [i for i, t in enumerate(table) if set(_SLOT_RE.findall(t)) == want]
