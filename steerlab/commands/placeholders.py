"""Placeholders in command text: ``<the carrot>`` stands for a pixel point still to be found.

A high level that cannot point itself (a human typing, a VLM asked in two turns) writes
``grasp the object at <the carrot>``; whoever can point (a click, a pointing query, a
scene parse) fills each placeholder with ``[x, y]`` before the command reaches the grammar.
"""

from __future__ import annotations

import re

import numpy as np

from steerlab.conventions import COORD_MAX

_PLACEHOLDER = re.compile(r"<([^<>]*)>")


def find_placeholders(command: str) -> list[str]:
    """The ``<description>`` texts in a command, in order (``[]`` if none)."""
    return [m.group(1).strip() for m in _PLACEHOLDER.finditer(command)]


def fill_placeholders(command: str, points: list[tuple[int, int]]) -> str:
    """Replace each ``<description>`` in order by ``[x, y]`` from ``points`` (integers 0..255)."""
    found = find_placeholders(command)
    if len(points) != len(found):
        raise ValueError(
            f"fill_placeholders: {len(found)} placeholders in {command!r} but {len(points)} points"
        )
    for i, p in enumerate(points):
        if len(p) != 2 or not all(
            isinstance(v, (int, np.integer)) and 0 <= v <= COORD_MAX for v in p
        ):
            raise ValueError(
                f"fill_placeholders: points[{i}] = {p!r} is not [x, y] with integers 0..255"
            )
    it = iter(points)
    return _PLACEHOLDER.sub(lambda m: "[{}, {}]".format(*next(it)), command)
