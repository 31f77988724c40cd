"""What a high level can see when it picks a steering style: the `Situation` and its bucket key.

A situation holds the task text, the current subtask (skill and object phrase), what the
scene parse shows (how many objects are visible, whether the object is, and its pixel)
and the recent history (how many commands for this subtask made no progress, and the
style of the last one). Four flags summarise it for the chooser, the axes of the paper's
findings: ``novel`` (a word of the object's name is not in the policy's vocabulary),
``relation`` (the task names a side, "left" or "right"), ``raised`` (the target stands on
a pedestal: a VLM sees it in the image; the segmentation parse does not, so it is read
from the task) and ``stalled`` (the last command for this subtask made no progress).

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from steerlab.commands import Combination, Point, Subtask, parse
from steerlab.commands.generate import POINT_VERBS_BY_SKILL
from steerlab.sim import HELD_OUT_NAMES

FLAGS = ("novel", "relation", "raised", "stalled")
#: flag -> its words in a row label of the heat map
FLAG_LABELS = {
    "novel": "novel object",
    "relation": "left/right",
    "raised": "raised target",
    "stalled": "stalled",
}
SIDE_WORDS = frozenset({"left", "right"})
#: point verb -> the skill it says (the first skill listing a verb wins: "drop it on" is a place)
VERB_SKILL = {}
for _key, _verbs in POINT_VERBS_BY_SKILL.items():
    for _verb in _verbs:
        VERB_SKILL.setdefault(_verb, _key.split("/")[0])


@dataclass(frozen=True)
class Situation:
    """One decision point of a high level (JSON-able with `to_dict`)."""

    task: str  # the instruction
    skill: str | None  # the subtask's skill (None: the high level cannot tell)
    obj: str | None  # the subtask's object phrase ("green block")
    novel: bool
    relation: bool
    raised: bool
    stalls: int = 0  # commands for this subtask that made no progress
    last_style: str | None = None  # style of the previous command
    objects: int | None = None  # objects the scene parse sees (None: no parse)
    visible: bool | None = None  # whether it sees the subtask's object
    point: tuple[int, int] | None = None  # the object's pixel [x, y] in 0..255

    @property
    def stalled(self) -> bool:
        return self.stalls > 0

    def flags(self) -> tuple[str, ...]:
        """The `FLAGS` that hold here."""
        return tuple(f for f in FLAGS if getattr(self, f))

    def context(self) -> str:
        """The bucket without the skill: ``"novel,stalled"``, or ``"familiar"`` when no flag
        holds."""
        return ",".join(self.flags()) or "familiar"

    def key(self) -> str:
        """The finest bucket: ``"grasp|novel,stalled"`` (``"?|..."`` when the skill is unknown)."""
        return f"{self.skill or '?'}|{self.context()}"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Situation:
        """Inverse of `to_dict`; raises ValueError naming a missing or unknown field."""
        if not isinstance(d, dict):
            raise ValueError(f"Situation.from_dict: want a dict, got {type(d).__name__}")
        fields = set(cls.__dataclass_fields__)
        unknown, missing = set(d) - fields, {"task", "skill", "obj", *FLAGS[:3]} - set(d)
        if unknown or missing:
            raise ValueError(
                f"Situation.from_dict: unknown fields {sorted(unknown)}, missing {sorted(missing)}"
            )
        point = d.get("point")
        return cls(**{**d, "point": tuple(point) if point is not None else None})


def context_label(context: str) -> str:
    """Readable row label of a context key: ``"novel,stalled"`` -> ``"novel object · stalled"``."""
    return (
        "familiar"
        if context == "familiar"
        else " · ".join(FLAG_LABELS[f] for f in context.split(","))
    )


def known(phrase: str, vocabulary=None) -> bool:
    """Whether every word of an object phrase is in the policy's ``vocabulary`` (word set);
    without one, whether the name is not a held-out name of the semantic split."""
    words = phrase.replace("_", " ").split()
    if vocabulary is None:
        return "_".join(words) not in HELD_OUT_NAMES
    return all(w in vocabulary for w in words)


def skill_of(command: str) -> str | None:
    """The skill a command names (subtasks, points, combinations with a verb), else None."""
    try:
        cmd = parse(command)
    except ValueError:
        return None
    if isinstance(cmd, Subtask):
        return cmd.skill
    if isinstance(cmd, (Point, Combination)) and cmd.verb is not None:
        return VERB_SKILL.get(cmd.verb)
    return None


def observe(
    env,
    skill: str | None,
    obj: str | None,
    stalls: int = 0,
    last_style: str | None = None,
    vocabulary=None,
    obs: dict | None = None,
) -> Situation:
    """The `Situation` in a `steerlab.sim.SteerEnv` now, for a subtask ``skill`` on ``obj``
    (a scene name or phrase); the scene parse needs an env that renders (else its fields are
    None)."""
    phrase = obj.replace("_", " ") if obj else None
    task = env.task.instruction
    objects = visible = point = None
    if env.render_images:
        from steerlab.incontext import scene_from_env

        scene = scene_from_env(env, obs)
        objects = len(scene.objects)
        seen = scene.find(phrase) if phrase else None
        visible, point = seen is not None, seen.point if seen is not None else None
    return Situation(
        task=task,
        skill=skill,
        obj=phrase,
        novel=bool(phrase) and not known(phrase, vocabulary),
        relation=bool(SIDE_WORDS & set(task.split())),
        raised=bool(env.task.raised),
        stalls=int(stalls),
        last_style=last_style,
        objects=objects,
        visible=visible,
        point=point,
    )
