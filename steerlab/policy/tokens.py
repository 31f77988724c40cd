"""Tokenizers: command text to word/coordinate token ids, 7-D actions to 256 bins and back.

`CommandTokenizer` gives every integer 0..255 its own token (so ``[144, 123]`` becomes
``[``, ``<144>``, ``,``, ``<123>``, ``]``), every word seen in the training pools a token,
and everything else ``<unk>``: a held-out object name is representable but unknown to the
model, as in the paper's semantic split. `ActionTokenizer` discretises actions the
OpenVLA way: per-dimension q01/q99 scaling to [-1, 1], then 256 uniform bins; the gripper
(absolute, 1 = open, 0 = closed) is binary and uses only bin 0 (closed) and bin 255 (open)
of the same 256-way head.

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

from steerlab.conventions import ACTION_DIM, FRAME

PAD, UNK = "<pad>", "<unk>"
#: id of the first coordinate token; coordinate value v has id ``COORD_OFFSET + v``
COORD_OFFSET = 2
NUM_COORDS = FRAME  # one token per pixel coordinate 0..COORD_MAX
NUM_BINS = 256  # bins per action dimension (OpenVLA's count; not the pixel frame)

_TOKEN_RE = re.compile(r"\d+|[a-z]+(?:'[a-z]+)*|\S")


def normalize_command(text: str) -> str:
    """Lowercase, strip, collapse whitespace and drop one trailing period."""
    if not isinstance(text, str):
        raise ValueError(f"command must be a str, got {type(text).__name__}")
    text = " ".join(text.lower().split())
    return text[:-1].rstrip() if text.endswith(".") else text


def split_command(text: str) -> list[str]:
    """Word pieces of a normalised command: integers, words (with apostrophes), single symbols."""
    return _TOKEN_RE.findall(normalize_command(text))


class CommandTokenizer:
    """Command text -> fixed-length int64 ids (``max_len``), 0 = padding.

    Ids: 0 ``<pad>``, 1 ``<unk>``, ``2..257`` the coordinate values 0..255, then the
    vocabulary words in sorted order. Integers above 255 map to ``<unk>``.
    """

    def __init__(self, words: Iterable[str], max_len: int):
        words = sorted(set(words))
        bad = [
            w
            for w in words
            if w.isdigit() or w in (PAD, UNK) or not w or any(c.isspace() for c in w)
        ]
        if bad:
            raise ValueError(f"CommandTokenizer: invalid vocabulary words {bad[:5]}")
        if not isinstance(max_len, int) or max_len < 1:
            raise ValueError(f"CommandTokenizer: max_len must be a positive int, got {max_len!r}")
        self.words = words
        self.max_len = max_len
        self._ids = {w: COORD_OFFSET + NUM_COORDS + i for i, w in enumerate(words)}

    @classmethod
    def from_texts(
        cls, texts: Iterable[str], max_len: int | None = None, margin: int = 8
    ) -> CommandTokenizer:
        """Build the vocabulary from training texts; ``max_len`` defaults to the longest +
        ``margin``."""
        pieces = [split_command(t) for t in texts]
        if not pieces:
            raise ValueError("CommandTokenizer.from_texts: no texts given")
        words = {p for ps in pieces for p in ps if not p.isdigit()}
        longest = max(len(ps) for ps in pieces)
        if max_len is None:
            max_len = longest + margin
        elif longest > max_len:
            raise ValueError(
                f"CommandTokenizer.from_texts: a training text has {longest} tokens > max_len "
                f"{max_len}"
            )
        return cls(words, max_len)

    @property
    def vocab_size(self) -> int:
        return COORD_OFFSET + NUM_COORDS + len(self.words)

    def token_id(self, piece: str) -> int:
        """Id of one piece: a coordinate, a known word, or ``<unk>``."""
        if piece.isdigit():
            value = int(piece)
            return COORD_OFFSET + value if value < NUM_COORDS else 1
        return self._ids.get(piece, 1)

    def encode(self, text: str) -> np.ndarray:
        """``(max_len,)`` int64 ids, zero-padded; raises ValueError if the text is too long."""
        pieces = split_command(text)
        if not pieces:
            raise ValueError(f"command {text!r} is empty")
        if len(pieces) > self.max_len:
            raise ValueError(
                f"command {text!r} has {len(pieces)} tokens, more than this tokenizer's max_len "
                f"{self.max_len}"
            )
        ids = np.zeros(self.max_len, dtype=np.int64)
        ids[: len(pieces)] = [self.token_id(p) for p in pieces]
        return ids

    def encode_batch(self, texts: Iterable[str]) -> np.ndarray:
        """``(B, max_len)`` int64 ids."""
        return np.stack([self.encode(t) for t in texts])

    def decode(self, ids: Iterable[int]) -> str:
        """Readable text of ids (padding dropped); for inspection, not an exact inverse."""
        inverse = {i: w for w, i in self._ids.items()}
        out = []
        for i in map(int, ids):
            if i == 0:
                continue
            if COORD_OFFSET <= i < COORD_OFFSET + NUM_COORDS:
                out.append(str(i - COORD_OFFSET))
            else:
                out.append(inverse.get(i, UNK))
        return " ".join(out)

    def state_dict(self) -> dict:
        """JSON-serialisable state."""
        return {"kind": "CommandTokenizer", "words": list(self.words), "max_len": self.max_len}

    @classmethod
    def from_state(cls, state: dict) -> CommandTokenizer:
        if not isinstance(state, dict) or state.get("kind") != "CommandTokenizer":
            raise ValueError("CommandTokenizer.from_state: not a CommandTokenizer state")
        return cls(state["words"], int(state["max_len"]))


class ActionTokenizer:
    """7-D actions <-> ``(…, 7)`` bins in 0..255.

    Dims 0..5: ``a_n = clip(2 (a - q01) / (q99 - q01) - 1, -1, 1)``, bin
    ``floor((a_n + 1) / 2 * 256)`` clipped to 255; decoding returns the bin centre mapped
    back through q01/q99 (a dimension with q99 == q01 decodes to q01). Dim 6, the gripper,
    is binary: bin 255 if ``a >= 0.5`` (open) else bin 0; decodes to 1.0 for bins >= 128.
    """

    def __init__(self, q01: Iterable[float], q99: Iterable[float]):
        self.q01 = np.asarray(q01, dtype=np.float64)
        self.q99 = np.asarray(q99, dtype=np.float64)
        if self.q01.shape != (ACTION_DIM - 1,) or self.q99.shape != (ACTION_DIM - 1,):
            raise ValueError(f"ActionTokenizer: q01/q99 must have shape ({ACTION_DIM - 1},)")
        if not (
            np.all(np.isfinite(self.q01))
            and np.all(np.isfinite(self.q99))
            and np.all(self.q99 >= self.q01)
        ):
            raise ValueError("ActionTokenizer: q01/q99 must be finite with q99 >= q01")

    @classmethod
    def fit(cls, actions: np.ndarray) -> ActionTokenizer:
        """Per-dimension 1 % / 99 % quantiles of ``(N, 7)`` training actions."""
        actions = _check_actions(actions, "ActionTokenizer.fit")
        if len(actions) == 0:
            raise ValueError("ActionTokenizer.fit: no actions given")
        q01, q99 = np.quantile(
            actions[:, : ACTION_DIM - 1].astype(np.float64), [0.01, 0.99], axis=0
        )
        return cls(q01, q99)

    def _span(self) -> np.ndarray:
        return self.q99 - self.q01

    def encode(self, actions: np.ndarray) -> np.ndarray:
        """``(…, 7)`` float actions -> ``(…, 7)`` int64 bins."""
        actions = _check_actions(actions, "ActionTokenizer.encode")
        span = self._span()
        safe = np.where(span > 0, span, 1.0)
        norm = np.where(span > 0, 2.0 * (actions[..., :-1] - self.q01) / safe - 1.0, 0.0)
        norm = np.clip(norm, -1.0, 1.0)
        bins = np.minimum(np.floor((norm + 1.0) / 2.0 * NUM_BINS), NUM_BINS - 1).astype(np.int64)
        grip = np.where(actions[..., -1:] >= 0.5, NUM_BINS - 1, 0).astype(np.int64)
        return np.concatenate([bins, grip], axis=-1)

    def decode(self, bins: np.ndarray) -> np.ndarray:
        """``(…, 7)`` bins -> ``(…, 7)`` float32 actions (bin centres)."""
        bins = np.asarray(bins)
        if bins.shape[-1:] != (ACTION_DIM,) or not np.issubdtype(bins.dtype, np.integer):
            raise ValueError(
                f"ActionTokenizer.decode: want integer bins of shape (..., 7), got {bins.dtype} "
                f"{bins.shape}"
            )
        if bins.size and (bins.min() < 0 or bins.max() >= NUM_BINS):
            raise ValueError(f"ActionTokenizer.decode: bins must lie in 0..{NUM_BINS - 1}")
        centres = (bins[..., :-1] + 0.5) / NUM_BINS * 2.0 - 1.0
        arm = 0.5 * (centres + 1.0) * self._span() + self.q01
        grip = (bins[..., -1:] >= NUM_BINS // 2).astype(np.float64)
        return np.concatenate([arm, grip], axis=-1).astype(np.float32)

    def state_dict(self) -> dict:
        """JSON-serialisable state."""
        return {"kind": "ActionTokenizer", "q01": self.q01.tolist(), "q99": self.q99.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> ActionTokenizer:
        if not isinstance(state, dict) or state.get("kind") != "ActionTokenizer":
            raise ValueError("ActionTokenizer.from_state: not an ActionTokenizer state")
        return cls(state["q01"], state["q99"])


def _check_actions(actions, where: str) -> np.ndarray:
    actions = np.asarray(actions)
    if actions.shape[-1:] != (ACTION_DIM,):
        raise ValueError(
            f"{where}: actions must have shape (..., {ACTION_DIM}), got {actions.shape}"
        )
    if not np.all(np.isfinite(actions)):
        raise ValueError(f"{where}: actions contain NaN or inf")
    return actions
