"""`parse`: command text to a typed command, strictly, with errors that say what and where.

Accepted text is what `render` emits, in any letter case, with any spacing and with or
without trailing periods; plus a few things people type that mean the same: no article
before an object ("grasp carrot"), "open gripper" for "open the gripper", directions
separated by spaces or commas ("move left down"), "then" or ", " between motion clauses,
"forwards"/"back"/"upward"... for the six directions. Everything else raises
`CommandSyntaxError` naming the first token that cannot be read and its column.

How a text is classified: a text that fits a template of the subtask, point, trace or
combination style is that style; a chain of motion clauses (or a stop phrase) is a
motion; any other text is a *task* if it starts with a verb from `TASK_VERBS`, has no
points, does not continue a motion verb with a direction ("move left ..." is a motion) and
does not end on a connective ("at", "to", "and", ...). So a task instruction that reads
exactly like a subtask ("put the carrot on the plate") parses as that `Subtask`: both
mean the same to the policy.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import re
from functools import cache, lru_cache

from steerlab.commands import grammar as g
from steerlab.commands.lexer import CommandSyntaxError, Token, tokenize

_DIR_ALIASES, _ROT_ALIASES = g.DIRECTION_ALIASES, g.ROTATION_ALIASES
_SEPARATORS = ((",", "then"), (",", "and"), ("and", "then"), (",",), ("and",), ("then",))
_DANGLING = frozenset(
    "at to from on in onto into above over toward towards along through by with of "
    "and then the a an for".split()
)
_MOTION_FIRST = frozenset(v.split()[0] for v in g.MOTION_VERBS)
_SLOT_KIND = {
    "obj": "phrase",
    "target": "phrase",
    "goal": "phrase",
    "point": "point",
    "start": "point",
    "points": "points",
    "directions": "dirs",
    "verb": "verb",
    "side": "side",
}


class _Failure:
    """The furthest token index any alternative reached, and what was expected there."""

    def __init__(self):
        self.pos, self.expected, self.message = -1, set(), None

    def note(self, pos: int, expected: str, message: tuple[str, int] | None = None) -> None:
        """Record that ``expected`` was wanted at token ``pos``; ``message`` = (full text, column)
        overrides."""
        if pos > self.pos:
            self.pos, self.expected, self.message = pos, {expected}, message
        elif pos == self.pos:
            self.expected.add(expected)
            self.message = self.message or message


def _word(toks: list[Token], i: int) -> str | None:
    return toks[i].text if i < len(toks) and toks[i].kind == "word" else None


def _free(toks, k) -> bool:
    return _word(toks, k) is not None and toks[k].text not in g.RESERVED


def _phrase(toks, i, fail):
    j = i + 1 if _word(toks, i) in g.ARTICLES else i
    k = j + 1 if _word(toks, j) in g.SIDES and _free(toks, j + 1) else j  # "the left plate"
    while k - j < 4 and _free(toks, k):
        k += 1
    if k == j:
        fail.note(j, "an object name")
    for e in range(k, j, -1):
        yield " ".join(t.text for t in toks[j:e]), e


def _side(toks, i, fail):
    if _word(toks, i) in g.SIDES:
        yield toks[i].text, i + 1
    else:
        fail.note(i, "'left' or 'right'")


def _point(toks, i, fail):
    if i < len(toks) and toks[i].kind == "point":
        yield toks[i].value, i + 1
    else:
        fail.note(i, "a point [x, y]")


def _points(toks, i, fail):
    if not (i < len(toks) and toks[i].kind == "point"):
        fail.note(i, "a point [x, y]")
        return
    pts, ends, j = [toks[i].value], [i + 1], i + 1
    while True:
        k = j + 1 if j < len(toks) and (toks[j].kind == "comma" or toks[j].text == "and") else j
        if k < len(toks) and toks[k].kind == "point":
            pts.append(toks[k].value)
            j = k + 1
            ends.append(j)
        else:
            break
    if len(pts) == 1:
        fail.note(
            j,
            "a second point",
            (
                f"the trace at column {toks[i].col} has only one point; a trace needs at least 2",
                toks[i].col,
            ),
        )
        return
    for c in range(len(pts), 1, -1):
        yield tuple(pts[:c]), ends[c - 1]


def _dirs(toks, i, fail):
    out, ends, j = [], [], i
    while True:
        k = (
            j + 1
            if out and j < len(toks) and (toks[j].kind == "comma" or toks[j].text == "and")
            else j
        )
        d = _DIR_ALIASES.get(_word(toks, k))
        if d is None:
            if not out:
                fail.note(k, "a direction (forward, backward, left, right, up, down)")
            break
        clash = [o for o in out if o in (d, g.OPPOSITE[d])]
        if clash:
            fail.note(
                k,
                "a direction",
                (
                    f"direction {toks[k].text!r} at column {toks[k].col} "
                    f"repeats or contradicts {clash[0]!r}",
                    toks[k].col,
                ),
            )
            break
        out.append(d)
        j = k + 1
        ends.append(j)
    for c in range(len(out), 0, -1):
        yield tuple(out[:c]), ends[c - 1]


def _verb(toks, i, fail):
    found = False
    for verb in _POINT_VERBS_LONGEST_FIRST:
        words = verb.split()
        if all(_word(toks, i + k) == w for k, w in enumerate(words)):
            found = True
            yield verb, i + len(words)
    if not found:
        fail.note(i, "a verb such as 'grasp' or 'move to'")


def _grip(toks, i, fail):
    """``(action, terse)`` for "open [the] gripper" / "close [the] gripper"."""
    action = _word(toks, i)
    if action in g.GRIPPER_ACTIONS:
        j = i + 2 if _word(toks, i + 1) == "the" else i + 1
        if _word(toks, j) == "gripper":
            yield (action, j == i + 1), j + 1
            return
        fail.note(j, "'gripper'")
        return
    fail.note(i, "'open the gripper' or 'close the gripper'")


def _separators(toks, i):
    for sep in _SEPARATORS:
        if all(i + k < len(toks) and toks[i + k].text == s for k, s in enumerate(sep)):
            yield i + len(sep)


_MATCHERS = {
    "phrase": _phrase,
    "point": _point,
    "points": _points,
    "dirs": _dirs,
    "verb": _verb,
    "side": _side,
}
_POINT_VERBS_LONGEST_FIRST = sorted(g.POINT_VERBS, key=lambda v: -len(v.split()))


@cache
def _compiled() -> dict[str, list]:
    """Templates as ``(cls, fixed fields, parts)``, indexed by the first word they can start
    with."""
    entries = [
        (g.Subtask, {"skill": s, "form": f}, t)
        for s, ts in g.SUBTASK_FORMS.items()
        for f, t in enumerate(ts)
    ]
    for cls, table in (
        (g.Point, g.POINT_FORMS),
        (g.Trace, g.TRACE_FORMS),
        (g.Combination, g.COMBINATION_FORMS),
    ):
        entries += [(cls, {"form": f}, t) for f, t in enumerate(table)]
    index: dict[str, list] = {}
    for cls, fixed, template in entries:
        parts = re.findall(r"\{\w+\}|,|[a-z'-]+", template)
        first = parts[0]
        starts = {v.split()[0] for v in g.POINT_VERBS} if first == "{verb}" else {first}
        for word in starts:
            index.setdefault(word, []).append((cls, fixed, tuple(parts)))
    return index


def _match(parts, k, toks, i, values, fail, cls):
    if k == len(parts):
        if i == len(toks):
            return values
        if "gripper" in cls.__dataclass_fields__ and "gripper" not in values:
            for j in _separators(toks, i):
                for (action, _), e in _grip(toks, j, fail):
                    if e == len(toks):
                        return {**values, "gripper": action}
        fail.note(i, "the end of the command")
        return None
    part = parts[k]
    if part[0] == "{":
        name = part[1:-1]
        for value, j in _MATCHERS[_SLOT_KIND[name]](toks, i, fail):
            found = _match(parts, k + 1, toks, j, {**values, name: value}, fail, cls)
            if found is not None:
                return found
        return None
    if i < len(toks) and toks[i].text == part:
        return _match(parts, k + 1, toks, i + 1, values, fail, cls)
    fail.note(i, repr(part))
    return None


def _match_motion(toks, fail) -> g.Motion | None:
    words = [t.text for t in toks]
    for form, phrase in enumerate(g.STOP_PHRASES):
        if words == phrase.split():
            return g.Motion(form=form)
    fields: dict = {"rotations": []}
    i = 0
    while True:
        j = _motion_clause(toks, i, fields, fail)
        if j is None:
            return None
        if j == len(toks):
            break
        nxt = next(iter(_separators(toks, j)), None)
        if nxt is None:
            fail.note(j, "',', 'and' or 'then' before the next motion")
            return None
        i = nxt
    return g.Motion(
        directions=fields.get("directions", ()),
        rotations=tuple(fields["rotations"]),
        gripper=fields.get("gripper"),
        form=fields.get("form", 0),
        terse=fields.get("terse", False),
    )


def _motion_clause(toks, i, fields, fail) -> int | None:
    """Read one clause at ``i`` into ``fields``; return the index after it, or None."""
    if "directions" not in fields:
        for form, verb in sorted(enumerate(g.MOTION_VERBS), key=lambda fv: -len(fv[1].split())):
            vw = verb.split()
            if all(_word(toks, i + k) == w for k, w in enumerate(vw)):
                for dirs, j in _dirs(toks, i + len(vw), fail):
                    fields.update(directions=dirs, form=form)
                    return j
    pair = (_word(toks, i), _word(toks, i + 1))
    if pair in _ROT_ALIASES:
        rot = _ROT_ALIASES[pair]
        if rot in fields["rotations"] or g.OPPOSITE[rot] in fields["rotations"]:
            fail.note(
                i,
                "a new rotation",
                (
                    f"rotation {rot!r} at column {toks[i].col} repeats or contradicts an earlier "
                    "one",
                    toks[i].col,
                ),
            )
            return None
        fields["rotations"].append(rot)
        return i + 2
    if "gripper" not in fields:
        for (action, terse), j in _grip(toks, i, fail):
            fields.update(gripper=action, terse=terse)
            return j
    fail.note(i, "a motion ('move left', 'rotate clockwise', 'close the gripper')")
    return None


def _match_task(toks, fail) -> g.Task | None:
    if toks[0].text not in g.TASK_VERBS or any(t.kind == "point" for t in toks):
        return None
    if len(toks) < 2:
        fail.note(1, "more words after the verb")
        return None
    if toks[0].text in _MOTION_FIRST and (
        toks[1].text in _DIR_ALIASES or toks[1].text in ("along", "through")
    ):
        return None  # a malformed motion or trace, not a task
    if toks[-1].kind == "comma" or toks[-1].text in _DANGLING:
        fail.note(len(toks), f"more words after {toks[-1].text!r}")
        return None
    return g.Task(" ".join(t.text for t in toks).replace(" ,", ","))


@lru_cache(maxsize=1)
def known_first_words() -> frozenset[str]:
    """Every word a command may start with."""
    return (
        frozenset(_compiled())
        | set(g.TASK_VERBS)
        | {v.split()[0] for v in g.MOTION_VERBS + g.STOP_PHRASES}
        | {"rotate", "tilt", *g.GRIPPER_ACTIONS}
    )


def parse(text: str) -> g.Command:
    """Typed command of ``text``; raises `CommandSyntaxError` (a ValueError) with the column."""
    toks = tokenize(text)
    first = toks[0]
    if first.kind != "word":
        raise CommandSyntaxError(
            f"a command starts with a verb, found {first.text!r} at column {first.col}", first.col
        )
    if first.text not in known_first_words():
        raise CommandSyntaxError(
            f"unknown verb {first.text!r} at column {first.col}; a command starts with one of: "
            + ", ".join(sorted(known_first_words())),
            first.col,
        )
    fail = _Failure()
    for cls, fixed, parts in _compiled().get(first.text, ()):
        values = _match(parts, 0, toks, 0, {}, fail, cls)
        if values is not None:
            try:
                return cls(**fixed, **values)
            except ValueError as exc:
                raise CommandSyntaxError(f"{text!r}: {exc}", first.col) from None
    for matcher in (_match_motion, _match_task):
        cmd = matcher(toks, fail)
        if cmd is not None:
            return cmd
    raise _error(toks, fail)


def _error(toks: list[Token], fail: _Failure) -> CommandSyntaxError:
    pos = max(fail.pos, 0)
    expected = " or ".join(sorted(fail.expected)) or "a command"
    if pos < len(toks):
        tok = toks[pos]
        where, col = f"unexpected {tok.text!r} at column {tok.col}", tok.col
    else:
        last = toks[-1]
        col = last.col + len(last.text)
        where = f"the command ends too early at column {col}"
    if fail.message:
        return CommandSyntaxError(*fail.message)
    return CommandSyntaxError(f"{where}; expected {expected}", col)
