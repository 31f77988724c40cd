"""Command pools: for one subtask segment, steering commands of all six styles from its features.

The paper asks Gemini to restate each subtask at every level of abstraction, with the
gripper trace, motions and object centroids in the prompt. Here templates do it: a pool
holds the task instruction and a few task paraphrases, the subtask label and paraphrases
of it, the segment's atomic motions, the gripper's trace over the segment, points of the
objects involved and combinations of a motion with points or a trace. Wording (template,
verb, gripper phrasing) is drawn from a `numpy.random.Generator`, so a seed fixes a pool.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np

from steerlab.commands.features import (
    IN_TARGETS,
    WINDOW,
    EpisodeFeatures,
    Segment,
    net_motion,
    object_phrase,
)
from steerlab.commands.grammar import (
    MOTION_VERBS,
    STOP_PHRASES,
    Combination,
    Command,
    Motion,
    Point,
    Subtask,
    Trace,
    forms_for,
    place_group,
    render,
    style_of,
)
from steerlab.data import STOP_DIRECTION

TRACE_POINTS = (3, 5)  # a trace has 3 to 5 gripper pixels, like ECoT's next-5 gripper positions
TRACE_HORIZON = (
    5  # a trace looks at least this many steps ahead, so a still segment still shows the path
)
#: the object a trace heads toward, per skill (None: no goal phrase)
TRACE_GOAL = {"reach": "obj", "grasp": "obj", "move": "target", "place": "target"}

#: point verbs per skill; place and release have an "on" and an "in" list
POINT_VERBS_BY_SKILL: dict[str, tuple[str, ...]] = {
    "reach": ("reach for", "move to", "go to"),
    "grasp": ("grasp", "grab", "pick up"),
    "lift": ("lift", "raise"),
    "move": ("move above", "move over", "carry it over", "bring it above"),
    "place/on": ("put it on", "place it on", "lower it onto", "drop it on"),
    "place/in": ("put it in", "place it in", "lower it into", "drop it in"),
    "release/on": ("release it over", "release it on", "drop it on"),
    "release/in": ("release it over", "release it in", "drop it in"),
    "retreat": ("move away from", "retreat from"),
    "move/beside": ("move next to",),
    "place/beside": ("put it next to", "place it next to"),
    "release/beside": ("release it next to",),
}
#: skills in which the gripper heads toward the focus object
TOWARD_FOCUS = ("reach", "grasp", "move", "place")
#: gripper action that ends a skill's point and trace commands
SKILL_GRIPPER = {"grasp": "close", "release": "open"}

#: task-level wordings per task family; slots {obj}, {target}, {prep} ("on"/"in"), {side}, {second}
TASK_FORMS: dict[str, tuple[str, ...]] = {
    "put": (
        "put the {obj} {prep} the {target}",
        "place the {obj} {prep} the {target}",
        "pick up the {obj} and put it {prep} the {target}",
        "take the {obj} and place it {prep} the {target}",
        "move the {obj} {prep}to the {target}",
        "transfer the {obj} to the {target}",
        "get the {obj} {prep} the {target}",
    ),
    "move_near": (
        "move the {obj} to the {side} of the {target}",
        "put the {obj} to the {side} of the {target}",
        "place the {obj} on the {side} side of the {target}",
        "set the {obj} down to the {side} of the {target}",
        "bring the {obj} next to the {target}, on its {side}",
    ),
    "stack": (
        "stack the {obj} on the {target}",
        "put the {obj} on top of the {target}",
        "place the {obj} onto the {target}",
        "set the {obj} on the {target}",
        "pile the {obj} on the {target}",
    ),
    "reach": (
        "reach for the {obj}",
        "move the gripper to the {obj}",
        "go to the {obj}",
        "approach the {obj}",
        "reach toward the {obj}",
    ),
    "only_on_plate": (
        "make the {obj} the only object on the {target}",
        "leave only the {obj} on the {target}",
        "clear the {target} of everything but the {obj}",
        "remove everything except the {obj} from the {target}",
        "make sure the {obj} is the only thing on the {target}",
    ),
    "sort": (
        "sort the food and the toys into the {target} and the {second}",
        "put the food in the {target} and the toys in the {second}",
        "separate the food from the toys, food into the {target} and toys into the {second}",
        "place the food in the {target} and the toys in the {second}",
        "sort the objects, food into the {target} and toys into the {second}",
    ),
}


def _choice(rng: np.random.Generator, items, k: int = 1) -> list:
    items = list(items)
    idx = rng.choice(len(items), size=min(k, len(items)), replace=False)
    return [items[i] for i in idx]


def _prep(target: str | None) -> str:
    return "in" if target in IN_TARGETS else "on"


def focus(seg: Segment) -> str | None:
    """The object a segment's points refer to: the held object, or the target while carrying."""
    if seg.skill in ("move", "place", "release") and seg.target:
        return seg.target
    return seg.obj


