"""`ReasonerHighLevel`: the learned embodied reasoner as a high level of the hierarchical loop.

Each query decodes ``RATIONALE: … COMMAND: …`` from the camera image and the task,
reads the ``COMMAND:`` line (`split_output`) and checks it with the grammar. A command
that is missing or does not parse never reaches the policy: the high level tries a few
sampled answers, then falls back to the task text, and counts what happened
(``stats``: queries, greedy, sampled, task_fallback, forced, no_command, unparsed).
Every decision of the episode is kept in ``log`` (query, source, rationale, command, text).
Registered as ``make_high_level("reasoner:<checkpoint>")``; evaluation runs query it
every N = 5 steps, as the paper does. With a ``chooser`` (a `steerlab.affordance.StyleChooser`)
a checked answer is rewritten in the style the chooser ranks first (``chooser.restyle``).

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from steerlab.reasoner.checkpoint import load_reasoner_checkpoint
from steerlab.reasoner.decode import CommandTrie, Decoded, generate
from steerlab.reasoner.model import ReasonerNet
from steerlab.reasoner.text import ReasonerOutputError, ReasonerVocab, split_output

STAT_KEYS = ("queries", "greedy", "sampled", "task_fallback", "forced", "no_command", "unparsed")


@dataclass
class Reasoner:
    """A loaded reasoner: network, vocabulary, command trie and whether it writes rationales."""

    net: ReasonerNet
    vocab: ReasonerVocab
    trie: CommandTrie
    with_rationale: bool
    path: str = ""

    @classmethod
    def load(cls, path: str | os.PathLike) -> Reasoner:
        """Load a checkpoint written by `train_reasoner`; raises `CheckpointError` or
        FileNotFoundError."""
        ckpt, net, vocab = load_reasoner_checkpoint(path)
        return cls(
            net,
            vocab,
            CommandTrie(ckpt["templates"], vocab.eos),
            bool(ckpt["with_rationale"]),
            str(path),
        )

    @property
    def uses_state(self) -> bool:
        return self.net.cfg.use_state

    def answer(
        self,
        image: np.ndarray,
        task: str,
        state: np.ndarray | None = None,
        generator: torch.Generator | None = None,
        temperature: float = 1.0,
        constrained: bool = True,
    ) -> Decoded:
        """One decoded answer (greedy when ``generator`` is None); see
        `steerlab.reasoner.generate`."""
        return generate(
            self.net,
            self.vocab,
            self.trie,
            image,
            task,
            state,
            self.with_rationale,
            generator,
            temperature,
            constrained,
        )


class ReasonerHighLevel:
    """High level that asks a `Reasoner` what to do, with checked fallbacks.

    samples: sampled answers tried after a greedy one that fails the grammar.
    temperature: of those samples. seed: seeds the sampling (reset at each `reset`).
    constrained: use the constrained decoder (False shows the fallbacks at work).
    parse: the grammar's parser (default `steerlab.commands.parse`).
    chooser: picks the style of each command (None: whatever the reasoner writes).
    """

    def __init__(
        self,
        reasoner: Reasoner,
        samples: int = 3,
        temperature: float = 1.0,
        seed: int = 0,
        constrained: bool = True,
        parse=None,
        chooser=None,
    ):
        if samples < 0:
            raise ValueError(f"ReasonerHighLevel: samples must be >= 0, got {samples}")
        if parse is None:
            from steerlab.commands import parse
        self.reasoner, self.samples, self.temperature, self.seed = (
            reasoner,
            samples,
            temperature,
            seed,
        )
        self.constrained, self.parse, self.chooser = constrained, parse, chooser
        self.stats: Counter = Counter({k: 0 for k in STAT_KEYS})
        self.log: list[dict] = []
        self.env, self.task = None, ""  # the episode's env and task instruction, set by `reset`
        self._generator = torch.Generator().manual_seed(seed)

    @classmethod
    def load(cls, path: str | os.PathLike, seed: int = 0, **kwargs) -> ReasonerHighLevel:
        return cls(Reasoner.load(path), seed=seed, **kwargs)

    def reset(self, env) -> None:
        """Start an episode: remember the task, clear the log, reseed the sampler (stats
        accumulate)."""
        self.env, self.task, self.log = env, env.task.instruction, []
        self._generator.manual_seed(self.seed)

    def check(self, text: str) -> str | None:
        """The command of ``text`` if it has a COMMAND line the grammar accepts, else None
        (counted)."""
        try:
            _, command = split_output(text)
        except ReasonerOutputError:
            self.stats["no_command"] += 1
            return None
        try:
            self.parse(command)
        except ValueError:
            self.stats["unparsed"] += 1
            return None
        return command

    def decide(self, image: np.ndarray, state: np.ndarray | None = None) -> dict:
        """Decode, check and fall back; returns the log row (source: greedy | sampled |
        task_fallback)."""
        self.stats["queries"] += 1
        tries = [None] + [self._generator] * self.samples
        for k, generator in enumerate(tries):
            answer = self.reasoner.answer(
                image, self.task, state, generator, self.temperature, self.constrained
            )
            self.stats["forced"] += answer.forced
            command = self.check(answer.text)
            if command is not None:
                source = "greedy" if k == 0 else "sampled"
                break
        else:
            command, source = self.task, "task_fallback"
        if self.chooser is not None and source != "task_fallback":
            answer, command = self.chooser.restyle(self, answer, command, image, state)
        self.stats[source] += 1
        return {
            "source": source,
            "rationale": answer.rationale,
            "command": command,
            "text": answer.text,
        }

    def command(self, obs: dict, history: list) -> str:
        """The `HighLevel` protocol: a checked command for this observation."""
        row = {"query": len(history), **self.decide(obs["image"], obs.get("state"))}
        self.log.append(row)
        return row["command"]


_LOADED: dict[str, Reasoner] = {}


def build_reasoner_high_level(arg: str, seed: int) -> ReasonerHighLevel:
    """Factory builder for ``"reasoner:<checkpoint path>"``; one loaded `Reasoner` per process and
    path."""
    if not arg:
        raise ValueError(
            "high level 'reasoner' needs a checkpoint: 'reasoner:<path to reasoner .pt>'"
        )
    key = str(Path(arg).resolve())
    if key not in _LOADED:
        _LOADED[key] = Reasoner.load(arg)
    return ReasonerHighLevel(_LOADED[key], seed=seed)
