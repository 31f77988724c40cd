"""Text tasks on a web scene: the questions a VLM is pretrained on, with their true answers.

Kinds (`QUESTION_KINDS`), asked about the visible objects only (`SceneObject.visible`):

* ``point``: "point at <referring expression>" -> ``[x, y]``, the object's projected centre in
  the 0..255 pixel frame (`steerlab.conventions`); an expression is a name or a synonym,
  colour + name, or the only object of a colour, category or shape;
* ``on``: "is the X on the Y?" -> "yes" / "no" ("in" for bowls, pots and baskets);
* ``count``: "how many Xs are there?" -> a number word (of a kind, a category or a colour).

Questions whose answer *names* an object seen in the image (what is on the table, which object
is left of / right of / nearest to X) are not asked: the tiny VLM did not learn them in its
pretraining budget (a trial answered the most frequent names whatever the image), and what the
reasoner needs from it is a point on a named object.

A name is asked about only when the scene holds one visible object of its kind. Each question
records its ``subject`` (the kind it is about) so evaluation can report held-out kinds apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steerlab.commands.lexer import format_point
from steerlab.vlm.lexicon import CATEGORY_PLURALS, COLOUR_WORDS, KINDS, SPECS
from steerlab.vlm.scenes import Scene, SceneObject

QUESTION_KINDS = ("point", "on", "count")
NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight")
YES, NO = "yes", "no"
#: question forms of each kind; ``{ref}`` is a referring expression, ``{a}`` ``{b}`` names
FORMS = {
    "point": ("point at {ref}.", "point to {ref}.", "where is {ref}?", "find {ref}."),
    "on": ("is the {a} {prep} the {b}?",),
    "count": ("how many {what} are there?", "how many {what} do you see?"),
}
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


def scene_questions(scene: Scene, rng: np.random.Generator) -> list[QA]:
    """Every kind of question on ``scene``: a point per nameable object, up to two ``on`` and
    two ``count`` questions (those the scene supports); seeded by ``rng``."""
    seen, named = scene.visible(), _nameable(scene)
    if not seen:
        return []

    def form(kind: str) -> str:
        return str(rng.choice(FORMS[kind]))

    out = []
    for o in named:
        ref = str(rng.choice(_refs(o, scene)))
        out.append(
            QA("point", form("point").format(ref=ref), format_point(o.pixel), o.kind, o.pixel)
        )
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
