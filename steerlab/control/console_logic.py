"""The human steering console's logic, without widgets: clicks to pixels, placeholders, the 2 s
rule, stepping.

The paper's operator interrupts a rollout, types a steering command with placeholder
markers (``grasp the carrot at <p>``), clicks the camera image to fill them, and the
rollout resumes; interventions are at least 2 s (10 steps at 5 Hz) apart. `ConsoleSession`
holds that state machine for one episode so it can be tested without a browser; the
widget front end is `steerlab.control.console.SteeringConsole`.

Taught in notebook 04_steering_by_hand.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.control.loop import Query, timeline
from steerlab.conventions import frame_to_image, image_to_pixels


def click_to_pixel(x: float, y: float, width: int, height: int) -> tuple[int, int] | None:
    """A click at natural-image pixel ``(x, y)`` of a ``width`` x ``height`` picture -> command
    pixel ``(x, y)`` in 0..255 (`steerlab.conventions.image_to_pixels`), or None when the click is
    outside the picture."""
    if width <= 0 or height <= 0:
        raise ValueError(f"click_to_pixel: picture size must be positive, got {width} x {height}")
    if not (math.isfinite(x) and math.isfinite(y)) or not (0 <= x < width and 0 <= y < height):
        return None
    return int(image_to_pixels(x, width)), int(image_to_pixels(y, height))


def fill_next(text: str, point: tuple[int, int]) -> str:
    """``text`` with its first ``<...>`` placeholder replaced by ``[x, y]``; unchanged if it has
    none."""
    if not find_placeholders(text):
        return text
    head, sep, tail = text.partition(
        ">"
    )  # a placeholder holds no "<" or ">": the first ">" closes the first one
    return fill_placeholders(head + sep, [point]) + tail


def mark_points(image: np.ndarray, points, radius: int = 2) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) uint8 with a red square on each command pixel (0..255
    frame)."""
    out = np.array(image, dtype=np.uint8, copy=True)
    h, w = out.shape[:2]
    for x, y in points:
        cx, cy = int(frame_to_image(x + 0.5, w)), int(frame_to_image(y + 0.5, h))
        out[max(0, cy - radius) : cy + radius + 1, max(0, cx - radius) : cx + radius + 1] = (
            255,
            40,
            40,
        )
    return out


