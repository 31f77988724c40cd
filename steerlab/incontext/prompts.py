"""The in-context planner's prompts: chat messages for a VLM, and parsing its answers.

The prompt texts live in ``steerlab/incontext/prompts/`` as plain files. ``full``,
``no_reasoning`` and ``saycan`` are the three planner variants (paper appendix on
in-context VLMs), assembled from shared fragments (``_intro``, ``_styles``,
``_history``) by two directives: ``@include NAME`` pastes ``_NAME.txt`` and
``@styles KEY ...`` pastes the chosen ``### KEY`` sections of ``_styles.txt``.
``pointing`` is the second query that turns a ``<description>`` placeholder into a
point. Messages follow the OpenAI chat format, images as base64 PNG data URLs; for a
server that takes no images, the text-only messages (``_text_only``) describe each step's
scene in words instead (`scene_text`). Every point a prompt shows, and every point an
answer gives, is in the model's convention (`steerlab.incontext.points`; ours by default).

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import base64
import io
import re
from dataclasses import dataclass
from importlib import resources

import numpy as np
from PIL import Image

from steerlab.incontext.points import PointConvention, PointError, point_convention
from steerlab.incontext.scene_parse import Scene

MODES = ("full", "no_reasoning", "saycan")
PROMPT_NAMES = (*MODES, "pointing")
HISTORY_LIMIT = 10  # (image, command) pairs shown to the VLM, most recent last


class VLMAnswerError(ValueError):
    """A VLM answer has no usable final command or point; the message says what is wrong."""


@dataclass(frozen=True)
class HistoryItem:
    """One past high-level step: the policy image when the command was issued, the command,
    and (for text-only prompts) that step's `scene_text`."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    command: str
    scene: str | None = None


def load_prompt(name: str, points: PointConvention | None = None, images: bool = True) -> str:
    """The prompt text ``name`` (one of `PROMPT_NAMES`) with its directives expanded.

    Its points are written in ``points``' convention (ours when None), which the text
    describes; ``images=False`` adds the text-only section. Slots such as ``{task}`` are
    left in place; `build_prompt` fills them.
    """
    if name not in PROMPT_NAMES:
        raise ValueError(f"unknown prompt {name!r}; the prompts are {', '.join(PROMPT_NAMES)}")
    points = points or point_convention("steerlab")
    lines = []
    for line in _read(name).splitlines():
        word, _, rest = line.partition(" ")
        if word == "@include":
            lines.append(_read("_" + rest.strip()).rstrip("\n"))
        elif word == "@styles":
            lines.append(_styles(rest.split(), where=f"{name}.txt"))
        else:
            lines.append(line)
    if not images:
        lines += ["", _read("_text_only").rstrip("\n")]
    text = points.from_steerlab("\n".join(lines) + "\n")
    return text.replace("{points}", points.describe())


def _read(stem: str) -> str:
    path = resources.files(__package__).joinpath("prompts", f"{stem}.txt")
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(
            f"prompt file prompts/{stem}.txt is missing from the steerlab package"
        ) from None


def _styles(keys: list[str], where: str) -> str:
    """The ``### KEY`` sections of ``_styles.txt`` named in ``keys``, in order, headers dropped."""
    sections: dict[str, list[str]] = {}
    current = None
    for line in _read("_styles").splitlines():
        if line.startswith("### "):
            current = sections.setdefault(line[4:].strip(), [])
        elif current is not None:
            current.append(line)
    missing = [k for k in keys if k not in sections]
    if missing:
        raise ValueError(
            f"{where}: @styles names {missing}, but _styles.txt has only {sorted(sections)}"
        )
    return "\n\n".join("\n".join(sections[k]).strip() for k in keys)


def image_part(image: np.ndarray, where: str = "image") -> dict:
    """An OpenAI ``image_url`` content part: ``image`` ((H, W, 3) uint8 RGB) as a PNG data URL."""
    _check_image(image, where)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG")
    url = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
    return {"type": "image_url", "image_url": {"url": url}}


