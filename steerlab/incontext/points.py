"""How real VLMs write a point, converted to and from ours (``[x, y]``, integers 0..255).

Each model family answers points in the convention it was trained on (`POINT_CONVENTIONS`,
as its model card or reference code writes them):

==========  ==============================  ==========================================
name        written                         values
==========  ==============================  ==========================================
steerlab    ``[x, y]``                      ours: integers 0..255 of a 256-cell grid
molmoact    ``[x, y]``                      MolmoAct's traces: pixels of the image
                                            resized to 256 x 256, our grid
pixels      ``[x, y]``                      pixels of the image sent, 0..width, 0..height
qwen25      ``[x, y]``                      Qwen2.5-VL: pixels of the image as its
                                            processor resizes it (`qwen25_size`)
qwen3       ``[x, y]``                      Qwen3-VL: 0..1000 of the width and height
glm         ``[x, y]``                      GLM-4.xV: 0..1000, as Qwen3-VL
gemini      ``[y, x]``                      Gemini: 0..1000, y first
moondream   ``[x, y]``                      Moondream: fractions 0..1
molmo       ``[x, y]``, ``<point x= y=>``   Molmo: percentages 0..100
paligemma   ``<locYYYY><locXXXX>``          PaliGemma: 1024 bins per axis, y first
==========  ==============================  ==========================================

Every value is a position across the image. In a *grid* convention (steerlab, molmoact,
paligemma) the integer ``k`` of ``n`` is the cell ``[k/n, (k+1)/n)``, read at its centre;
in the others a value ``v`` of a scale ``s`` is the position ``v/s``, 0 and ``s`` included.
A position ``u`` becomes our pixel ``floor(256 u)`` (255 at ``u = 1``). Our pixel goes out
at its centre, rounded to the fewest decimals that keep it inside the pixel, so any 0..255
point converted to a convention and back is itself again. A point out of its convention's
range, a grid value that is not an integer, or a malformed point is refused with a
`PointError` naming it: never clipped into a wrong point.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from fractions import Fraction

from steerlab.conventions import COORD_MAX, FRAME

#: name -> (grid or continuous, the scale of x and y or None for the image's pixels, y first)
_SPECS = {
    "steerlab": ("grid", (FRAME, FRAME), False),
    "molmoact": ("grid", (FRAME, FRAME), False),
    "pixels": ("continuous", None, False),
    "qwen25": ("continuous", None, False),
    "qwen3": ("continuous", (1000, 1000), False),
    "glm": ("continuous", (1000, 1000), False),
    "gemini": ("continuous", (1000, 1000), True),
    "moondream": ("continuous", (1, 1), False),
    "molmo": ("continuous", (100, 100), False),
    "paligemma": ("grid", (1024, 1024), True),
}
POINT_CONVENTIONS = tuple(_SPECS)
#: how each convention's values read in a prompt
_VALUES = {
    "steerlab": "two integers from 0 to 255, whatever the real image size",
    "molmoact": "two integers from 0 to 255, whatever the real image size",
    "pixels": "two pixel numbers of the {w} x {h} image",
    "qwen25": "two pixel numbers of the {w} x {h} image",
    "qwen3": "two integers from 0 to 1000, in proportion to the image's width and height",
    "glm": "two integers from 0 to 1000, in proportion to the image's width and height",
    "gemini": "two integers from 0 to 1000, in proportion to the image's height and width",
    "moondream": "two numbers from 0 to 1, fractions of the image's width and height",
    "molmo": "two numbers from 0 to 100, percentages of the image's width and height",
    "paligemma": "two location tokens, each a bin from 0000 to 1023 of the image's height "
    "and width",
}
_NUMBER = r"(-?\d+(?:\.\d+)?)"
_PAIR = re.compile(rf"\[\s*{_NUMBER}\s*,\s*{_NUMBER}\s*\]")
_BRACKETS = re.compile(r"\[[^\[\]]*\]")
_LOC_RUN = re.compile(r"<loc\d*>(?:\s*<loc\d*>)*")
_LOC = re.compile(r"<loc(\d*)>")
_TAG = re.compile(r"<points?\b[^<>]*>", re.IGNORECASE)
_TAG_VALUE = re.compile(r'\b([xy])\d*\s*=\s*"([^"]*)"', re.IGNORECASE)
_JSON_XY = re.compile(r"\{[^{}]*\}")
_KEY = re.compile(r'"([xy])"\s*:\s*("[^"]*"|[^,}\s]+)')
_DECIMAL = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


class PointError(ValueError):
    """A point in a VLM's answer that is malformed or outside its convention's range."""


def qwen25_size(width: int, height: int) -> tuple[int, int]:
    """The ``(width, height)`` Qwen2.5-VL's processor resizes a ``width`` x ``height`` image to.

    Its ``smart_resize`` with the checkpoints' preprocessor settings: each side rounded to a
    multiple of 28, the area kept within 56 x 56 .. 16384 x 28 x 28 pixels (scaled, aspect kept).
    """
    factor, low, high = 28, 56 * 56, 16384 * 28 * 28
    w, h = max(factor, round(width / factor) * factor), max(factor, round(height / factor) * factor)
    if w * h > high:
        beta = math.sqrt(width * height / high)
        w = max(factor, math.floor(width / beta / factor) * factor)
        h = max(factor, math.floor(height / beta / factor) * factor)
    elif w * h < low:
        beta = math.sqrt(low / (width * height))
        w, h = math.ceil(width * beta / factor) * factor, math.ceil(height * beta / factor) * factor
    return w, h


@dataclass(frozen=True)
class PointConvention:
    """One convention for images of one size: converts points, commands and prompt text.

    ``scale``: the model's units across the image, x then y; ``grid``: values are integer
    cells ``0..scale - 1`` (else positions ``0..scale``); ``yx``: written y first. Build one
    with `point_convention`.
    """

    name: str
    scale: tuple[int, int]
    grid: bool
    yx: bool

    # -- one value -------------------------------------------------------------------------

    def _out(self, pixel: int, axis: int) -> str:
        """Our pixel (one axis) as the model writes it."""
        scale = self.scale[axis]
        if self.grid:
            return str((2 * pixel + 1) * scale // (2 * FRAME))
        decimals = 0
        while Fraction(2 * FRAME, 10**decimals) > scale:  # error at most a quarter pixel
            decimals += 1
        value = round(Fraction((2 * pixel + 1) * scale, 2 * FRAME), decimals)
        return f"{float(value):.{decimals}f}".rstrip("0").rstrip(".") if decimals else str(value)

    def _in(self, text: str, axis: int) -> int:
        """The model's value (one axis, as text) as our pixel; refused out of range."""
        name, scale = "xy"[axis], self.scale[axis]
        if not _DECIMAL.fullmatch(text):
            raise PointError(f"{name} = {text!r} is not a number")
        value = Fraction(text)
        top = scale - 1 if self.grid else scale
        if not 0 <= value <= top:
            raise PointError(
                f"{name} = {text} is outside 0..{top}, the range of {self.name} points"
            )
        if self.grid:
            if value.denominator != 1:
                raise PointError(f"{name} = {text} is not an integer, as {self.name} points are")
            return int((2 * value + 1) * FRAME // (2 * scale))
        return min(COORD_MAX, int(value * FRAME // scale))

    def _point(self, first: str, second: str) -> tuple[int, int]:
        """Our ``(x, y)`` from the two values as written (``[y, x]`` in a y-first convention)."""
        x, y = (second, first) if self.yx else (first, second)
        return self._in(x, 0), self._in(y, 1)

    # -- a point ---------------------------------------------------------------------------

    def format(self, point) -> str:
        """Our ``(x, y)`` (integers 0..255) as the model writes it."""
        x, y = _check(point)
        return self._spell(self._out(x, 0), self._out(y, 1))

    def parse(self, text: str) -> tuple[int, int]:
        """The last point in an answer, as our ``(x, y)``.

        Read: the convention's own spelling (`format`; Molmo's ``<point x="" y="">`` too) and a
        JSON object with ``"x"`` and ``"y"`` keys in the convention's values. Raises
        `PointError` when there is none, or the last is malformed or out of range.
        """
        found = [(m.start(), m.group(1), m.group(2)) for m in _PAIR.finditer(text)]
        if self.name == "paligemma":
            found = [(m.start(), *_locs(m.group(0))) for m in _LOC_RUN.finditer(text)]
        elif self.name == "molmo":
            found += [(m.start(), *_tag(m.group(0))) for m in _TAG.finditer(text)]
        for match in _JSON_XY.finditer(text):
            keys = dict(_KEY.findall(match.group(0)))
            if set(keys) == {"x", "y"}:
                x, y = keys["x"], keys["y"]
                found.append((match.start(), *((y, x) if self.yx else (x, y))))
        if not found:
            raise PointError(f"no point written {self.form} in the answer: {_clip(text)!r}")
        _, first, second = max(found, key=lambda f: f[0])
        return self._point(first, second)

    # -- text with points ------------------------------------------------------------------

    def to_steerlab(self, command: str) -> str:
        """``command`` with every point rewritten as our ``[x, y]``; a malformed or out-of-range
        point raises `PointError` (so no point the model wrote reaches the grammar unconverted).
        """

        def one(match: re.Match) -> str:
            pair = _PAIR.fullmatch(match.group(0))
            if pair is None or self.name == "paligemma":
                if re.search(r"\d", match.group(0)):
                    raise PointError(
                        f"malformed point {match.group(0)!r}: {self.name} points are written "
                        f"{self.form}"
                    )
                return match.group(0)
            return _ours(self._point(pair.group(1), pair.group(2)))

        command = _BRACKETS.sub(one, command)
        if self.name == "paligemma":
            command = _LOC_RUN.sub(lambda m: _ours(self._point(*_locs(m.group(0)))), command)
        return command

    def from_steerlab(self, text: str) -> str:
        """``text`` (a command, a scene, a prompt) with each of our ``[x, y]`` as the model
        writes it; our own points must be integers 0..255."""
        return _PAIR.sub(lambda m: self.format((m.group(1), m.group(2))), text)

    # -- words for a prompt ----------------------------------------------------------------

    @property
    def form(self) -> str:
        """How a point is spelled: ``[x, y]``, ``[y, x]`` or ``<locYYYY><locXXXX>``."""
        if self.name == "paligemma":
            return "<locYYYY><locXXXX>"
        return "[y, x]" if self.yx else "[x, y]"

    def describe(self) -> str:
        """One sentence for a prompt: how points are written, their values and the corners."""
        w, h = self.scale
        values = _VALUES[self.name].format(w=w, h=h)
        if self.name in ("pixels", "qwen25"):
            values += f", x from 0 to {w} and y from 0 to {h}"
        x = "x is the column counted from the left edge"
        y = "y is the row counted from the top edge"
        axes = f"{y}, {x}" if self.yx else f"{x}, {y}"
        far = self._spell(w - 1, h - 1) if self.grid else self._spell(w, h)
        return (
            f"points are written {self.form} with {values}: {axes}, so {self._spell(0, 0)} is "
            f"the top-left corner and {far} the bottom-right corner."
        )

    def _spell(self, x, y) -> str:
        """The model's values ``x``, ``y`` (numbers or their text) in this convention's spelling."""
        first, second = (y, x) if self.yx else (x, y)
        if self.name == "paligemma":
            return f"<loc{int(first):04d}><loc{int(second):04d}>"
        return f"[{first}, {second}]"


def point_convention(name: str, width: int | None = None, height: int | None = None):
    """The `PointConvention` ``name`` (in `POINT_CONVENTIONS`) for a ``width`` x ``height`` image.

    Only ``pixels`` and ``qwen25`` depend on the size, and need it; an unknown name is a
    ValueError listing the known ones.
    """
    if name not in _SPECS:
        raise ValueError(
            f"unknown point convention {name!r}; the conventions are {', '.join(POINT_CONVENTIONS)}"
        )
    kind, scale, yx = _SPECS[name]
    if scale is None:
        for what, size in (("width", width), ("height", height)):
            if isinstance(size, bool) or not isinstance(size, int) or size <= 0:
                raise ValueError(
                    f"point convention {name!r} needs the image's {what} (a positive integer), "
                    f"got {size!r}"
                )
        scale = qwen25_size(width, height) if name == "qwen25" else (width, height)
    return PointConvention(name, scale, kind == "grid", yx)


def _check(point) -> tuple[int, int]:
    """Our ``(x, y)``: two integers (or their digits) 0..255; anything else is a ValueError."""
    values = list(point) if isinstance(point, (list, tuple)) else []
    ok = len(values) == 2 and all(
        (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, str) and v.isdigit())
        for v in values
    )
    if not ok or not all(0 <= int(v) <= COORD_MAX for v in values):
        raise ValueError(f"a point must be [x, y] with integers 0..{COORD_MAX}, got {point!r}")
    return int(values[0]), int(values[1])


def _ours(point: tuple[int, int]) -> str:
    return f"[{point[0]}, {point[1]}]"


def _locs(run: str) -> tuple[str, str]:
    """The two values of a run of ``<loc>`` tokens; any other count is malformed."""
    values = _LOC.findall(run)
    if len(values) != 2 or not all(len(v) == 4 for v in values):
        raise PointError(
            f"malformed point {run.strip()!r}: write <locYYYY><locXXXX>, two four-digit tokens"
        )
    return values[0], values[1]


def _tag(tag: str) -> tuple[str, str]:
    """``x``, ``y`` of Molmo's ``<point x="" y="">`` (the first point of a ``<points>`` tag)."""
    values: dict[str, str] = {}
    for key, value in _TAG_VALUE.findall(tag):
        values.setdefault(key.lower(), value)
    return values.get("x", '""'), values.get("y", '""')


def _clip(text: str, n: int = 120) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


__all__ = ["POINT_CONVENTIONS", "PointConvention", "PointError", "point_convention", "qwen25_size"]