class ConsoleSession:
    """One steered episode: ``env`` + ``policy``, the command in force and the operator's draft.

    env: a `steerlab.sim.SteerEnv`; policy: anything with ``act(image, command, state)``.
    min_gap: fewest control steps between two interventions (10 = 2 s); a command sent
    sooner waits (``pending``) and takes over at the first step the rule allows.
    parse: raises ValueError on a command the robot cannot take (default: the policy's
        ``encode_command`` if it has one, else `steerlab.commands.parse`).
    """

    def __init__(
        self,
        env,
        policy,
        seed: int = 0,
        layout=None,
        min_gap: int = 10,
        parse: Callable[[str], object] | None = None,
    ):
        if int(min_gap) < 1:
            raise ValueError(f"ConsoleSession: min_gap must be >= 1 step, got {min_gap}")
        if parse is None:  # the policy's own gate when it has one: the grammar, then its tokenizer
            parse = getattr(policy, "encode_command", None)
        if parse is None:
            from steerlab.commands import parse
        self.env, self.policy, self.layout, self.min_gap, self.parse = (
            env,
            policy,
            layout,
            int(min_gap),
            parse,
        )
        self.seed = int(seed)
        self.reset()

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None) -> None:
        """Start the episode again (same seed and layout unless ``seed`` is given); the task's
        instruction is the first command."""
        if seed is not None:
            self.seed, self.layout = int(seed), None
        options = {"layout": self.layout} if self.layout is not None else None
        self.obs, self.info = self.env.reset(seed=self.seed, options=options)
        if hasattr(
            self.policy, "reset"
        ):  # a `steerlab.policy.Policy` remembers its last action and samples
            self.policy.reset(seed=self.seed)
        self.layout = self.env.layout
        self.command = self.env.task.instruction
        self.draft = ""
        self.pending: str | None = None
        self.points: list[
            tuple[int, int]
        ] = []  # pixels clicked into the current draft, for display
        self.queries: list[Query] = [Query(0, self.command, True)]
        self.last_intervention: int | None = None
        self.path = [self.obs["state"].copy()]
        self.message = (
            "ready: type a command (use <p> for a point, then click the image) and send it"
        )
        self.done = False

    @property
    def steps(self) -> int:
        return self.env.steps

    @property
    def success(self) -> dict:
        return dict(self.info["success"])

    def next_allowed(self) -> int:
        """The first step at which a new command may take over."""
        return 0 if self.last_intervention is None else self.last_intervention + self.min_gap

    # ------------------------------------------------------------------ the command box
    def click(self, x: float, y: float, width: int, height: int) -> tuple[int, int] | None:
        """A click on the picture: fills the draft's next ``<...>``; outside the picture it is
        ignored."""
        pixel = click_to_pixel(x, y, width, height)
        if pixel is None:
            self.message = f"click at ({x}, {y}) is outside the {width} x {height} image: ignored"
            return None
        if find_placeholders(self.draft):
            self.draft = fill_next(self.draft, pixel)
            self.points.append(pixel)
            left = len(find_placeholders(self.draft))
            self.message = f"[{pixel[0]}, {pixel[1]}] filled in" + (
                f"; {left} placeholder(s) left" if left else "; send it"
            )
        else:
            self.message = (
                f"clicked [{pixel[0]}, {pixel[1]}] (no <p> placeholder in the command box to fill)"
            )
        return pixel

    def set_draft(self, text: str) -> None:
        """What the operator has typed so far."""
        if text != self.draft:
            self.points = [p for p in self.points if f"[{p[0]}, {p[1]}]" in text]
        self.draft = text

    def submit(self, text: str | None = None) -> bool:
        """Send the draft (or ``text``): True if the grammar accepts it. A refused command leaves
        the robot on its last command and shows the grammar's message."""
        text = (self.draft if text is None else text).strip()
        if not text:
            self.message = "nothing to send: the command box is empty"
            return False
        holes = find_placeholders(text)
        if holes:
            self.message = (
                f"click the image to fill {len(holes)} placeholder(s) <{'>, <'.join(holes)}> first"
            )
            return False
        try:
            self.parse(text)
        except ValueError as err:
            self.queries.append(Query(self.steps, text, False, error=str(err)))
            self.message = f"not a command, the robot keeps {self.command!r}: {err}"
            return False
        self.pending = text
        self._apply()
        if self.pending is not None:
            self.message = (
                f"queued: takes over at step {self.next_allowed()} (2 s between interventions)"
            )
        return True

    def _apply(self) -> None:
        if self.pending is not None and self.steps >= self.next_allowed():
            self.command, self.pending = self.pending, None
            self.last_intervention = self.steps
            self.queries.append(Query(self.steps, self.command, True))
            self.message = f"step {self.steps}: now following {self.command!r}"

    # ------------------------------------------------------------------ running
    def step(self, n: int = 1) -> int:
        """Run up to ``n`` control steps with the command in force; returns how many ran."""
        ran = 0
        while ran < n and not self.done:
            self._apply()
            action = self.policy.act(self.obs["image"], self.command, self.obs["state"])
            self.obs, _, terminated, truncated, self.info = self.env.step(action)
            self.path.append(self.obs["state"].copy())
            ran += 1
            if terminated or truncated:
                self.done = True
                self.message = f"episode over at step {self.steps}: " + (
                    "success" if self.success["success"] else "no success"
                )
        return ran

    def status(self) -> str:
        """One status line: step, the command in force, success and partial success."""
        s = self.success
        pending = f" · next: {self.pending!r} at step {self.next_allowed()}" if self.pending else ""
        return (
            f"step {self.steps}/{self.env.max_steps} · command: {self.command!r}{pending} · "
            f"success: {'yes' if s['success'] else 'no'} · grasped: "
            f"{'yes' if s['partial'] else 'no'}"
        )

    def timeline(self) -> list[dict]:
        """The command timeline, as the hierarchical loop records it."""
        return timeline(self.queries)
