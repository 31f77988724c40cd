"""What the offline in-context planner sees at each query: a `Scene`, read by the tiny VLM or the
simulator.

Two modes (`PERCEPTIONS`), each a `reset(env)` / `scene(obs)` object with ``stats``:

* ``vlm`` (the default, `VLMPerception`): the tiny VLM (`steerlab.vlm.PretrainedVLM`, the
  shipped ``data_samples/checkpoints/vlm.pt`` unless named) is asked about the camera image.
  It cannot list what is on the table (its pretraining dropped those questions, and its counts
  say "one" of any kind), so the names come from the task instruction: each kind of
  `steerlab.vlm.KINDS` the instruction names (two of one named with "left" / "right"; "the
  blocks": the catalogue's blocks), and for an instruction that speaks of a category ("the food
  and the toys", "the only object on") the robot catalogue's kinds of it (the lexicon's
  ``train`` group), each kept only
  where the VLM points at it alike in the image and its mirror image (within `MIRROR_PX`) and
  not where a named or kept object already is (within `SAME_PX`). That inventory is fixed at
  the first query; then every query asks "point at the X." for each (the second of two alike
  with the first painted over, `paint_over`). A VLM gives no box: an object's box is its kind's
  footprint (catalogue size, projected by the known camera) around the pointed pixel. An answer
  that does not parse is "not found" for that query, counted in ``stats["vlm_unparsed"]``.
  The gripper, its opening and height are the robot's own (`robot_view`). Nothing here reads
  the simulator's segmentation, its objects or their labels.
* ``privileged`` (`PrivilegedPerception`): `scene_from_env`, the simulator's segmentation and
  true labels: perfect perception, for comparison.

`make_perception` builds one from a spec: ``"vlm"``, ``"vlm=<checkpoint>"`` or
``"privileged"``. Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import functools
import math
import os
import re

import numpy as np

from steerlab.conventions import COORD_MAX, FRAME
from steerlab.incontext.scene_parse import (
    Scene,
    SceneObject,
    build_scene,
    robot_view,
    scene_from_env,
)
from steerlab.io import data_samples
from steerlab.vlm import KINDS, PretrainedVLM, group_of, point_question
from steerlab.vlm.lexicon import SPECS

PERCEPTIONS = ("vlm", "privileged")
#: px (0..255 frame): a category candidate kept only if its points in the image and in the
#: mirror image agree this well (chosen on the rubric development seeds)
MIRROR_PX = 6.0
#: px: a candidate pointed this close to an object already kept is that object seen again
SAME_PX = 8.0
OBJECT_Z = 0.02  # m: the height the footprint of a thing on the table is projected at
_KIND = {w.name: kind for kind, w in KINDS.items()}  # label -> lexicon kind
_BY_LENGTH = sorted(_KIND, key=len, reverse=True)
_TRAIN = [k for k in KINDS if group_of(k) == "train" and SPECS[k].role == "object"]
#: instruction words that speak of a category -> the robot catalogue's kinds they may mean
CATEGORY_WORDS = {
    "food": [k for k in _TRAIN if KINDS[k].category == "food"],
    "toys": [k for k in _TRAIN if KINDS[k].category == "toy"],
    "only object": list(_TRAIN),
}
#: plural words that name every kind they cover: "the blocks" are the catalogue's two blocks
ALL_OF = {"blocks": [k for k in _TRAIN if KINDS[k].name.endswith(" block")]}


def default_vlm() -> str:
    """The shipped tiny VLM: ``data_samples/checkpoints/vlm.pt``."""
    return str(data_samples() / "checkpoints" / "vlm.pt")


@functools.lru_cache(maxsize=4)
def load_answerer(path: str) -> PretrainedVLM:
    """One loaded VLM per process and path; raises `CheckpointError` (naming the expected kind
    ``steerlab.vlm``) or FileNotFoundError."""
    return PretrainedVLM.load(path)


def instruction_names(instruction: str) -> tuple[list[str], list[str]]:
    """``(named, candidates)``: the labels ``instruction`` names (a label twice when it says
    "left" or "right" of it), and the labels its category words may mean, not named."""
    text = instruction.lower()
    at: dict[str, int] = {}
    for label in _BY_LENGTH:  # longest first: "green block" before a shorter name inside it
        pattern = rf"\bthe (?:(?:left|right) )?{re.escape(label)}\b"
        if m := re.search(pattern, text):
            at[label] = m.start()
            text = re.sub(pattern, lambda m: " " * len(m[0]), text)
    twice = {
        label
        for label in at
        if re.search(rf"\b(?:left|right) {re.escape(label)}\b", instruction.lower())
    }
    named = [x for label in sorted(at, key=at.get) for x in [label] * (1 + (label in twice))]
    for word, kinds in ALL_OF.items():
        if re.search(rf"\bthe {word}\b", instruction.lower()):
            named += [KINDS[k].name for k in kinds if KINDS[k].name not in named]
    candidates = []
    for word, kinds in CATEGORY_WORDS.items():
        if re.search(rf"\b{word}\b", instruction.lower()):
            candidates += [KINDS[k].name for k in kinds if KINDS[k].name not in named]
    return named, list(dict.fromkeys(candidates))


def paint_over(image: np.ndarray, box) -> np.ndarray:
    """A copy of ``image`` ``(H, W, 3)`` uint8 with the ellipse in ``box`` ([x0, y0, x1, y1],
    0..255 frame) filled with the image's median colour (the table's)."""
    out = np.array(image, copy=True)
    h, w = out.shape[:2]
    fill = np.median(out.reshape(-1, 3), axis=0).astype(np.uint8)
    ys, xs = np.mgrid[0:h, 0:w]
    u, v = (xs + 0.5) * FRAME / w, (ys + 0.5) * FRAME / h
    cx, cy = (box[0] + box[2] + 1) / 2, (box[1] + box[3] + 1) / 2
    rx, ry = max((box[2] - box[0] + 1) / 2, 1.0), max((box[3] - box[1] + 1) / 2, 1.0)
    out[((u - cx) / rx) ** 2 + ((v - cy) / ry) ** 2 <= 1.0] = fill
    return out


class PrivilegedPerception:
    """Perfect perception: the simulator's segmentation and true labels (`scene_from_env`)."""

    name = "privileged"

    def __init__(self):
        self.stats: dict[str, int] = {}
        self._env = None

    def reset(self, env) -> None:
        self._env = env

    def scene(self, obs: dict) -> Scene:
        return scene_from_env(self._env, obs)


