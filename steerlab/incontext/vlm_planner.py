"""The VLM planner: a high level asking a real VLM for each command, with the paper's prompt.

Each query builds the chat messages with `build_prompt` (the task, the steering styles,
up to `HISTORY_LIMIT` past (image, command) pairs and the current image), sends them
with `VLMClient.ask_command` (``<description>`` placeholders are resolved by pointing
queries, the answer must parse as a steering command, a bad answer is asked again once,
then the last valid command is kept), and returns the command. Points go out and come back
in the model's convention (``STEERLAB_VLM_POINTS``). For a server that takes no images
(``STEERLAB_VLM_IMAGES=0``, or one that refuses them: the client says so once and counts
it), each step's image is replaced by its scene as text: the object names and points of
the offline planner's perception (`scene_from_env`), which also resolves placeholders.
Network trouble never stops an episode: `VLMClient` counts it and falls back, and the
fallback is returned as a `steerlab.control.loop.Fallback`, so the loop's timeline marks
it. ``stats`` counts this episode's queries, requests and mishaps. Re-queried every 20
steps by the in-context suite. The answer text of each query is kept in ``trace`` for the
notebook.

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from steerlab.commands import parse
from steerlab.control.loop import Fallback
from steerlab.incontext.prompts import (
    HISTORY_LIMIT,
    MODES,
    HistoryItem,
    build_prompt,
    scene_text,
)
from steerlab.incontext.scene_parse import resolve_point, scene_from_env
from steerlab.incontext.vlm import AskResult, VLMClient


@dataclass
class VLMTurn:
    """One query: the command used and how the VLM produced it."""

    query: int
    command: str
    result: AskResult


class VLMPlanner:
    """A `HighLevel` backed by ``client``; ``mode``: a prompt mode (`MODES`: full, no_reasoning,
    saycan)."""

    def __init__(self, client: VLMClient, mode: str = "full", history_limit: int = HISTORY_LIMIT):
        if mode not in MODES:
            raise ValueError(f"VLMPlanner: unknown mode {mode!r}; modes: {', '.join(MODES)}")
        if not isinstance(history_limit, int) or not 0 <= history_limit <= HISTORY_LIMIT:
            raise ValueError(
                f"VLMPlanner: history_limit must be an int in 0..{HISTORY_LIMIT}, "
                f"got {history_limit!r}"
            )
        self.client = client
        self.mode = mode
        self.history_limit = history_limit
        self.trace: list[VLMTurn] = []
        self._since = dataclasses.replace(client.stats)

    @classmethod
    def from_env(cls, mode: str = "full", seed: int = 0) -> VLMPlanner:
        """A planner whose client reads its settings from the environment (see `VLMClient`)."""
        return cls(VLMClient(seed=seed), mode=mode)

    def reset(self, env) -> None:
        self._env = env
        self.task = env.task.instruction
        self._history: list[HistoryItem] = []
        self._last_valid = self.task
        self.trace = []
        self._since = dataclasses.replace(self.client.stats)

    @property
    def stats(self) -> dict[str, int]:
        """This episode's counts: ``queries`` and the client's `VLMStats` since `reset`."""
        now, since = dataclasses.asdict(self.client.stats), dataclasses.asdict(self._since)
        return {"queries": len(self.trace), **{k: now[k] - since[k] for k in now}}

    def command(self, obs: dict, history: list) -> str:
        image = np.ascontiguousarray(obs["image"])
        scene = scene_from_env(self._env, obs)
        text = scene_text(scene)
        recent = self._history[-self.history_limit :] if self.history_limit else []
        points = self.client.convention(image)

        def messages(images: bool) -> list[dict]:
            if images:
                return build_prompt(self.task, recent, self.mode, image, points=points)
            return build_prompt(self.task, recent, self.mode, scene=text, points=points)

        result = self.client.ask_command(
            messages,
            validate=parse,
            fallback=self._last_valid,
            image=image,
            point=lambda description: resolve_point(description, scene),
        )
        self._last_valid = result.command
        self._history.append(HistoryItem(image, result.command, text))
        self.trace.append(VLMTurn(len(self.trace), result.command, result))
        if result.fallback_used:
            return Fallback(result.command, "no usable VLM answer: " + " | ".join(result.errors))
        return result.command