def _check_image(image, where: str) -> None:
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{where} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 or 0 in image.shape:
        raise ValueError(
            f"{where} must be (H, W, 3) uint8 RGB, got shape {image.shape} dtype {image.dtype}"
        )


def _text(text: str) -> dict:
    return {"type": "text", "text": text}


def scene_text(scene: Scene) -> str:
    """A `Scene` in words, our points: each visible object, then the gripper and its height."""
    text = scene.describe() or "nothing is visible"
    if scene.gripper is not None and scene.height is not None:
        text += f", {scene.height * 100:.0f} cm above the table"
    return text


def build_prompt(
    task: str,
    history: list[HistoryItem],
    mode: str,
    image: np.ndarray | None = None,
    *,
    scene: str | None = None,
    points: PointConvention | None = None,
) -> list[dict]:
    """Chat messages asking a VLM for the next steering command.

    ``task``: the episode's instruction. ``history``: past steps, oldest first; only the
    last `HISTORY_LIMIT` are sent. ``mode``: "full" (reasoning, every style),
    "no_reasoning" (only the final line) or "saycan" (subtasks only). ``image``: the
    current policy image, (H, W, 3) uint8; or, text-only, ``scene``: the current
    `scene_text` (then every history item needs its ``scene``, and the messages hold
    text only). ``points``: the model's point convention (ours when None). Returns
    ``[system, user]`` messages; the answer should end with ``COMMAND: <command>`` (see
    `parse_final_command`).
    """
    if mode not in MODES:
        raise ValueError(f"build_prompt: unknown mode {mode!r}; the modes are {', '.join(MODES)}")
    if not isinstance(task, str) or not task.strip():
        raise ValueError(f"build_prompt: task must be non-empty text, got {task!r}")
    if not isinstance(history, (list, tuple)):
        raise ValueError(
            f"build_prompt: history must be a list of HistoryItem, got {type(history).__name__}"
        )
    for i, item in enumerate(history):
        if not isinstance(item, HistoryItem):
            raise ValueError(
                f"build_prompt: history[{i}] must be a HistoryItem, got {type(item).__name__}"
            )
        if not isinstance(item.command, str) or not item.command.strip():
            raise ValueError(
                f"build_prompt: history[{i}].command must be non-empty text, got {item.command!r}"
            )
        if scene is None:
            _check_image(item.image, f"build_prompt: history[{i}].image")
        elif not isinstance(item.scene, str) or not item.scene.strip():
            raise ValueError(
                f"build_prompt: history[{i}].scene must be scene text for a text-only prompt, "
                f"got {item.scene!r}"
            )
    if (image is None) == (scene is None):
        raise ValueError("build_prompt: give the current image or, text-only, the scene text")
    if scene is None:
        _check_image(image, "build_prompt: image")
    elif not isinstance(scene, str) or not scene.strip():
        raise ValueError(f"build_prompt: scene must be non-empty text, got {scene!r}")
    points = points or point_convention("steerlab")

    recent = list(history)[-HISTORY_LIMIT:]
    parts: list[dict] = []
    if recent:
        what = "command" if len(recent) == 1 else f"{len(recent)} commands"
        parts.append(_text(f"History: the last {what} of this episode, oldest first."))
        for i, item in enumerate(recent, 1):
            if scene is None:
                parts += [_text(f"Step {i}: the robot saw this image"), image_part(item.image)]
            else:
                parts.append(_text(f"Step {i}: the robot saw {points.from_steerlab(item.scene)}"))
            command = points.from_steerlab(item.command.strip())
            parts.append(_text(f"and was given the command: {command}"))
    else:
        parts.append(_text("History: no commands have been issued yet in this episode."))
    if scene is None:
        parts += [_text("Current image:"), image_part(image)]
    else:
        parts.append(_text(f"Current scene: {points.from_steerlab(scene)}"))
    parts.append(_text(f"Task: {task.strip()}\nWhat should the robot's next command be?"))
    system = load_prompt(mode, points, images=scene is None).replace("{task}", task.strip())
    if scene is not None:  # a text-only server takes a string, not content parts
        return [
            {"role": "system", "content": system},
            {"role": "user", "content": "\n".join(p["text"] for p in parts)},
        ]
    return [{"role": "system", "content": system}, {"role": "user", "content": parts}]