class VLMPerception:
    """The tiny VLM's perception (see the module docstring). ``answerer``: anything with
    ``point_batch(images, questions) -> [(x, y), ...]`` (a `PretrainedVLM`); ``checkpoint``: its
    path, for the record."""

    name = "vlm"

    def __init__(self, answerer, checkpoint: str = ""):
        self.answerer, self.checkpoint = answerer, str(checkpoint)
        self.labels: list[str] | None = None  # the inventory, fixed at the first query
        self.stats = {"vlm_questions": 0, "vlm_unparsed": 0}
        self._env = None

    def reset(self, env) -> None:
        self._env = env
        self.labels = None
        self.stats = {"vlm_questions": 0, "vlm_unparsed": 0}

    def scene(self, obs: dict) -> Scene:
        image = np.asarray(obs["image"])
        if self.labels is None:
            if hasattr(self.answerer, "images"):  # an image the VLM cannot read: its clear error
                self.answerer.images([image])
            self.labels = self._inventory(image)
        found = self._locate(image)
        objects = [
            self._object(i, label, p)
            for i, (label, p) in enumerate(zip(self.labels, found))
            if p is not None
        ]
        return build_scene(objects, *robot_view(self._env, obs))

    # ------------------------------------------------------------ asking
    def _points(self, images, phrases) -> list[tuple[int, int] | None]:
        """The VLM's point per (image, phrase); None where the answer does not parse."""
        if not phrases:
            return []
        questions = [point_question(p) for p in phrases]
        self.stats["vlm_questions"] += len(questions)
        try:
            answers = list(self.answerer.point_batch(images, questions))
            if len(answers) != len(questions):
                raise ValueError("one answer per question")
        except (ValueError, TypeError):  # ask one at a time to keep the answers that parse
            answers = []
            for image, q in zip(images, questions):
                try:
                    answers += list(self.answerer.point_batch([image], [q]))[:1] or [None]
                except (ValueError, TypeError):
                    answers.append(None)
        out = [_pixel(a) for a in answers]
        self.stats["vlm_unparsed"] += sum(p is None for p in out)
        return out

    def _inventory(self, image: np.ndarray) -> list[str]:
        """The labels to look for: those the instruction names, then category candidates the VLM
        points at alike in the image and its mirror image, each away from those kept."""
        named, candidates = instruction_names(self._env.task.instruction)
        kept = [p for p in self._points([image] * len(named), named) if p is not None]
        if not candidates:
            return named
        mirror = np.ascontiguousarray(image[:, ::-1])
        direct = self._points([image] * len(candidates), candidates)
        mirrored = self._points([mirror] * len(candidates), candidates)
        scored = []
        for label, p, q in zip(candidates, direct, mirrored):
            if p is not None and q is not None:
                error = math.dist(p, (COORD_MAX - q[0], q[1]))
                if error <= MIRROR_PX:
                    scored.append((error, candidates.index(label), label, p))
        out = list(named)
        for _, _, label, p in sorted(scored):
            if all(math.dist(p, k) > SAME_PX for k in kept):
                out.append(label)
                kept.append(p)
        return out

    def _locate(self, image: np.ndarray) -> list[tuple[int, int] | None]:
        """This query's point per inventory label; the second of two alike is asked with the
        first painted over."""
        first = [i for i, label in enumerate(self.labels) if label not in self.labels[:i]]
        found: list = [None] * len(self.labels)
        for i, p in zip(first, self._points([image] * len(first), [self.labels[i] for i in first])):
            found[i] = p
        again = [i for i in range(len(self.labels)) if i not in first]
        for i in again:
            j = self.labels.index(self.labels[i])
            shown = (
                image
                if found[j] is None
                else paint_over(image, self._box(self.labels[j], found[j]))
            )
            (found[i],) = self._points([shown], [self.labels[i]])
        return found

    # ------------------------------------------------------------ boxes
    def _box(self, label: str, pixel) -> tuple[int, int, int, int]:
        """The kind's footprint (its larger half extent, any yaw) around ``pixel`` on the table,
        projected by the camera: ``[x0, y0, x1, y1]`` in 0..255."""
        r = max(SPECS[_KIND[label]].half_extents[:2])
        uv = np.asarray(pixel, dtype=np.float64).reshape(1, 2) + 0.5
        centre = self._env.unproject(uv, z=OBJECT_Z)[0]
        ring = centre + np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0]])
        corners = np.clip(self._env.project(ring), 0, COORD_MAX)
        (x0, y0), (x1, y1) = np.floor(corners.min(0)), np.floor(corners.max(0))
        return (
            int(min(x0, pixel[0])),
            int(min(y0, pixel[1])),
            int(max(x1, pixel[0])),
            int(max(y1, pixel[1])),
        )

    def _object(self, index: int, label: str, pixel) -> SceneObject:
        box = self._box(label, pixel)
        area = (box[2] - box[0] + 1) * (box[3] - box[1] + 1) / FRAME**2
        return SceneObject(index, label, tuple(pixel), box, float(area))


def _pixel(answer) -> tuple[int, int] | None:
    """``answer`` as an ``(x, y)`` in the 0..255 frame, or None if it is not one."""
    try:
        x, y = answer
        if isinstance(x, bool) or isinstance(y, bool) or int(x) != x or int(y) != y:
            return None
        x, y = int(x), int(y)
    except (TypeError, ValueError):
        return None
    return (x, y) if 0 <= x <= COORD_MAX and 0 <= y <= COORD_MAX else None


def make_perception(spec: str | None = None):
    """A perception from its spec: ``"vlm"`` (the shipped VLM; also None), ``"vlm=<checkpoint>"``
    or ``"privileged"``; ValueError for any other, `CheckpointError` for a bad checkpoint."""
    spec = "vlm" if spec in (None, "") else str(spec)
    if spec == "privileged":
        return PrivilegedPerception()
    mode, _, path = spec.partition("=")
    if mode != "vlm" or (spec.endswith("=") and not path):
        raise ValueError(f"unknown perception {spec!r}; known: vlm, vlm=<checkpoint>, privileged")
    path = path or default_vlm()
    return VLMPerception(load_answerer(os.fspath(path)), path)