def _point_verbs(seg: Segment) -> tuple[str, ...]:
    if seg.side and seg.skill in ("move", "place", "release"):
        return POINT_VERBS_BY_SKILL[f"{seg.skill}/beside"]
    key = f"{seg.skill}/{_prep(seg.target)}" if seg.skill in ("place", "release") else seg.skill
    return POINT_VERBS_BY_SKILL[key]


def task_commands(
    features: EpisodeFeatures, task: dict, rng: np.random.Generator, k: int = 2
) -> list[str]:
    """The instruction and ``k - 1`` other wordings of it from the family's `TASK_FORMS`."""
    instruction = " ".join(features.instruction.lower().split()).rstrip(".")
    forms = TASK_FORMS.get(task.get("family"), ())
    objs = task.get("objects") or []
    if not forms or not objs:
        return [instruction]
    label = lambda n: str(n).replace("_", " ") if n else ""  # noqa: E731
    target = label(task.get("target"))
    if task.get("split") == "spatial" and task.get("side"):
        target = f"{task['side']} {target}"
    values = dict(
        obj=label(objs[0]),
        target=target,
        prep=_prep(label(task.get("target"))),
        side=task.get("side") or "",
        second=label(task.get("second_target")),
    )
    texts = [f.format(**values) for f in forms]
    others = [t for t in texts if t != instruction]
    return [instruction] + (_choice(rng, others, k - 1) if instruction in texts else [])


def subtask_commands(seg: Segment, rng: np.random.Generator, k: int = 2) -> list[Subtask]:
    """The label and ``k`` other wordings of it."""
    label = seg.label()
    forms = [
        f
        for f in forms_for(
            Subtask, skill=seg.skill, obj=label.obj, target=label.target, side=label.side
        )
        if f != label.form and place_group(seg.skill, f) == place_group(seg.skill, label.form)
    ]
    return [label] + [replace(label, form=f) for f in _choice(rng, forms, k)]


def motion_commands(
    features: EpisodeFeatures, seg: Segment, rng: np.random.Generator
) -> list[Motion]:
    """The segment's net motion and its most frequent per-step motion, worded at random."""
    net = net_motion(features.states, seg.start, seg.end)
    common = Counter(features.motions[seg.start : seg.end]).most_common(1)[0][0]
    grip = SKILL_GRIPPER.get(seg.skill)
    out = []
    for m in dict.fromkeys([net, common]):
        if grip and m.gripper is None:
            m = Motion(m.directions, m.rotations, grip)
        form = int(rng.integers(len(MOTION_VERBS))) if m.directions else 0
        terse = bool(m.gripper) and bool(rng.random() < 0.5)
        out.append(Motion(m.directions, m.rotations, m.gripper, form=form, terse=terse))
    return out


def _directions(features: EpisodeFeatures, seg: Segment) -> tuple[str, ...]:
    """Directions of the segment's net motion; if the gripper stays put (grasp, release), those
    of the approach into it, the largest axis from the window before ``start`` to ``end``."""
    net = net_motion(features.states, seg.start, seg.end)
    if net.directions:
        return net.directions
    d = features.states[seg.end, :3] - features.states[max(0, seg.start - WINDOW + 1), :3]
    axis = int(np.argmax(np.abs(d)))
    words = (("forward", "backward"), ("left", "right"), ("up", "down"))[axis]
    return (words[0] if d[axis] > 0 else words[1],)


def _trace(features: EpisodeFeatures, seg: Segment, n: int) -> tuple[tuple[int, int], ...]:
    """``n`` gripper pixels from the segment's start over its steps, at least the next
    `TRACE_HORIZON`."""
    end = min(max(seg.end, seg.start + TRACE_HORIZON), len(features.gripper_pixels) - 1)
    return features.gripper_trace(seg.start, end, n)


def trace_commands(
    features: EpisodeFeatures, seg: Segment, rng: np.random.Generator, k: int = 2
) -> list[Trace]:
    """``k`` traces of the gripper from the segment's start, the first toward the goal object if it
    has one."""
    goal = getattr(seg, TRACE_GOAL[seg.skill]) if seg.skill in TRACE_GOAL else None
    grip = SKILL_GRIPPER.get(seg.skill)
    out = []
    for with_goal in [bool(goal) and i == 0 for i in range(k)]:
        n = int(rng.integers(TRACE_POINTS[0], TRACE_POINTS[1] + 1))
        pts = _trace(features, seg, n)
        if not pts:  # no projectable gripper pixel: no trace to draw
            continue
        form = int(rng.choice(forms_for(Trace, points=True, goal=with_goal)))
        out.append(Trace(pts, goal=goal if with_goal else None, gripper=grip, form=form))
    return out


def point_commands(
    features: EpisodeFeatures, seg: Segment, rng: np.random.Generator, k: int = 2
) -> list[Point]:
    """``k`` point commands at the focus object's pixel at the segment's start."""
    obj = focus(seg)
    if obj is None:
        return []
    p = features.object_point(obj, seg.start)
    if min(p) < 0:  # never projectable (behind the camera): nothing to point at
        return []
    grip = SKILL_GRIPPER.get(seg.skill)
    verbs = _choice(rng, _point_verbs(seg), k)
    forms = _choice(rng, range(len(forms_for(Point))), k)
    return [Point(v, obj, p, gripper=grip, form=f) for v, f in zip(verbs, forms)]