def build_pointing_prompt(
    description: str, image: np.ndarray, points: PointConvention | None = None
) -> list[dict]:
    """Chat messages asking a VLM where ``description`` is in ``image``.

    The answer is one point in ``points``' convention (ours when None); `parse_point` reads it.
    """
    if not isinstance(description, str) or not description.strip():
        raise ValueError(
            f"build_pointing_prompt: description must be non-empty text, got {description!r}"
        )
    _check_image(image, "build_pointing_prompt: image")
    height, width = image.shape[:2]
    points = points or point_convention("steerlab")
    text = (
        load_prompt("pointing", points)
        .replace("{example}", points.format((120, 85)))
        .replace("{description}", description.strip())
        .replace("{width}", str(width))
        .replace("{height}", str(height))
    )
    return [{"role": "user", "content": [_text(text), image_part(image)]}]


_THINK = re.compile(r"<think>.*?(?:</think>|\Z)", re.DOTALL | re.IGNORECASE)
_COMMAND_LINE = re.compile(
    r"^[ \t>#*\-\d.)]*\**(?:final\s+)?command\**\s*:\**(.*)$", re.IGNORECASE | re.MULTILINE
)
_WRAPPERS = "\"'`“”‘’*"


def parse_final_command(answer_text: str, points: PointConvention | None = None) -> str:
    """The command on the last line starting ``COMMAND:`` (any case, or ``Final command:``).

    Tolerates markdown bold, list markers, ``<think>`` blocks (dropped) and the command
    on the line after a bare ``COMMAND:``; strips quotes, backticks and spaces around it.
    With ``points``, the command's points are read in that convention and written as ours
    (`PointConvention.to_steerlab`). Raises `VLMAnswerError` when there is no such line, it
    is empty, or a point is malformed or out of range.
    """
    if not isinstance(answer_text, str):
        raise VLMAnswerError(f"the answer must be text, got {type(answer_text).__name__}")
    text = _THINK.sub("", answer_text)
    matches = list(_COMMAND_LINE.finditer(text))
    if not matches:
        raise VLMAnswerError(f"the answer has no final 'COMMAND:' line: {_clip(answer_text)!r}")
    last = matches[-1]
    command = last.group(1).strip()
    if not command:  # "COMMAND:" alone: take the next non-empty line
        following = [ln.strip() for ln in text[last.end() :].splitlines() if ln.strip()]
        command = following[0] if following else ""
    command = command.strip().strip(_WRAPPERS).strip()
    if not command:
        raise VLMAnswerError("the answer's final 'COMMAND:' line is empty")
    if points is None:
        return command
    try:
        return points.to_steerlab(command)
    except PointError as exc:
        raise VLMAnswerError(f"the command {_clip(command)!r}: {exc}") from None


def parse_point(answer_text: str, points: PointConvention) -> tuple[int, int]:
    """The last point in a pointing answer, read in ``points``' convention, as our ``(x, y)``.

    Raises `VLMAnswerError` when the answer has none, or it is malformed or out of range.
    """
    if not isinstance(answer_text, str):
        raise VLMAnswerError(f"the pointing answer must be text, got {type(answer_text).__name__}")
    try:
        return points.parse(_THINK.sub("", answer_text))
    except PointError as exc:
        raise VLMAnswerError(f"the pointing answer: {exc}") from None


def _clip(text: str, n: int = 120) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."
