"""A notebook's knobs, checked in its Configuration cell: a value out of range stops the notebook
there, with the valid range named, before any work starts (every notebook, 00-07)."""

from __future__ import annotations

from collections.abc import Collection
from numbers import Real


def _bounds(low, high) -> str:
    if low is not None and high is not None:
        return f"{low}..{high}"
    return f">= {low}" if low is not None else f"<= {high}"


def _choices(choices: list) -> str:
    """Allowed values as text: a run of consecutive integers as ``low..high`` (None beside it)."""
    ints = sorted(c for c in choices if isinstance(c, int) and not isinstance(c, bool))
    rest = [c for c in choices if c not in ints]
    if (
        len(ints) > 3
        and ints == list(range(ints[0], ints[-1] + 1))
        and all(c is None for c in rest)
    ):
        return ("None or " if rest else "") + f"{ints[0]}..{ints[-1]}"
    return repr(choices)


def _problem(name: str, spec: tuple) -> str | None:
    """What is wrong with one knob, or None."""
    if len(spec) == 3:
        value, low, high = spec
        whole = all(isinstance(b, int) for b in (low, high) if b is not None)
        kind = "an integer" if whole else "a number"
        ok_type = isinstance(value, Real) and not isinstance(value, bool)
        if ok_type and whole and not float(value).is_integer():
            ok_type = False
        if not ok_type:
            return f"{name} = {value!r} must be {kind} in {_bounds(low, high)}"
        if (low is not None and value < low) or (high is not None and value > high):
            return f"{name} = {value!r} is out of range: valid {_bounds(low, high)}"
        return None
    if len(spec) == 2:
        value, choices = spec
        choices = list(choices)
        many = isinstance(value, (list, tuple, range))
        items = list(value) if many else [value]
        wrong = [v for v in items if v not in choices]
        if many and not items:
            return f"{name} is empty: give one or more of {_choices(choices)}"
        if wrong:
            what = "items " + ", ".join(map(repr, wrong)) if many else f"= {value!r}"
            return f"{name} {what} not allowed: valid {_choices(choices)}"
        return None
    raise TypeError(f"knobs.check: {name}= wants (value, low, high) or (value, choices)")


def check(**knobs: tuple) -> None:
    """Raise ValueError naming every knob outside its valid range, and that range.

    Each keyword is a knob's name, given as ``(value, low, high)`` for a number (bounds
    inclusive, None for none; integer bounds also refuse a fractional value) or as
    ``(value, choices)`` with ``choices`` a collection of allowed values (a list, tuple or range
    value: every item must be allowed, and at least one given)::

        knobs.check(N_EPISODES=(N_EPISODES, 1, 1000), FAMILY=(FAMILY, sim.FAMILIES))
    """
    for name, spec in knobs.items():
        if not isinstance(spec, tuple) or (len(spec) == 2 and not isinstance(spec[1], Collection)):
            raise TypeError(f"knobs.check: {name}= wants (value, low, high) or (value, choices)")
    problems = [p for p in (_problem(n, s) for n, s in knobs.items()) if p]
    if problems:
        raise ValueError(
            "; ".join(problems) + " (set it in the Configuration cell and run from there)"
        )
