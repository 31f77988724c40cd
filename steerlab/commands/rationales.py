"""Rationales: for each subtask, a sentence or two on why it is the right next step.

The paper asks Gemini, given a subtask's first frame, the task and the subtasks so far,
to explain why this subtask makes progress. Here the same three inputs are read from the
features: the task text, the scene at the segment's start (where the focus object lies
relative to the gripper, whether it is held, the other objects on the table) and the
progress (the segments before). Wording is drawn from a `numpy.random.Generator`.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from steerlab.commands.features import IN_TARGETS, EpisodeFeatures, Segment

_DONE = {  # past-tense phrase of a finished segment
    "reach": "reached the {obj}",
    "grasp": "grasped the {obj}",
    "lift": "lifted the {obj}",
    "move": "carried the {obj} {over}",
    "place": "lowered the {obj} {onto}",
    "release": "released the {obj}",
    "retreat": "moved away",
}
_WHY = {
    "reach": (
        "The gripper is empty and the {obj} lies {rel_it}, so the robot first moves to the {obj}.",
        "Nothing is held yet; to {task}, the gripper must get to the {obj}, which is {rel_it}.",
    ),
    "grasp": (
        "The gripper is at the {obj} but not holding it; closing it secures the {obj} so it can "
        "be carried.",
        "With the fingers around the {obj}, the next step is to close them on it.",
    ),
    "lift": (
        "The {obj} is held; raising it clear of the table lets it be carried without dragging.",
        "Now that the gripper holds the {obj}, lifting it keeps it from bumping into the {others} "
        "on the way.",
    ),
    "move": (
        "The {obj} is lifted and the {target} lies {rel_gripper}, so the robot carries it {over}.",
        "To {task}, the lifted {obj} must now travel {over}; the {target} is {rel_gripper}.",
    ),
    "place": (
        "The {obj} is {over}; lowering it {onto} is what the task asks for.",
        "With the {obj} held {over}, the robot brings it down {onto}.",
    ),
    "release": (
        "The {obj} rests {onto}; opening the gripper lets go of it.",
        "The {obj} is in place {onto}, so the gripper opens to release it.",
    ),
    "retreat": (
        "The {obj} is {onto} and the gripper is open, so the task is done; moving away "
        "avoids knocking it over.",
        "Nothing is left to do but back off, leaving the {obj} {onto}.",
    ),
}


def _where(seg: Segment) -> dict[str, str]:
    """Where a segment's object goes: ``over`` while carried, ``onto`` once put down."""
    target = seg.target or "target"
    if seg.side:
        beside = f"to the {seg.side} of the {target}"
        return {"over": beside, "onto": beside}
    return {
        "over": f"above the {target}",
        "onto": f"{'in' if target in IN_TARGETS else 'on'} the {target}",
    }


def relation(delta_xy: np.ndarray, min_dist: float = 0.02) -> str:
    """Base-frame offset (dx forward, dy left; m) -> "ahead and to the left", "right below", ..."""
    dx, dy = float(delta_xy[0]), float(delta_xy[1])
    parts = []
    if abs(dx) >= min_dist and abs(dx) >= 0.4 * abs(dy):
        parts.append("ahead" if dx > 0 else "behind")
    if abs(dy) >= min_dist and abs(dy) >= 0.4 * abs(dx):
        parts.append("to the left" if dy > 0 else "to the right")
    return " and ".join(parts) if parts else "right below"


def _others(features: EpisodeFeatures, segments: list[Segment], hide) -> list[str]:
    """Objects on the table that no segment involves (distractors), except those ``hide``
    rejects."""
    used = {name for s in segments for name in (s.obj, s.target)}
    return [o for o in features.objects if o not in used and not hide(o)]


def _steps(segments: list[Segment]) -> list[str]:
    """Past-tense phrases of consecutive segments, "it" for an object just named."""
    done, last_obj = [], None
    for s in segments:
        obj = "it" if s.obj == last_obj else f"the {s.obj or 'object'}"
        last_obj = s.obj
        done.append(_DONE[s.skill].replace("the {obj}", obj).format(**_where(s)))
    return done


def _join(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _progress(segments: list[Segment]) -> str:
    """What the segments before this one did: finished pick-and-place cycles in one phrase each
    (a repeated object means the earlier attempt did not finish), the current cycle step by step."""
    cycles, current = [], []
    for s in segments:
        current.append(s)
        if s.skill == "retreat":
            cycles.append(current)
            current = []
    now_obj = segments[-1].obj if segments else None
    parts = []
    for cycle in cycles:
        obj = cycle[0].obj or "object"
        place = [s for s in cycle if s.skill == "place"]
        if obj == now_obj or any(c[0].obj == obj for c in cycles[cycles.index(cycle) + 1 :]):
            parts.append(f"made one attempt with the {obj} that did not finish the job")
        elif place:
            parts.append(f"put the {obj} {_where(place[0])['onto']}")
    text = f"So far the robot has {_join(parts)}." if parts else ""
    if current:
        steps = _join(_steps(current))
        text += f" {'It has now' if parts else 'So far the robot has'} {steps}."
    return text.strip()


def rationale(
    features: EpisodeFeatures,
    k: int,
    rng: np.random.Generator,
    segments: list[Segment] | None = None,
    hide: Callable[[str], bool] = lambda name: False,
) -> str:
    """Why segment ``k`` of ``segments`` (default: the episode's) is the right next step.

    Distractors for which ``hide(name)`` is true (held-out objects) are never mentioned.
    """
    segments = features.segments if segments is None else segments
    seg = segments[k]
    obj = seg.obj or "object"
    target = seg.target or "target"
    focus = seg.target if seg.skill == "move" and seg.target else seg.obj
    rel = "right below"
    if focus in features.objects:
        i = features.object_index(focus)
        rel = relation(features.object_pos[seg.start, i, :2] - features.states[seg.start, :2])
    others = _others(features, segments, hide)
    values = dict(
        obj=obj,
        target=target,
        task=features.instruction.lower().rstrip("."),
        others=" and the ".join(others) or "other objects",
        **_where(seg),
        rel_it=f"{rel} it" if rel == "right below" else f"{rel} of it",
        rel_gripper=f"{rel} the gripper" if rel == "right below" else f"{rel} of the gripper",
    )
    why = str(rng.choice(_WHY[seg.skill])).format(**values)
    progress = _progress(segments[:k])
    if progress:
        why = f"{progress} {why}"
    elif others and rng.random() < 0.5:
        why += (
            f" The {' and the '.join(others)} {'is' if len(others) == 1 else 'are'} not part "
            "of the task."
        )
    return why
