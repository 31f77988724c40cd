"""Text tasks on a web scene: the questions a VLM is pretrained on, with their true answers.

Kinds (`QUESTION_KINDS`), asked about the visible objects only (`SceneObject.visible`):

* ``list``: "what is on the table?" -> the names, left to right ("apple, bowl, hammer");
* ``point``: "point at <referring expression>" -> ``[x, y]``, the object's projected centre in
  the 0..255 pixel frame (`steerlab.conventions`); an expression is a name or a synonym,
  colour + name, or the only object of a colour, category or shape;
* ``left`` / ``right``: "which object is left of the X?" -> the nearest object on that side in
  the image (asked only when one is clearly nearest);
* ``nearest``: "which object is nearest to the X?" -> a name (world distance, clear margin);
* ``on``: "is the X on the Y?" -> "yes" / "no" ("in" for bowls, pots and baskets);
* ``count``: "how many Xs are there?" -> a number word (of a kind, a category or a colour).

A name is asked about only when the scene holds one visible object of its kind. Each question
records its ``subject`` (the kind it is about) so evaluation can report held-out kinds apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from steerlab.commands.lexer import format_point
from steerlab.vlm.lexicon import CATEGORY_PLURALS, COLOUR_WORDS, KINDS, SPECS
from steerlab.vlm.scenes import Scene, SceneObject

QUESTION_KINDS = ("list", "point", "left", "right", "nearest", "on", "count")
NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight")
YES, NO = "yes", "no"
#: question forms of each kind; ``{ref}`` is a referring expression, ``{a}`` ``{b}`` names
FORMS = {
    "list": (
        "what is on the table?",
        "what objects do you see?",
        "list the objects on the table.",
        "name everything on the table.",
    ),
    "point": ("point at {ref}.", "point to {ref}.", "where is {ref}?", "find {ref}."),
    "left": ("which object is left of the {a}?", "what is to the left of the {a}?"),
    "right": ("which object is right of the {a}?", "what is to the right of the {a}?"),
    "nearest": ("which object is nearest to the {a}?", "what is closest to the {a}?"),
    "on": ("is the {a} {prep} the {b}?",),
    "count": ("how many {what} are there?", "how many {what} do you see?"),
}
SIDE_MARGIN = 8  # px: an object is left of X when its x is this much smaller
CLEAR = 12  # px (sides) / 1.2 cm (nearest): how much nearer the answer is than the runner-up
_IN = ("bowl", "pot", "basket")


@dataclass(frozen=True)
class QA:
    """One question on one scene: ``kind`` of `QUESTION_KINDS`, the text, the answer text, the
    kind the question is about (``""`` for ``list``) and, for ``point``, the answer ``[x, y]``."""

    kind: str
    question: str
    answer: str
    subject: str = ""
    point: tuple[int, int] | None = None


def question_words() -> list[str]:
    """Texts holding every word a question or answer can use: the forms, every kind's words,
    the colour, shape, category and number words (what a vocabulary must cover)."""
    texts = [f for forms in FORMS.values() for f in forms]
    texts = [t.replace("{", " ").replace("}", " ") for t in texts] + ["in on object yes no"]
    for w in KINDS.values():
        texts += [w.name, w.plural, *w.synonyms, w.colour, w.shape, w.category]
    return [*texts, *CATEGORY_PLURALS.values(), *COLOUR_WORDS, *NUMBERS]


def point_question(phrase: str) -> str:
    """The plain pointing question for an object phrase: ``"point at the <phrase>."``."""
    return f"point at the {phrase}."


def _nameable(scene: Scene) -> list[SceneObject]:
    seen = scene.visible()
    counts = {k: sum(o.kind == k for o in seen) for k in {o.kind for o in seen}}
    return [o for o in seen if counts[o.kind] == 1]


def _left_to_right(objs: list[SceneObject]) -> str:
    return ", ".join(o.label for o in sorted(objs, key=lambda o: (o.pixel[0], o.pixel[1])))


def _refs(obj: SceneObject, scene: Scene) -> list[str]:
    """Referring expressions that pick out ``obj`` alone among the visible objects (the plain
    name repeated so that it is drawn half the time)."""
    words = KINDS[obj.kind]
    seen = scene.visible()
    refs = [f"the {s}" for s in words.synonyms]
    if obj.colour not in words.name.split():
        refs.append(f"the {obj.colour} {words.name}")
    if sum(o.colour == obj.colour for o in seen) == 1:
        refs.append(f"the {obj.colour} object")
    if sum(KINDS[o.kind].shape == words.shape for o in seen) == 1:
        refs.append(f"the {words.shape} object")
    if sum(KINDS[o.kind].category == words.category for o in seen) == 1:
        refs.append(f"the {words.category}")
    return [f"the {words.name}"] * max(1, len(refs)) + refs  # the plain name half the time


def _side(anchor: SceneObject, others: list[SceneObject], side: str) -> SceneObject | None:
    sign = -1 if side == "left" else 1
    cand = [o for o in others if sign * (o.pixel[0] - anchor.pixel[0]) > SIDE_MARGIN]
    dist = sorted((math.dist(o.pixel, anchor.pixel), i) for i, o in enumerate(cand))
    if not dist or (len(dist) > 1 and dist[1][0] - dist[0][0] < CLEAR):
        return None
    return cand[dist[0][1]]


def _nearest(anchor: SceneObject, others: list[SceneObject]) -> SceneObject | None:
    dist = sorted((math.dist(o.pos[:2], anchor.pos[:2]), i) for i, o in enumerate(others))
    if not dist or (len(dist) > 1 and dist[1][0] - dist[0][0] < CLEAR / 1000):
        return None
    return others[dist[0][1]]


def scene_questions(scene: Scene, rng: np.random.Generator) -> list[QA]:
    """Every kind of question on ``scene``: one list, a point per nameable object, up to two of
    each other kind (those the scene supports); seeded by ``rng``."""
    seen, named = scene.visible(), _nameable(scene)
    if not seen:
        return []

    def form(kind: str) -> str:
        return str(rng.choice(FORMS[kind]))

    out = [QA("list", form("list"), _left_to_right(seen))]
    for o in named:
        ref = str(rng.choice(_refs(o, scene)))
        out.append(
            QA("point", form("point").format(ref=ref), format_point(o.pixel), o.kind, o.pixel)
        )
    for kind in ("left", "right", "nearest"):
        anchors = [int(i) for i in rng.permutation(len(named))]
        asked = 0
        for i in anchors:
            a = named[i]
            others = [o for o in named if o is not a]
            hit = _nearest(a, others) if kind == "nearest" else _side(a, others, kind)
            if hit is not None:
                out.append(QA(kind, form(kind).format(a=a.label), hit.label, a.kind))
                asked += 1
            if asked == 2:
                break
    out += _on_questions(named, rng)
    out += _count_questions(seen, rng)
    return out


def _on_questions(named: list[SceneObject], rng) -> list[QA]:
    supports = [o for o in named if SPECS[o.kind].role == "target" and o.support is None]
    things = [o for o in named if o not in supports]
    if not supports or not things:
        return []
    by_name = {o.name: o for o in named}
    pairs_yes = [(t, by_name[t.support]) for t in things if t.support in by_name]
    pairs_no = [(t, s) for t in things for s in supports if t.support != s.name]
    out = []
    for pairs, answer in ((pairs_yes, YES), (pairs_no, NO)):
        if pairs:
            t, s = pairs[int(rng.integers(len(pairs)))]
            prep = "in" if s.kind in _IN else "on"
            text = FORMS["on"][0].format(a=t.label, prep=prep, b=s.label)
            out.append(QA("on", text, answer, t.kind))
    return out


def _count_questions(seen: list[SceneObject], rng) -> list[QA]:
    kinds = sorted({o.kind for o in seen})
    options = [("kind", k) for k in kinds]
    options += [("kind", str(rng.choice(sorted(set(KINDS) - set(kinds)))))]  # one absent kind
    options += [("category", c) for c in CATEGORY_PLURALS] + [("colour", c) for c in COLOUR_WORDS]
    out = []
    for i in rng.choice(len(options), size=2, replace=False):
        what, value = options[int(i)]
        if what == "kind":
            n, text, subject = sum(o.kind == value for o in seen), KINDS[value].plural, value
        elif what == "category":
            n = sum(KINDS[o.kind].category == value for o in seen)
            text, subject = CATEGORY_PLURALS[value], ""
        else:
            n, text, subject = sum(o.colour == value for o in seen), f"{value} objects", ""
        if n < len(NUMBERS):
            out.append(
                QA("count", str(rng.choice(FORMS["count"])).format(what=text), NUMBERS[n], subject)
            )
    return out
