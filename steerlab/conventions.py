"""The project's conventions: the command pixel frame, action and state layouts, world axes, seeds.

The base floor: every module that needs a convention imports it from here; this module imports
nothing of steerlab's.

Pixels. Every command, label and episode writes a point as ``[x, y]``, two integers in
0..`COORD_MAX`: x the column from the left, y the row from the top of the policy camera image,
in a `FRAME` x `FRAME` grid whatever the render size. *Frame coordinates* are the continuous
version (pixel ``i`` spans ``[i, i + 1)``); *image coordinates* are those of a rendered image
``size`` pixels across (its pixel ``i`` spans ``[i, i + 1)``); *unit coordinates* put pixel
centres on [-1, 1] (what the policy network reads and writes).
"""

from __future__ import annotations

import numpy as np

# ----- the command pixel frame -----------------------------------------------------------

FRAME = 256  # side of the pixel frame of every command and label, whatever the render size
COORD_MAX = FRAME - 1  # pixel coordinates are integers 0..COORD_MAX


def to_pixels(uv) -> np.ndarray:
    """Frame coordinates ``(..., 2)`` -> int16 pixels ``(..., 2)``: floored, clipped to
    0..COORD_MAX; a pair holding NaN (a point behind the camera) becomes ``[-1, -1]``."""
    uv = np.asarray(uv, dtype=np.float64)
    out = np.clip(np.floor(np.nan_to_num(uv, nan=-1.0)), 0, COORD_MAX).astype(np.int16)
    out[np.isnan(uv).any(axis=-1)] = -1
    return out


def image_to_pixels(u, size) -> np.ndarray:
    """Image coordinates ``u`` (any shape) of an image ``size`` pixels across -> int64 pixels
    ``floor(u * FRAME / size)``, clipped to 0..COORD_MAX (a click, a mask pixel)."""
    return np.clip(np.floor(np.asarray(u, dtype=np.float64) * FRAME / size), 0, COORD_MAX).astype(
        np.int64
    )


def image_box_to_pixels(box, width: int, height: int) -> tuple[int, int, int, int]:
    """An inclusive box ``(left, top, right, bottom)`` of image pixels of a ``width`` x ``height``
    image -> the inclusive pixel box ``(x0, y0, x1, y1)``.

    ``x0`` is the pixel holding the box's left edge, ``x1`` the last pixel starting before its right
    edge: ``floor((right + 1) * FRAME / width) - 1``, at most COORD_MAX (likewise y). In an image
    wider than the frame a box narrower than one pixel can get ``x1 < x0``.
    """
    left, top, right, bottom = box
    x0, y0 = int(image_to_pixels(left, width)), int(image_to_pixels(top, height))
    x1 = min(COORD_MAX, int((right + 1) * FRAME / width) - 1)
    y1 = min(COORD_MAX, int((bottom + 1) * FRAME / height) - 1)
    return x0, y0, x1, y1


def frame_to_image(uv, size) -> np.ndarray:
    """Frame coordinates (any shape) -> image coordinates ``uv * size / FRAME`` of an image ``size``
    pixels across (``size`` may be ``[width, height]`` for ``(..., 2)`` points); a pixel's centre is
    ``frame_to_image(p + 0.5, size)``."""
    return np.multiply(uv, size) / FRAME


def pixels_to_unit(pixels):
    """Pixel coordinates (any shape, 0..COORD_MAX) -> unit coordinates: pixel centres on [-1, 1].

    Works on numpy arrays and torch tensors alike; `unit_to_pixels` is its inverse.
    """
    return (pixels + 0.5) / (FRAME / 2) - 1.0


def unit_to_pixels(unit):
    """Unit coordinates [-1, 1] (any shape) -> float pixel coordinates; undoes `pixels_to_unit`."""
    return (unit + 1.0) * (FRAME / 2) - 0.5


# ----- actions and states ----------------------------------------------------------------

#: a 7-D action: Bridge's per-step deltas of the tool pose (m, rad) and the absolute gripper
ACTION_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")
#: a 7-D state: the measured tool pose in the base frame (m, rad) and the gripper opening
STATE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
ACTION_DIM = len(ACTION_NAMES)
STATE_DIM = len(STATE_NAMES)

GRIPPER_OPEN = 1.0  # the gripper entry of an action or state: 1 open ...
GRIPPER_CLOSED = 0.0  # ... 0 closed
MAX_TRANSLATION = 0.05  # m per step, each of dx, dy, dz
MAX_ROTATION = 0.25  # rad per step, each of droll, dpitch, dyaw
#: (7,) float64 bounds of an action
ACTION_LOW = np.array([-MAX_TRANSLATION] * 3 + [-MAX_ROTATION] * 3 + [GRIPPER_CLOSED])
ACTION_HIGH = np.array([MAX_TRANSLATION] * 3 + [MAX_ROTATION] * 3 + [GRIPPER_OPEN])
#: (7,) float32: stand still, hand open (the "previous action" of an episode's first step)
REST_ACTION = np.array([0, 0, 0, 0, 0, 0, GRIPPER_OPEN], dtype=np.float32)

# ----- world axes ------------------------------------------------------------------------

#: unit vector of each direction word in the robot base frame (x forward, y left, z up)
AXES = {
    "forward": (1, 0, 0),
    "backward": (-1, 0, 0),
    "left": (0, 1, 0),
    "right": (0, -1, 0),
    "up": (0, 0, 1),
    "down": (0, 0, -1),
}

# ----- seed ranges -----------------------------------------------------------------------

#: name -> the episode seeds it owns (each seeds a task, its layout and every draw of the
#: episode); the ranges are disjoint. Every diagnosis and every choice between variants runs on
#: ``dev``; the README's figures come from ``report``, which no choice is ever made on.
SEEDS = {
    "training": range(0, 10_000),  # demonstrations: `collect --seed 0` gives episode i seed i
    "dev": range(10_000, 15_000),  # evaluation suites, steerability checks: development
    "report": range(15_000, 20_000),  # the same suites and checks, for reported figures only
    "rubric_dev": range(20_000, 25_000),  # the in-context rubric suite (Table II): development
    "rubric_report": range(25_000, 30_000),  # ... and for reported figures
    "affordance": range(30_000, 40_000),  # affordance rollouts' start states
    "affordance_online": range(40_000, 50_000),  # the affordance experiment's online trials
}
#: what an evaluation's seeds are for: development or the reported figures
SEED_PURPOSES = ("dev", "report")
