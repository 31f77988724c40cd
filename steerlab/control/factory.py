"""High levels by name, so evaluation workers and the CLI can build them from a string.

Names: ``task`` (the task instruction, once), ``fixed:<command text>`` (one command for
the whole episode). Later high levels register themselves with `register`. A name ending
in ``:learned=<path>`` (``oracle:learned=runs/aff/chooser.json``,
``incontext:offline:learned=...``) gives a high level with a ``chooser`` attribute the
`steerlab.affordance.StyleChooser` saved at ``path``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from steerlab.control.loop import FixedCommand, HighLevel

#: prefix -> builder(argument after the colon or "", seed) -> HighLevel
_BUILDERS: dict[str, Callable[[str, int], HighLevel]] = {
    "task": lambda arg, seed: FixedCommand(None),
    "fixed": lambda arg, seed: FixedCommand(arg),
}


#: prefix -> the module that registers it on import (packages outside steerlab.control)
_PROVIDERS = {"reasoner": "steerlab.reasoner"}


def register(prefix: str, builder: Callable[[str, int], HighLevel]) -> None:
    """Make ``make_high_level(f"{prefix}:arg")`` call ``builder(arg, seed)``."""
    _BUILDERS[prefix] = builder


def make_high_level(name: str, seed: int = 0) -> HighLevel:
    """Build a high level from its name (see the module docstring); unknown names list the known ones."""
    name, learned, path = name.partition(":learned=")
    if learned:
        high = make_high_level(name, seed)
        if getattr(high, "chooser", False) is not None:
            raise ValueError(f"high level {name!r} cannot take a style chooser (':learned=...')")
        from steerlab.affordance import StyleChooser

        high.chooser = StyleChooser.load(path, seed=seed)
        return high
    prefix, _, arg = name.partition(":")
    if prefix not in _BUILDERS and prefix in _PROVIDERS:
        importlib.import_module(_PROVIDERS[prefix])  # e.g. in a fresh evaluation worker
    if prefix not in _BUILDERS:
        raise ValueError(f"unknown high level {name!r}; known: {sorted(_BUILDERS)}")
    return _BUILDERS[prefix](arg, seed)
