"""The paraphraser hook: rewrite command texts with another wording (an LLM, or templates offline).

A `Paraphraser` is anything with ``rewrite(command_text, rng) -> list[str]``; the paper
used Gemini. Its outputs go through `parse`: a rewrite that does not parse is dropped and counted
(and the labeller drops, and counts, any text naming a held-out object), so a plugged-in
model can never put text outside the grammar into the training data.

`TemplateParaphraser`, the offline default, parses a command and renders it with other
surface forms of the same meaning (another template, verb or gripper wording).

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from typing import Protocol, runtime_checkable

import numpy as np

from steerlab.commands.grammar import (
    MOTION_VERBS,
    Command,
    Motion,
    Subtask,
    Task,
    forms_for,
    place_group,
    render,
    style_of,
)
from steerlab.commands.lexer import CommandSyntaxError
from steerlab.commands.parser import parse


@runtime_checkable
class Paraphraser(Protocol):
    """Rewrites one command text into zero or more texts meant to say the same thing."""

    def rewrite(self, command_text: str, rng: np.random.Generator) -> list[str]: ...


def surface_variants(cmd: Command) -> list[Command]:
    """Every other wording of ``cmd`` the grammar has (same `meaning`, other surface fields)."""
    if isinstance(cmd, Task):
        return []
    if isinstance(cmd, Motion):
        verbs = range(len(MOTION_VERBS)) if cmd.directions else [cmd.form]
        terse = (False, True) if cmd.gripper else (False,)
        out = [replace(cmd, form=f, terse=t) for f in verbs for t in terse]
    elif isinstance(cmd, Subtask):
        forms = forms_for(Subtask, skill=cmd.skill, obj=cmd.obj, target=cmd.target, side=cmd.side)
        out = [
            replace(cmd, form=f)
            for f in forms
            if place_group(cmd.skill, f) == place_group(cmd.skill, cmd.form)
        ]
    else:
        slots = {
            k: getattr(cmd, k)
            for k in ("start", "verb", "obj", "target", "point", "points", "goal")
            if hasattr(cmd, k)
        }
        forms = forms_for(type(cmd), **slots)
        out = [replace(cmd, form=f) for f in forms]
    return [c for c in out if c != cmd]


class TemplateParaphraser:
    """Offline paraphraser: ``k`` other template wordings of a command (none for task texts)."""

    def __init__(self, k: int = 1):
        if k < 1:
            raise ValueError(f"TemplateParaphraser: k must be >= 1, got {k}")
        self.k = k

    def rewrite(self, command_text: str, rng: np.random.Generator) -> list[str]:
        variants = surface_variants(parse(command_text))
        idx = rng.permutation(len(variants))[: self.k]
        return [render(variants[i]) for i in idx]


def paraphrase_pool(
    pool: list[tuple[str, str]], paraphraser: Paraphraser, rng: np.random.Generator
) -> tuple[list[tuple[str, str]], int]:
    """Add the paraphraser's rewrites of every ``(text, style)`` entry; return the pool and how many
    did not parse.

    Rewrites are stored as the grammar renders them; one that repeats an entry is merged.
    A rewrite takes the style it parses as, except that a task-level or subtask-like
    rewrite of a task entry stays "task".
    """
    seen = {text for text, _ in pool}
    out, unparsable = list(pool), 0
    for text, style in pool:
        for new in _as_texts(paraphraser.rewrite(text, rng)):
            try:
                parsed = parse(new)
            except CommandSyntaxError:
                unparsable += 1
                continue
            canonical = render(parsed)
            if canonical not in seen:
                seen.add(canonical)
                parsed_style = style_of(parsed)
                keep_task = style == "task" and parsed_style in ("task", "subtask")
                out.append((canonical, "task" if keep_task else parsed_style))
    return out, unparsable


def _as_texts(items: Iterable) -> list[str]:
    """Only the str entries of a rewrite result (an LLM client may hand back anything)."""
    return [t for t in (items or []) if isinstance(t, str)]