def combination_commands(
    features: EpisodeFeatures, seg: Segment, rng: np.random.Generator, k: int = 2
) -> list[Combination]:
    """``k`` combinations of the segment's motion with its points, its trace or its verb."""
    dirs = _directions(features, seg)
    obj = focus(seg)
    start = tuple(int(v) for v in features.gripper_pixels[seg.start])
    end = tuple(int(v) for v in features.gripper_pixels[seg.end])
    grip = SKILL_GRIPPER.get(seg.skill)
    verb = str(rng.choice(_point_verbs(seg)))
    pool = {"start": start, "point": end, "points": _trace(features, seg, 4)}
    options = [dict(start=True, point=True), dict(points=True)]
    if obj:
        pool.update(obj=obj, verb=verb, point=features.object_point(obj, seg.start))
        options = [
            dict(start=True, verb=True, obj=True, point=True),
            dict(verb=True, obj=True, point=True),
            dict(verb=True, obj=True),
            dict(points=True),
        ]
        if (
            seg.skill in TOWARD_FOCUS
        ):  # "move left from [..] to the carrot at [..]": the gripper heads there
            options += [dict(start=True, obj=True, point=True), dict(obj=True, point=True)]
        if seg.skill in ("move", "place") and seg.obj and seg.target and not seg.side:
            options.append(dict(start=True, obj=True, target=True, point=True))
    unseen = {name for name in ("start", "point") if min(pool[name]) < 0} | (
        {"points"} if not pool["points"] else set()
    )
    options = [
        opt for opt in options if not unseen & set(opt)
    ]  # -1: the gripper was not projectable
    out = []
    for opt in _choice(rng, options, k):
        forms = forms_for(Combination, **opt)
        if "target" in opt:  # the "put {obj} on/in {target}" forms: pick by preposition
            forms = [forms[1] if _prep(seg.target) == "in" else forms[0]]
        fields = {name: pool[name] for name in opt if name != "target"}
        if "target" in opt:
            fields.update(obj=seg.obj, target=seg.target)
        out.append(Combination(dirs, gripper=grip, form=int(rng.choice(forms)), **fields))
    return out


def detour_pool(
    features: EpisodeFeatures, detour: dict, rng: np.random.Generator, k: int = 3
) -> list[tuple[str, str]]:
    """``[(text, style), ...]`` for a steering detour ``{"direction", "start", "end"}``
    (`steerlab.data.Episode.detours`): ``k`` wordings of its motion and a trace of it; for one
    carrying the held object above another (``"object"``), its net motion, the trace and ``k``
    points at that object; for a still run (`STOP_DIRECTION`), ``k`` wordings of "stop" alone.
    No task, no subtask (the arm is not doing the task)."""
    direction, obj = detour["direction"], detour.get("object")
    if direction == STOP_DIRECTION:
        forms = _choice(rng, range(len(STOP_PHRASES)), k)
        return [(render(Motion(form=int(f))), "motion") for f in forms]
    if obj is None:
        directions = (direction,)
    else:
        directions = net_motion(features.states, detour["start"], detour["end"]).directions
    forms = _choice(rng, range(len(MOTION_VERBS)), k) if directions else []
    pairs = [(render(Motion(directions, form=int(f))), "motion") for f in forms]
    if obj is not None:
        phrase = object_phrase(obj)
        p = features.object_point(phrase, detour["start"])
        if min(p) >= 0:
            verbs = _choice(rng, POINT_VERBS_BY_SKILL["move"], k)
            pairs += [
                (render(Point(v, phrase, p, form=int(f))), "point")
                for v, f in zip(verbs, _choice(rng, range(len(forms_for(Point))), k))
            ]
    n = int(rng.integers(TRACE_POINTS[0], TRACE_POINTS[1] + 1))
    pts = features.gripper_trace(detour["start"], detour["end"], n)
    if pts:
        pairs.append(
            (
                render(Trace(pts, form=int(rng.choice(forms_for(Trace, points=True, goal=False))))),
                "trace",
            )
        )
    return pairs


def segment_pool(
    features: EpisodeFeatures, seg: Segment, task: dict, rng: np.random.Generator
) -> list[tuple[str, str]]:
    """``[(text, style), ...]`` for one segment, deduplicated (the first style of a repeated text
    wins).

    Every style is present when the segment names an object (points need one).
    """
    typed: list[Command] = [
        *subtask_commands(seg, rng),
        *motion_commands(features, seg, rng),
        *trace_commands(features, seg, rng),
        *point_commands(features, seg, rng),
        *combination_commands(features, seg, rng),
    ]
    pairs = [(t, "task") for t in task_commands(features, task, rng)]
    pairs += [(render(c), style_of(c)) for c in typed]
    seen: dict[str, str] = {}
    for text, style in pairs:
        seen.setdefault(text, style)
    return list(seen.items())
