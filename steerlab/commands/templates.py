"""The words of the steering-command language: styles, skills, closed verb lists and template
tables.

Each non-task style is worded by a table of templates with ``{slot}`` fields (a command's
``form`` indexes its table); `RESERVED` collects every word the templates use, which an
object phrase may therefore not contain.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import re

from steerlab.conventions import AXES

STYLES = ("task", "subtask", "motion", "trace", "point", "combination")
SKILLS = ("reach", "grasp", "lift", "move", "place", "release", "retreat")
DIRECTIONS = tuple(AXES)  # forward, backward, left, right, up, down (`steerlab.conventions.AXES`)
ROTATIONS = ("rotate clockwise", "rotate counterclockwise", "tilt up", "tilt down")
GRIPPER_ACTIONS = ("open", "close")
#: sides of a target ("to the left of the towel"); also the adjective of a target's twin ("the left
#: plate")
SIDES = ("left", "right")
OPPOSITE = {
    "forward": "backward",
    "left": "right",
    "up": "down",
    "rotate clockwise": "rotate counterclockwise",
    "tilt up": "tilt down",
}
OPPOSITE.update({v: k for k, v in list(OPPOSITE.items())})

#: first words a task-level instruction may start with (the closed verb list)
TASK_VERBS = (
    "arrange",
    "bring",
    "clean",
    "close",
    "collect",
    "cover",
    "drop",
    "empty",
    "fill",
    "flip",
    "fold",
    "gather",
    "get",
    "give",
    "grab",
    "grasp",
    "hand",
    "knock",
    "lift",
    "move",
    "open",
    "pick",
    "place",
    "pull",
    "push",
    "put",
    "reach",
    "release",
    "remove",
    "retreat",
    "set",
    "slide",
    "sort",
    "stack",
    "swap",
    "take",
    "transfer",
    "turn",
    "uncover",
    "wipe",
    "clear",
    "leave",
    "separate",
    "pile",
    "make",
)
MOTION_VERBS = ("move", "go", "shift", "head", "move the gripper", "slide")
STOP_PHRASES = ("stop", "stay still", "hold still", "hold position", "stay put")
#: verb phrases of point and combination commands (the object phrase follows)
POINT_VERBS = (
    "reach for",
    "move to",
    "go to",
    "grasp",
    "grab",
    "pick up",
    "lift",
    "raise",
    "move above",
    "move over",
    "carry it over",
    "bring it above",
    "put it on",
    "put it in",
    "place it on",
    "place it in",
    "lower it onto",
    "lower it into",
    "release it over",
    "release it on",
    "release it in",
    "drop it on",
    "drop it in",
    "move away from",
    "retreat from",
    "move next to",
    "put it next to",
    "place it next to",
    "release it next to",
)
ARTICLES = ("the", "a", "an")

SUBTASK_FORMS: dict[str, tuple[str, ...]] = {
    "reach": (
        "reach for {obj}",
        "approach {obj}",
        "go to {obj}",
        "move toward {obj}",
        "move the gripper to {obj}",
        "reach toward {obj}",
        "get close to {obj}",
    ),
    "grasp": (
        "grasp {obj}",
        "grab {obj}",
        "pick up {obj}",
        "close the gripper on {obj}",
        "take hold of {obj}",
        "firmly grasp {obj}",
        "grip {obj}",
    ),
    "lift": (
        "lift {obj}",
        "lift {obj} up",
        "raise {obj}",
        "lift up {obj}",
        "raise {obj} off the table",
        "lift {obj} off the table",
    ),
    "move": (
        "move {obj} above {target}",
        "carry {obj} over {target}",
        "bring {obj} above {target}",
        "move {obj} over {target}",
        "hold {obj} above {target}",
        "transport {obj} to {target}",
        "carry {obj} toward {target}",
        "move {obj} to the {side} of {target}",
        "carry {obj} to the {side} of {target}",
        "bring {obj} to the {side} of {target}",
        "take {obj} over to the {side} of {target}",
        "move {obj} next to {target}, on its {side}",
    ),
    "place": (
        "put {obj} on {target}",
        "place {obj} on {target}",
        "set {obj} down on {target}",
        "lower {obj} onto {target}",
        "put {obj} down on {target}",
        "drop {obj} onto {target}",
        "put {obj} in {target}",
        "place {obj} in {target}",
        "set {obj} down in {target}",
        "lower {obj} into {target}",
        "put {obj} down in {target}",
        "drop {obj} into {target}",
        "put {obj} down to the {side} of {target}",
        "set {obj} down to the {side} of {target}",
        "place {obj} to the {side} of {target}",
        "lower {obj} to the {side} of {target}",
        "put {obj} down next to {target}, on its {side}",
    ),
    "release": (
        "release {obj}",
        "let go of {obj}",
        "open the gripper to release {obj}",
        "drop {obj}",
        "let {obj} go",
        "ungrasp {obj}",
    ),
    "retreat": (
        "retreat",
        "move away",
        "back away",
        "withdraw the gripper",
        "retreat from {obj}",
        "move away from {obj}",
        "back away from {obj}",
        "pull the gripper away from {obj}",
    ),
}
#: first form of the place skill saying "in"/"into" (earlier ones say "on"/"onto"), and first with
#: a side
PLACE_IN_FIRST, PLACE_SIDE_FIRST = 6, 12
TRACE_FORMS = (
    "move along {points}",
    "move along {points} toward {goal}",
    "follow {points}",
    "follow the path {points} to {goal}",
    "move the gripper through {points}",
    "move through {points} toward {goal}",
    "trace the path {points}",
    "go through {points} to reach {goal}",
    "follow the trajectory {points}",
    "move along {points} to {goal}",
    "follow {points} toward {goal}",
)
POINT_FORMS = (
    "{verb} {obj} at {point}",
    "{verb} {obj} located at {point}",
    "{verb} {obj}, which is at {point}",
    "at {point}, {verb} {obj}",
    "{verb} {obj} found at {point}",
    "{verb} {obj} positioned at {point}",
    "{verb} {obj} at pixel {point}",
)
COMBINATION_FORMS = (
    "move {directions} from {start} to {obj} at {point}",
    "move {directions} from {start} to {verb} {obj} at {point}",
    "move {directions} toward {obj} at {point}",
    "move {directions} from {start} to {point}",
    "move {directions} along {points}",
    "{verb} {obj} at {point} by moving {directions}",
    "move {directions}, then {verb} {obj} at {point}",
    "go {directions} from {start} to {obj} at {point}",
    "{verb} {obj} by moving {directions}",
    "head {directions} toward {obj} at {point}",
    "move {directions} from {start} to put {obj} on {target} at {point}",
    "move {directions} from {start} to put {obj} in {target} at {point}",
)


def _template_words(*tables) -> set[str]:
    words: set[str] = set()
    for table in tables:
        for text in table:
            words.update(w for w in re.split(r"[\s,]+", re.sub(r"\{\w+\}", " ", text)) if w)
    return words


#: what people type for a direction or a rotation, mapped to the grammar's word
DIRECTION_ALIASES = {d: d for d in DIRECTIONS} | {
    "forwards": "forward",
    "backwards": "backward",
    "back": "backward",
    "upward": "up",
    "upwards": "up",
    "downward": "down",
    "downwards": "down",
    "leftward": "left",
    "rightward": "right",
}
ROTATION_ALIASES = {
    ("rotate", "clockwise"): "rotate clockwise",
    ("rotate", "counterclockwise"): "rotate counterclockwise",
    ("rotate", "counter-clockwise"): "rotate counterclockwise",
    ("rotate", "anticlockwise"): "rotate counterclockwise",
    ("tilt", "up"): "tilt up",
    ("tilt", "down"): "tilt down",
}

#: words that may not appear in an object phrase (they delimit the grammar's slots)
RESERVED = frozenset(
    _template_words(
        *SUBTASK_FORMS.values(),
        TRACE_FORMS,
        POINT_FORMS,
        COMBINATION_FORMS,
        MOTION_VERBS,
        STOP_PHRASES,
        POINT_VERBS,
        ROTATIONS,
        DIRECTIONS,
    )
    | set(DIRECTION_ALIASES)
    | {w for pair in ROTATION_ALIASES for w in pair}
    | {"and", "then", "gripper", *GRIPPER_ACTIONS, *ARTICLES}
)
