"""The reasoner's text: the ``RATIONALE: …\\nCOMMAND: …`` format, its token vocabulary and
detokenisation.

A target is written as the paper's code writes it::

    RATIONALE: the gripper is empty and the carrot lies ahead of it, so ...
    COMMAND: reach for the carrot

and tokenised into ``<bos> <rationale> r1 … rn <command> c1 … cm <eos>`` (the
non-reasoning ablation drops ``<rationale> r1 … rn``). Word pieces come from
`steerlab.policy.split_command`, so command coordinates are the policy's coordinate
tokens (one per value 0..255) and `ReasonerVocab` is a `CommandTokenizer` with four
marker words added; a reasoner fine-tuned from the tiny VLM extends the VLM's vocabulary
(``base_words``), keeping its ids. `detokenize` is the exact inverse on command text: every
training command must round-trip (`check_round_trip`), or it would not reach the policy intact.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from steerlab.policy import CommandTokenizer, normalize_command, split_command
from steerlab.vlm.vocab import MARKERS, OrderedTokenizer, WordPieceText, detokenize


class ReasonerOutputError(ValueError):
    """Reasoner text without a ``COMMAND:`` line, or with an empty one."""


def format_output(command: str, rationale: str | None = None) -> str:
    """``"RATIONALE: …\\nCOMMAND: …"`` (just ``"COMMAND: …"`` without a rationale)."""
    head = "" if rationale is None else f"RATIONALE: {rationale.strip()}\n"
    return f"{head}COMMAND: {command.strip()}"


def split_output(text: str) -> tuple[str | None, str]:
    """``(rationale or None, command)`` from reasoner text; the last ``COMMAND:`` line wins.

    Raises `ReasonerOutputError` when no line starts with ``COMMAND:`` or the command is
    empty. The command is returned as written; the grammar decides whether it is valid.
    """
    if not isinstance(text, str):
        raise ReasonerOutputError(f"reasoner output must be a str, got {type(text).__name__}")
    rationale, command = None, None
    for line in text.splitlines():
        head, sep, rest = line.strip().partition(":")
        if not sep:
            continue
        if head.strip().upper() == "RATIONALE":
            rationale = rest.strip()
        elif head.strip().upper() == "COMMAND":
            command = rest.strip()
    if command is None:
        raise ReasonerOutputError(f"reasoner output has no 'COMMAND:' line: {text[:80]!r}")
    if not command:
        raise ReasonerOutputError(f"reasoner output has an empty 'COMMAND:' line: {text[:80]!r}")
    return rationale, command


def check_round_trip(command: str) -> bool:
    """Whether ``detokenize(split_command(c)) == normalize_command(c)``."""
    return detokenize(split_command(command)) == normalize_command(command)


class ReasonerVocab(WordPieceText):
    """Token ids of reasoner text: a `CommandTokenizer` (pad 0, unk 1, coordinates 2..257, words)
    plus markers.

    ``command_words``/``rationale_words``: ids that may appear in each part (for the
    constrained decoder). ``max_len``: longest target in tokens, markers included.
    ``base_words``: a pretrained VLM's words (`steerlab.vlm.VLMVocab.words`, in order); given,
    they keep their ids and the words only the robot data has follow them, sorted.
    """

    def __init__(
        self,
        command_words: Iterable[str],
        rationale_words: Iterable[str],
        max_len: int,
        base_words: Sequence[str] = (),
    ):
        self.command_words = sorted(set(command_words))
        self.rationale_words = sorted(set(rationale_words))
        self.base_words = list(base_words)
        own = [*self.command_words, *self.rationale_words, *MARKERS]
        if self.base_words:
            extra = sorted(set(own) - set(self.base_words))
            self.tokenizer = OrderedTokenizer([*self.base_words, *extra], max_len)
        else:
            self.tokenizer = CommandTokenizer(own, max_len)
        self.max_len = max_len
        self.bos, self.eos, self.rationale, self.command = (
            self.tokenizer.token_id(m) for m in MARKERS
        )

    @classmethod
    def from_texts(
        cls,
        commands: Iterable[str],
        rationales: Iterable[str],
        margin: int = 8,
        base_words: Sequence[str] = (),
    ) -> ReasonerVocab:
        """Vocabulary of training commands and rationales (after ``base_words``, if any);
        ``max_len`` = longest target + ``margin``."""
        commands, rationales = list(commands), list(rationales)
        if not commands:
            raise ValueError("ReasonerVocab.from_texts: no commands given")
        cpieces = [split_command(c) for c in commands]
        rpieces = [split_command(r) for r in rationales] or [[]]
        longest = max(map(len, cpieces)) + max(map(len, rpieces)) + 4
        words = lambda pieces: {p for ps in pieces for p in ps if not p.isdigit()}  # noqa: E731
        return cls(words(cpieces), words(rpieces), longest + margin, base_words)

    def encode_target(self, command: str, rationale: str | None) -> np.ndarray:
        """``(max_len,)`` int64: ``<bos> [<rationale> r…] <command> c… <eos>``, zero-padded."""
        ids = [self.bos]
        if rationale is not None:
            ids += [self.rationale, *self.ids(rationale)]
        ids += [self.command, *self.ids(command), self.eos]
        if len(ids) > self.max_len:
            raise ValueError(
                f"reasoner target has {len(ids)} tokens > max_len {self.max_len}: {command!r}"
            )
        out = np.zeros(self.max_len, dtype=np.int64)
        out[: len(ids)] = ids
        return out

    def encode_task(self, task: str, max_len: int) -> np.ndarray:
        """``(max_len,)`` int64 ids of the task text, zero-padded (cut to ``max_len``)."""
        ids = self.ids(task)[:max_len] or [1]
        out = np.zeros(max_len, dtype=np.int64)
        out[: len(ids)] = ids
        return out

    def state_dict(self) -> dict:
        """JSON-serialisable state."""
        state = {
            "kind": "ReasonerVocab",
            "command_words": self.command_words,
            "rationale_words": self.rationale_words,
            "max_len": self.max_len,
        }
        return {**state, "base_words": self.base_words} if self.base_words else state

    @classmethod
    def from_state(cls, state: dict) -> ReasonerVocab:
        if not isinstance(state, dict) or state.get("kind") != "ReasonerVocab":
            raise ValueError("ReasonerVocab.from_state: not a ReasonerVocab state")
        return cls(
            state["command_words"],
            state["rationale_words"],
            int(state["max_len"]),
            state.get("base_words", ()),
        )
