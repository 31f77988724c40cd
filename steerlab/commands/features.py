"""Grounded features of an episode: object points and boxes, gripper trace, atomic motions,
subtasks.

The privileged truth plays the paper's perception models: object pixels, boxes and
visibility come from the episode arrays (projection + the renderer's segmentation), the
gripper trace is the tool site projected, atomic motions are labelled ECoT-style from the
states, and subtask segments are the expert's, with boundaries re-pinned to the events
the arrays show (gripper close and open commands, the object leaving the table, the
fingers letting go).

Atomic motions (ECoT, prior-work §2): for each step, the 4-state window difference
``d = s[t+3] - s[t]``; its xyz part is scaled down to an L1 norm of at most 3 thresholds;
then each axis is -1/0/+1 through a dead zone. Our expert moves ~1 cm per 0.2 s step, so a
moving axis covers 2-4 cm per window while a still one drifts by millimetres: the default
1 cm dead zone sits in the gap (see `window_diffs`, histogrammed in notebook 02).

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from steerlab.commands.grammar import (
    PLACE_IN_FIRST,
    PLACE_SIDE_FIRST,
    SIDES,
    SKILLS,
    SUBTASK_FORMS,
    Motion,
    Subtask,
    check_phrase,
)
from steerlab.conventions import STATE_NAMES
from steerlab.data import Episode, EpisodeError

WINDOW = 4
#: targets that things go *in* rather than *on*
IN_TARGETS = frozenset({"bowl", "pot", "basket", "sink", "box", "drawer", "cup", "bin"})


@dataclass(frozen=True)
class MotionThresholds:
    """Dead zones per 4-state window: translation (m), rotation (rad), gripper (state units,
    0..1)."""

    translation: float = 0.01
    rotation: float = 0.15
    gripper: float = 0.25


@dataclass(frozen=True)
class Segment:
    """One subtask over action steps ``[start, end)``; ``obj``/``target`` are object phrases.

    ``side`` ("left"/"right") is set from the move onwards in a move-near task: the object
    goes beside the target, not onto it.
    """

    skill: str
    obj: str | None
    target: str | None
    start: int
    end: int
    side: str | None = None

    def label(self) -> Subtask:
        """The paper-style subtask label ("reach for the carrot", "put the carrot in the bowl")."""
        if self.skill == "retreat":
            return Subtask("retreat")
        if self.skill not in ("move", "place"):
            return Subtask(self.skill, obj=self.obj)
        if self.side:
            first = (
                PLACE_SIDE_FIRST
                if self.skill == "place"
                else SUBTASK_FORMS["move"].index("move {obj} to the {side} of {target}")
            )
            return Subtask(self.skill, self.obj, self.target, form=first, side=self.side)
        form = PLACE_IN_FIRST if self.skill == "place" and self.target in IN_TARGETS else 0
        return Subtask(self.skill, self.obj, self.target, form=form)


@dataclass
class EpisodeFeatures:
    """Per-step features of one episode (T actions, T + 1 observations, N objects).

    object_pixels (T+1, N, 2), object_boxes (T+1, N, 4), object_visible (T+1, N),
    gripper_pixels (T+1, 2): pixels 0..255; object_pos (T+1, N, 3) and states (T+1, 7)
    in the base frame (m, rad); motions: T atomic `Motion` labels; segments: subtasks.
    """

    name: str
    instruction: str
    objects: list[str]
    object_pixels: np.ndarray
    object_boxes: np.ndarray
    object_visible: np.ndarray
    object_pos: np.ndarray
    gripper_pixels: np.ndarray
    states: np.ndarray
    motions: list[Motion]
    segments: list[Segment]

    def object_index(self, phrase: str) -> int:
        return self.objects.index(phrase)

    def object_point(self, phrase: str, t: int) -> tuple[int, int]:
        """Pixel of object ``phrase`` at observation ``t``, from the nearest frame where it is
        visible."""
        i = self.object_index(phrase)
        visible = np.flatnonzero(self.object_visible[:, i])
        if visible.size:
            t = int(visible[np.argmin(np.abs(visible - t))])
        x, y = self.object_pixels[t, i]
        return int(x), int(y)

    def visible_boxes(self, t: int) -> dict[str, tuple[int, int, int, int]]:
        """``{object phrase: (x0, y0, x1, y1)}`` of the objects visible at observation ``t`` (ECoT's
        VISIBLE OBJECTS)."""
        return {
            name: tuple(int(v) for v in self.object_boxes[t, i])
            for i, name in enumerate(self.objects)
            if self.object_visible[t, i]
        }

    def gripper_trace(self, start: int, end: int, k: int) -> tuple[tuple[int, int], ...]:
        """Up to ``k`` gripper pixels evenly spaced over observations ``start..end``, consecutive
        repeats dropped, and so are pixels marked unprojectable (-1: the tool behind the camera);
        ``()`` if none is left."""
        idx = np.unique(np.linspace(start, end, k).round().astype(int))
        pts: list[tuple[int, int]] = []
        for t in idx:
            p = (int(self.gripper_pixels[t, 0]), int(self.gripper_pixels[t, 1]))
            if min(p) >= 0 and (not pts or p != pts[-1]):
                pts.append(p)
        return tuple(pts) if len(pts) != 1 else (pts[0], pts[0])


def object_phrase(name: str, where: str = "object name") -> str:
    """Scene name -> phrase used in text ("green_block" -> "green block", "plate_left" -> "left
    plate")."""
    words = name.strip().lower().split("_")
    if len(words) > 1 and words[-1] in SIDES:
        words = [words[-1], *words[:-1]]
    return check_phrase(" ".join(words), where)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def window_diffs(states: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """``(T+1, 7)`` states -> ``(T, 7)`` differences ``s[t+window-1] - s[t]``, angles wrapped.

    As ECoT, the last full-window value is repeated for the final steps; an episode
    shorter than the window uses its end-to-end difference.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 7 or len(states) < 2:
        raise ValueError(f"window_diffs: states must be (T+1, 7) with T >= 1, got {states.shape}")
    T = len(states) - 1
    lag = window - 1
    if T < lag:
        d = np.repeat(states[-1:] - states[:1], T, axis=0)
    else:
        d = states[lag:] - states[:-lag]
        d = np.concatenate([d, np.repeat(d[-1:], T - len(d), axis=0)])
    d[:, 3:6] = _wrap(d[:, 3:6])
    return d


def motion_signs(
    diffs: np.ndarray, thresholds: MotionThresholds = MotionThresholds()
) -> np.ndarray:
    """``(M, 7)`` window differences -> ``(M, 5)`` int8 signs of [x, y, z, tilt, yaw] and gripper ->
    ``(M, 6)``."""
    d = np.atleast_2d(np.asarray(diffs, dtype=np.float64))
    xyz = d[:, :3]
    l1 = np.abs(xyz).sum(1, keepdims=True)
    cap = 3 * thresholds.translation
    xyz = xyz * np.minimum(1.0, cap / np.maximum(l1, 1e-12))
    tilt = np.where(np.abs(d[:, 3]) > thresholds.rotation, d[:, 3], d[:, 4])
    signs = np.zeros((len(d), 6), dtype=np.int8)
    # after the L1 cap a perfect three-axis diagonal sits exactly at the threshold; keep it
    signs[:, :3] = np.where(np.abs(xyz) > thresholds.translation * (1 - 1e-6), np.sign(xyz), 0)
    signs[:, 3] = np.where(np.abs(tilt) > thresholds.rotation, np.sign(tilt), 0)
    signs[:, 4] = np.where(np.abs(d[:, 5]) > thresholds.rotation, np.sign(d[:, 5]), 0)
    signs[:, 5] = np.where(np.abs(d[:, 6]) > thresholds.gripper, np.sign(d[:, 6]), 0)
    return signs


_AXIS_WORDS = (("forward", "backward"), ("left", "right"), ("up", "down"))


def motion_from_signs(signs) -> Motion:
    """One row of `motion_signs` as a `Motion` ("move forward and down, close the gripper")."""
    s = [int(v) for v in signs]
    dirs = tuple(_AXIS_WORDS[a][0 if s[a] > 0 else 1] for a in range(3) if s[a])
    rots = tuple(
        r
        for r in (
            "tilt up" if s[3] > 0 else "tilt down" if s[3] else None,
            "rotate counterclockwise" if s[4] > 0 else "rotate clockwise" if s[4] else None,
        )
        if r
    )
    grip = "open" if s[5] > 0 else "close" if s[5] else None
    return Motion(directions=dirs, rotations=rots, gripper=grip)


def motion_labels(
    states: np.ndarray, thresholds: MotionThresholds = MotionThresholds()
) -> list[Motion]:
    """``(T+1, 7)`` states -> T ECoT-style atomic motion labels, one per action step."""
    cache: dict[bytes, Motion] = {}
    out = []
    for row in motion_signs(window_diffs(states), thresholds):
        key = row.tobytes()
        if key not in cache:
            cache[key] = motion_from_signs(row)
        out.append(cache[key])
    return out


def net_motion(
    states: np.ndarray, start: int, end: int, thresholds: MotionThresholds = MotionThresholds()
) -> Motion:
    """The motion from observation ``start`` to ``end`` (its dominant axes), same dead zones."""
    d = np.asarray(states[end], dtype=np.float64) - np.asarray(states[start], dtype=np.float64)
    d[3:6] = _wrap(d[3:6])
    return motion_from_signs(motion_signs(d[None], thresholds)[0])


def _expert_segments(ep: Episode, objects: list[str]) -> list[Segment]:
    T = ep.num_steps
    task = ep.meta["task"]
    side = task.get("side") if task.get("family") == "move_near" else None
    segs = []
    for k, s in enumerate(ep.meta["subtasks"]):
        where = f"episode {ep.name!r}: meta['subtasks'][{k}]"
        if not isinstance(s, dict):
            raise EpisodeError(f"{where} is not a dict")
        for key in ("name", "start", "end"):
            if key not in s:
                raise EpisodeError(f"{where}: field {key!r} is missing")
        if s["name"] not in SKILLS:
            raise EpisodeError(f"{where}: name {s['name']!r} is not one of {SKILLS}")
        if not (
            isinstance(s["start"], int)
            and isinstance(s["end"], int)
            and 0 <= s["start"] <= s["end"] <= T
        ):
            raise EpisodeError(
                f"{where}: want integers 0 <= start <= end <= {T}, got {s['start']!r}, {s['end']!r}"
            )
        phrases = []
        for key in ("object", "target"):
            name = s.get(key)
            if name is not None and object_phrase(str(name), f"{where}.{key}") not in objects:
                raise EpisodeError(f"{where}: {key} {name!r} is not in meta['object_names']")
            phrases.append(None if name is None else object_phrase(str(name)))
        if phrases[0] is None and s["name"] in ("release", "retreat") and segs:
            phrases = [segs[-1].obj, phrases[1] or segs[-1].target]  # what was just let go of
        beside = (
            side if s["name"] in ("move", "place", "release", "retreat") and phrases[1] else None
        )
        segs.append(Segment(s["name"], phrases[0], phrases[1], s["start"], s["end"], beside))
    return segs


def _event(segs: list[Segment], k: int, start: int, ep: Episode, objects: list[str]) -> int | None:
    """The step where the boundary between ``segs[k]`` and ``segs[k + 1]`` really is, if an event
    pins it.

    Events are transitions searched from ``start`` (the refined start of ``segs[k]``, so
    events stay in order even when contacts flicker) to the end of ``segs[k + 1]``; a
    boundary the expert placed a few steps early or late is found either way.
    """
    prev, nxt = segs[k], segs[k + 1]
    lo, hi = start, nxt.end
    cmd = np.asarray(ep["actions"][:, 6])
    steps = np.arange(max(lo, 1), hi)
    i = objects.index(prev.obj) if prev.obj in objects else None
    pair = (prev.skill, nxt.skill)
    if pair == ("reach", "grasp"):  # the gripper is commanded closed
        hits = steps[(cmd[steps] < 0.5) & (cmd[steps - 1] >= 0.5)]
    elif pair == ("place", "release"):  # the gripper is commanded open
        hits = steps[(cmd[steps] > 0.5) & (cmd[steps - 1] <= 0.5)]
    elif pair == ("grasp", "lift") and i is not None:  # the object leaves its resting height
        z = np.asarray(ep["object_pos"][lo : hi + 1, i, 2])
        hits = lo + np.flatnonzero(z[1:] > z.min() + 0.005)
    elif (
        pair == ("release", "retreat") and i is not None
    ):  # the fingers let go: retreat starts after
        held = np.asarray(ep["grasped"][:, i])
        t = np.arange(lo, hi - 1)
        hits = t[held[t] & ~held[t + 1]] + 1
    else:
        return None
    return int(hits[0]) if hits.size else None


def segment_subtasks(ep: Episode) -> list[Segment]:
    """Subtask segments: the expert's, boundaries moved to the events, empty segments skipped
    (warned).

    Segments are taken as contiguous: segment k ends where segment k + 1 starts, except at a
    steering detour (`steerlab.data.Episode.detours`): its steps belong to no segment.
    """
    objects = [
        object_phrase(n, f"episode {ep.name!r}: meta['object_names']")
        for n in ep.meta["object_names"]
    ]
    segs = _expert_segments(ep, objects)
    bounds = [s.start for s in segs] + [segs[-1].end] if segs else []
    for k in range(len(segs) - 1):
        at = _event(segs, k, bounds[k], ep, objects)
        bounds[k + 1] = max(bounds[k], bounds[k + 1] if at is None else at)
    if segs:
        bounds[-1] = max(bounds[-1], bounds[-2])
    out = []
    for k, s in enumerate(segs):
        for detour in ep.detours:  # a segment stops where a detour starts, or starts where it ends
            if bounds[k] < detour["start"] < bounds[k + 1]:
                bounds[k + 1] = detour["start"]
            elif detour["start"] <= bounds[k] < detour["end"]:
                bounds[k] = min(detour["end"], bounds[k + 1])
        if bounds[k + 1] <= bounds[k]:
            warnings.warn(
                f"episode {ep.name!r}: subtask {k} ({s.skill}) is empty after refinement; skipped",
                stacklevel=2,
            )
            continue
        out.append(Segment(s.skill, s.obj, s.target, bounds[k], bounds[k + 1], s.side))
    return out


def extract_features(
    ep: Episode, thresholds: MotionThresholds = MotionThresholds()
) -> EpisodeFeatures:
    """All features of one episode; validates it first (errors name the episode and field)."""
    ep.validate()
    task = ep.meta["task"]
    if not isinstance(task, dict) or not isinstance(task.get("instruction"), str):
        raise EpisodeError(
            f"episode {ep.name!r}: meta['task']['instruction'] is missing or not a str"
        )
    objects = [
        object_phrase(n, f"episode {ep.name!r}: meta['object_names']")
        for n in ep.meta["object_names"]
    ]
    states = np.asarray(ep["states"])
    return EpisodeFeatures(
        name=ep.name,
        instruction=ep.instruction,
        objects=objects,
        object_pixels=np.asarray(ep["object_pixels"]),
        object_boxes=np.asarray(ep["object_boxes"]),
        object_visible=np.asarray(ep["object_visible"]),
        object_pos=np.asarray(ep["object_pos"]),
        gripper_pixels=np.asarray(ep["gripper_pixel"]),
        states=states,
        motions=motion_labels(states, thresholds),
        segments=segment_subtasks(ep),
    )


def diff_distribution(episodes: list[Episode], window: int = WINDOW) -> dict[str, np.ndarray]:
    """Per-axis absolute window differences over all steps of ``episodes``, for choosing dead zones.

    Returns ``{"x", "y", "z" (m), "roll", "pitch", "yaw" (rad), "gripper": (M,) arrays}``.
    """
    if not episodes:
        raise ValueError("diff_distribution: no episodes given")
    d = np.abs(np.concatenate([window_diffs(np.asarray(ep["states"]), window) for ep in episodes]))
    return {k: d[:, i] for i, k in enumerate(STATE_NAMES)}
