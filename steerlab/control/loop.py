"""The hierarchical loop: a high level picks a command every N steps, the policy follows it.

A high level is anything with ``reset(env)`` and ``command(obs, history) -> str | None``
(the `HighLevel` protocol): a scripted oracle (reads the sim), a learned reasoner, an
in-context planner, or a person at the console. ``None`` keeps the current command; a
`Fallback` is a command the high level repeats because it could not choose one (its VLM
failed, say), and the timeline marks it. Every command is parsed by the grammar before it
reaches the policy; one that does not parse is refused, counted, and the loop keeps the
last valid command.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class HighLevel(Protocol):
    """Chooses what the robot should do next, and how to say it."""

    def reset(self, env) -> None: ...

    def command(self, obs: dict, history: list[Query]) -> str | None: ...


class Fallback(str):
    """Command text a high level falls back to, not one it chose; ``reason`` says why."""

    reason: str

    def __new__(cls, text: str, reason: str):
        if not reason:
            raise ValueError(f"Fallback {text!r}: a fallback needs a reason")
        value = super().__new__(cls, text)
        value.reason = reason
        return value

    def __getnewargs__(self):  # copies and pickles keep the reason
        return str(self), self.reason


@dataclass
class Query:
    """One high-level decision: when, what was said, whether the grammar accepted it.

    ``error``: the grammar's reason for refusing the text, or for a ``fallback`` (a `Fallback`
    the high level returned) the high level's reason for falling back.
    """

    step: int
    text: str | None
    valid: bool
    error: str = ""
    image: np.ndarray | None = field(default=None, repr=False)
    fallback: bool = False


@dataclass
class Rollout:
    """What one hierarchical episode did: the result, the command timeline, the tool path."""

    success: dict
    queries: list[Query]
    path: np.ndarray  # (T + 1, 7) states
    steps: int
    unstable: bool = False

    @property
    def refused(self) -> int:
        """Commands the grammar rejected (the loop kept the previous one)."""
        return sum(not q.valid for q in self.queries if q.text is not None)

    def timeline(self) -> list[dict]:
        """The command timeline as JSON-able rows (`timeline`)."""
        return timeline(self.queries)


def timeline(queries: list[Query]) -> list[dict]:
    """Queries as JSON-able rows: step, command, valid, error, fallback."""
    return [
        {
            "step": q.step,
            "command": q.text,
            "valid": q.valid,
            "error": q.error,
            "fallback": q.fallback,
        }
        for q in queries
    ]


class FixedCommand:
    """The simplest high level: one command for the whole episode (e.g. the task text)."""

    def __init__(self, text: str | None = None):
        self.text = text

    def reset(self, env) -> None:
        self._text = self.text if self.text is not None else env.task.instruction

    def command(self, obs, history):
        return self._text if not history else None


def run_hierarchical(
    env,
    policy,
    high_level: HighLevel,
    seed: int,
    layout=None,
    query_every: int = 10,
    max_steps: int | None = None,
    parse: Callable[[str], object] | None = None,
    keep_images: bool = False,
) -> Rollout:
    """Roll out ``policy`` steered by ``high_level`` in ``env`` for one seeded episode.

    Args:
        env: a `steerlab.sim.SteerEnv` (reset here with ``seed`` and ``layout``).
        policy: anything with ``act(image, command, state) -> (7,) action``.
        high_level: see `HighLevel`; queried at step 0 and every ``query_every`` steps.
        query_every: control steps between queries (10 = 2 s at 5 Hz, the paper's rule
            for human and oracle steering; 5 for the reasoner; 20 for in-context).
        parse: the grammar's parser (default `steerlab.commands.parse`).
        keep_images: store the queried frame in each `Query` (for notebooks).
    """
    if query_every < 1:
        raise ValueError(f"query_every must be ≥ 1 step, got {query_every}")
    if parse is None:
        from steerlab.commands import parse
    options = {"layout": layout} if layout is not None else None
    obs, info = env.reset(seed=seed, options=options)
    high_level.reset(env)
    if hasattr(policy, "reset"):  # a `steerlab.policy.Policy` remembers its last action and samples
        policy.reset(seed=seed)
    horizon = env.max_steps if max_steps is None else int(max_steps)
    current = env.task.instruction
    queries: list[Query] = []
    path = [obs["state"].copy()]
    unstable = False
    for step in range(horizon):
        if step % query_every == 0:
            text = high_level.command(obs, queries)
            if text is not None:
                fallback = isinstance(text, Fallback)
                reason, text = (text.reason if fallback else ""), str(text)
                try:
                    parse(text)
                    current, query = text, Query(step, text, True, reason, fallback=fallback)
                except ValueError as err:
                    query = Query(step, text, False, error=str(err), fallback=fallback)
            else:
                query = Query(step, None, True)
            if keep_images:
                query.image = obs["image"].copy()
            queries.append(query)
        action = policy.act(obs["image"], current, obs["state"])
        obs, _, terminated, truncated, info = env.step(action)
        path.append(obs["state"].copy())
        unstable = bool(info.get("unstable", False))
        if terminated or truncated:
            break
    return Rollout(
        success=dict(info["success"]),
        queries=queries,
        path=np.array(path),
        steps=step + 1,
        unstable=unstable,
    )
