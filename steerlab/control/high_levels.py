"""Every high level by name: one table, so evaluation workers and the CLI build them from a string.

Names: ``task`` (the task instruction, once), ``fixed:<command text>`` (one command for the
whole episode), ``oracle[:<style>]`` (the scripted oracle, `ORACLE_STYLES`),
``reasoner:<checkpoint>[:...]`` (the learned embodied reasoner), ``incontext:<planner>``
(``offline``, ``saycan``, ``no-reasoning``, ``vlm``, ``vlm-saycan``, ``vlm-no-reasoning``).
A name ending in ``:learned=<path>`` gives a high level with a ``chooser`` attribute the
style chooser saved at ``path`` (`steerlab.affordance.StyleChooser`).

The table names where each builder lives and imports it on first use: the floors above
control (reasoner, in-context planners, affordances) are named here, never imported at
module level, so imports still flow one way and a fresh worker process needs no
registration step.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from steerlab.control.loop import FixedCommand, HighLevel

#: prefix -> "module:function" of its builder(argument after the colon or "", seed) -> HighLevel
HIGH_LEVELS = {
    "task": "steerlab.control.high_levels:task_command",
    "fixed": "steerlab.control.high_levels:fixed_command",
    "oracle": "steerlab.control.oracle:build_oracle",
    "reasoner": "steerlab.reasoner.high_level:build_reasoner_high_level",
    "incontext": "steerlab.incontext.planner:build_planner",
}

#: "module:attribute" of the style chooser class a ``:learned=<path>`` name loads
STYLE_CHOOSER = "steerlab.affordance.chooser:StyleChooser"


def task_command(arg: str, seed: int) -> HighLevel:
    """``task``: the task instruction, once."""
    return FixedCommand(None)


def fixed_command(arg: str, seed: int) -> HighLevel:
    """``fixed:<command text>``: one command for the whole episode."""
    return FixedCommand(arg)


def resolve(target: str):
    """The object a ``"module:attribute"`` string names."""
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)


def builder(prefix: str) -> Callable[[str, int], HighLevel]:
    """The builder of a high-level prefix; unknown prefixes list the known ones."""
    if prefix not in HIGH_LEVELS:
        raise ValueError(f"unknown high level {prefix!r}; known: {sorted(HIGH_LEVELS)}")
    return resolve(HIGH_LEVELS[prefix])


def make_high_level(name: str, seed: int = 0) -> HighLevel:
    """Build a high level from its name (see the module docstring)."""
    name, learned, path = name.partition(":learned=")
    if learned:
        high = make_high_level(name, seed)
        if getattr(high, "chooser", False) is not None:
            raise ValueError(f"high level {name!r} cannot take a style chooser (':learned=...')")
        high.chooser = resolve(STYLE_CHOOSER).load(path, seed=seed)
        return high
    prefix, _, arg = name.partition(":")
    return builder(prefix)(arg, seed)
