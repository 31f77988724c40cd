"""The tiny VLM's token vocabulary: the policy's word pieces and coordinates, ids kept in order.

Text is cut into word pieces by `steerlab.policy.split_command`, so a point ``[x, y]`` becomes
the policy's coordinate tokens (one per value 0..255) and the VLM, the policy and the reasoner
read pixels alike. Ids: 0 padding, 1 ``<unk>``, 2..257 the coordinates, then the words in the
order given (`OrderedTokenizer`): a vocabulary extended with new words (the reasoner's,
`steerlab.reasoner.ReasonerVocab`) keeps every id of the one it extends, so the pretrained
embedding rows stay where they were. The four markers are reserved from pretraining on:
``<bos>`` and ``<eos>`` frame an answer, ``<rationale>`` and ``<command>`` the reasoner's parts.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import cached_property

import numpy as np

from steerlab.commands.templates import RESERVED
from steerlab.policy import CommandTokenizer, split_command
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS

BOS, EOS, RATIONALE, COMMAND = "<bos>", "<eos>", "<rationale>", "<command>"
MARKERS = (BOS, EOS, RATIONALE, COMMAND)
_NO_SPACE_BEFORE = frozenset(",.;:!?])")
_NO_SPACE_AFTER = frozenset("[(")


def detokenize(pieces: Sequence[str]) -> str:
    """Join word pieces into text: no space before ``, . ; ] )``, none after ``[ (``."""
    out: list[str] = []
    for piece in pieces:
        if out and piece not in _NO_SPACE_BEFORE and out[-1][-1] not in _NO_SPACE_AFTER:
            out.append(" ")
        out.append(piece)
    return "".join(out)


class OrderedTokenizer(CommandTokenizer):
    """A `CommandTokenizer` whose word ids follow the order of ``words`` (not sorted)."""

    def __init__(self, words: Sequence[str], max_len: int):
        words = list(dict.fromkeys(words))
        super().__init__(words, max_len)
        self.words = words
        self._ids = {w: COORD_OFFSET + NUM_COORDS + i for i, w in enumerate(words)}


def words_of(texts: Iterable[str]) -> set[str]:
    """The word pieces of ``texts`` that are not numbers."""
    return {p for t in texts for p in split_command(t) if not p.isdigit()}


class WordPieceText:
    """Ids <-> text over ``self.tokenizer`` (a `CommandTokenizer` whose words hold `MARKERS`):
    what the VLM's and the reasoner's vocabularies share."""

    tokenizer: CommandTokenizer

    @property
    def size(self) -> int:
        return self.tokenizer.vocab_size

    @cached_property
    def _words_by_id(self) -> dict[int, str]:
        return {self.tokenizer.token_id(w): w for w in self.tokenizer.words}

    def ids(self, text: str) -> list[int]:
        """Ids of one text's word pieces (unknown words -> ``<unk>``)."""
        return [self.tokenizer.token_id(p) for p in split_command(text)]

    def piece(self, token: int) -> str:
        """Text of one id: a coordinate value, a word, a marker or ``<unk>``."""
        if COORD_OFFSET <= token < COORD_OFFSET + NUM_COORDS:
            return str(token - COORD_OFFSET)
        return self._words_by_id.get(int(token), "<unk>")

    def text(self, ids: Iterable[int]) -> str:
        """Detokenised text of ids (markers and padding dropped)."""
        markers = {0, *(self.tokenizer.token_id(m) for m in MARKERS)}
        return detokenize([self.piece(i) for i in map(int, ids) if i not in markers])


class VLMVocab(WordPieceText):
    """Token ids of VLM text: an `OrderedTokenizer` of ``words`` (the markers included).

    max_len: longest answer in tokens, ``<bos>`` and ``<eos>`` included.
    """

    def __init__(self, words: Sequence[str], max_len: int):
        missing = [m for m in MARKERS if m not in words]
        if missing:
            raise ValueError(f"VLMVocab: words lack the markers {missing}")
        self.tokenizer = OrderedTokenizer(words, max_len)
        self.words = self.tokenizer.words
        self.max_len = max_len
        self.bos, self.eos = self.tokenizer.token_id(BOS), self.tokenizer.token_id(EOS)

    @classmethod
    def from_texts(
        cls, texts: Iterable[str], more: Iterable[str] = (), margin: int = 4
    ) -> VLMVocab:
        """The words of ``texts``, of ``more`` texts and of the command grammar (sorted), then
        the markers; ``max_len`` = longest of ``texts`` + 2 markers + ``margin``."""
        texts = list(texts)
        if not texts:
            raise ValueError("VLMVocab.from_texts: no texts given")
        words = sorted(words_of(texts) | words_of(more) | set(RESERVED))
        longest = max(len(split_command(t)) for t in texts)
        return cls([*words, *MARKERS], longest + 2 + margin)

    def encode_prompt(self, text: str, length: int) -> np.ndarray:
        """``(length,)`` int64 ids of a prompt, zero-padded; ValueError if it is longer."""
        ids = self.ids(text)
        if not ids:
            raise ValueError("the question is empty")
        if len(ids) > length:
            raise ValueError(
                f"the question has {len(ids)} tokens; this VLM reads at most {length}: {text!r}"
            )
        out = np.zeros(length, dtype=np.int64)
        out[: len(ids)] = ids
        return out

    def encode_answer(self, text: str) -> np.ndarray:
        """``(max_len,)`` int64: ``<bos> a… <eos>``, zero-padded; ValueError if too long."""
        ids = [self.bos, *self.ids(text), self.eos]
        if len(ids) > self.max_len:
            raise ValueError(f"answer has {len(ids)} tokens > max_len {self.max_len}: {text!r}")
        out = np.zeros(self.max_len, dtype=np.int64)
        out[: len(ids)] = ids
        return out

    def state_dict(self) -> dict:
        """JSON-serialisable state."""
        return {"kind": "VLMVocab", "words": list(self.words), "max_len": self.max_len}

    @classmethod
    def from_state(cls, state: dict) -> VLMVocab:
        if not isinstance(state, dict) or state.get("kind") != "VLMVocab":
            raise ValueError("VLMVocab.from_state: not a VLMVocab state")
        return cls(state["words"], int(state["max_len"]))
