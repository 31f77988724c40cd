"""Constrained decoding: the reasoner writes a rationale, then a command that follows a known
command template.

The rationale part may use any rationale word; the command part walks a prefix tree
(`CommandTrie`) of the training commands' templates, in which every coordinate value is
one wildcard slot that takes any of the 256 coordinate tokens. So whatever the network
prefers, the text after ``COMMAND:`` has the shape of a command the grammar accepted in
training, with the model's own coordinates and words. If the rationale runs to its
length budget the ``<command>`` marker is forced (and ``Decoded.forced`` says so).
``constrained=False`` decodes freely over the whole vocabulary, to show what the
constraint prevents. Checking the result against the grammar, and falling back, is the
high level's job (`steerlab.reasoner.ReasonerHighLevel`).

An answer decodes on one torch thread, whatever the process uses elsewhere: at batch 1 each
step's operations are too small to share, and beside another busy program two threads wait on
each other at every one of them (`steerlab.runtime`). Decoding runs the network one token at a
time with `steerlab.vlm.decode.Stepper`.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from steerlab import runtime
from steerlab.conventions import to_pixels, unit_to_pixels
from steerlab.policy import prepare_images
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.reasoner.model import ReasonerNet
from steerlab.reasoner.text import ReasonerVocab, format_output
from steerlab.vlm.decode import Stepper
from steerlab.vlm.model import peak_point

#: placeholder id of a coordinate slot in a template
WILDCARD = -1


def command_templates(commands: list[str], vocab: ReasonerVocab) -> torch.Tensor:
    """``(K, L)`` int32 distinct templates: command ids with coordinates as `WILDCARD`, ``<eos>``,
    0-padded."""
    rows = sorted(
        {
            tuple(
                WILDCARD if COORD_OFFSET <= i < COORD_OFFSET + NUM_COORDS else i
                for i in vocab.ids(c)
            )
            + (vocab.eos,)
            for c in commands
        }
    )
    if not rows:
        raise ValueError("command_templates: no commands given")
    out = torch.zeros(len(rows), max(map(len, rows)), dtype=torch.int32)
    for k, row in enumerate(rows):
        out[k, : len(row)] = torch.tensor(row, dtype=torch.int32)
    return out


class CommandTrie:
    """Prefix tree of command templates: ``allowed(prefix)`` lists the ids that may come next."""

    def __init__(self, templates: torch.Tensor, eos: int):
        if templates.ndim != 2 or not len(templates):
            raise ValueError(
                f"CommandTrie: want (K, L) templates, got shape {tuple(templates.shape)}"
            )
        self.root: dict = {}
        self.depth = 0
        for row in templates.tolist():
            row = [t for t in row if t != 0]
            if row[-1:] != [eos]:
                raise ValueError(f"CommandTrie: a template does not end with <eos> ({eos}): {row}")
            self.depth = max(self.depth, len(row))
            node = self.root
            for t in row:
                node = node.setdefault(t, {})
        self.eos = eos
        self._coords = list(range(COORD_OFFSET, COORD_OFFSET + NUM_COORDS))
        self._masks: dict[tuple[int, int], torch.Tensor] = {}

    def step(self, node: dict, token: int) -> dict:
        """The node after ``token`` (a coordinate id follows the wildcard branch)."""
        if COORD_OFFSET <= token < COORD_OFFSET + NUM_COORDS and WILDCARD in node:
            return node[WILDCARD]
        if token not in node:
            raise ValueError(f"CommandTrie: token {token} is not allowed here")
        return node[token]

    def allowed(self, node: dict) -> list[int]:
        """Ids allowed at ``node``: its words and ``<eos>``, and all coordinates at a wildcard."""
        ids = [t for t in node if t != WILDCARD]
        return ids + self._coords if WILDCARD in node else ids

    def mask(self, node: dict, size: int) -> torch.Tensor:
        """`allowed_mask` of ``allowed(node)`` over a vocabulary of ``size``, made once per
        node."""
        key = (id(node), size)
        if key not in self._masks:
            self._masks[key] = allowed_mask(self.allowed(node), size)
        return self._masks[key]


@dataclass
class Decoded:
    """One decoded reasoner answer: the text (``RATIONALE: …\\nCOMMAND: …``) and its parts.

    grounded: ``(2,)`` int pixel (0..255 frame) where a network with a grounding head (one
    fine-tuned from the tiny VLM) located what the task names, read into its memory before
    it wrote a token; None without one.
    """

    command: str
    rationale: str | None
    text: str
    forced: bool = False
    tokens: list[int] = field(default_factory=list, repr=False)
    grounded: np.ndarray | None = None


def _pick(logits: torch.Tensor, mask: torch.Tensor | None, temperature: float, generator) -> int:
    """The next id: ``mask`` (0 allowed, -inf not; None: any) added to the logits, then the
    arg-max (``generator`` None) or a draw at ``temperature``."""
    if mask is not None:
        logits = logits + mask
    if generator is None:
        return int(logits.argmax())
    probs = torch.softmax(logits / temperature, -1)
    return int(torch.multinomial(probs, 1, generator=generator))


def allowed_mask(ids: list[int], size: int) -> torch.Tensor:
    """``(size,)`` float: 0 at ``ids``, -inf elsewhere (added to logits, it keeps only those)."""
    mask = torch.full((size,), float("-inf"))
    mask[torch.as_tensor(ids)] = 0.0
    return mask


@torch.inference_mode()
def generate(
    net: ReasonerNet,
    vocab: ReasonerVocab,
    trie: CommandTrie,
    image: np.ndarray,
    task: str,
    state: np.ndarray | None = None,
    with_rationale: bool = True,
    generator: torch.Generator | None = None,
    temperature: float = 1.0,
    constrained: bool = True,
) -> Decoded:
    """Decode one answer for one ``(H, W, 3)`` uint8 camera image, the task text and (if the
    network uses it) the ``(7,)`` robot state.

    ``generator=None`` decodes greedily; a `torch.Generator` samples at ``temperature``.
    """
    if temperature <= 0:
        raise ValueError(f"generate: temperature must be > 0, got {temperature}")
    image = np.asarray(image)
    if image.ndim != 3:
        raise ValueError(f"generate: image must be (H, W, 3) uint8, got shape {image.shape}")
    cfg = net.cfg
    x = prepare_images(image, cfg.image_size).float().div_(255.0)
    tasks = torch.as_tensor(vocab.encode_task(task, cfg.task_len))[None]
    states = (
        None
        if state is None
        else torch.as_tensor(np.asarray(state, dtype=np.float32).reshape(1, -1))
    )
    with runtime.using_threads(1):  # see the module's docstring
        tokens = [vocab.bos, vocab.rationale if with_rationale else vocab.command]
        memory, mask, cond, heat = net.encode_grounded(x, tasks, states)
        stepper = Stepper(net, memory, mask, cond, torch.tensor([tokens]))
        grounded = None if heat is None else to_pixels(unit_to_pixels(peak_point(heat)).numpy())[0]
        in_command, node, forced = not with_rationale, trie.root, False
        budget = cfg.max_len - trie.depth - 1
        size = cfg.vocab_size
        words = [vocab.tokenizer.token_id(w) for w in vocab.rationale_words]
        rationale_mask = allowed_mask(words + [vocab.command], size)
        command_mask = allowed_mask([vocab.command], size)
        logits = stepper.logits[0]
        while len(tokens) < cfg.max_len:
            if not constrained:
                allowed = None
            elif in_command:
                allowed = trie.mask(node, size)
            elif len(tokens) >= budget:
                allowed, forced = command_mask, True
            else:
                allowed = rationale_mask
            token = _pick(logits, allowed, temperature, generator)
            tokens.append(token)
            if token == vocab.eos and (in_command or not constrained):
                break
            if in_command and constrained:
                node = trie.step(node, token)
            if token == vocab.command and not in_command:
                in_command = True
            logits = stepper.step(torch.tensor([token]))[0]
    marker = tokens.index(vocab.command) if vocab.command in tokens else len(tokens)
    rationale = vocab.text(tokens[2:marker]) if with_rationale else None
    command = vocab.text(tokens[marker + 1 :]) if marker < len(tokens) else ""
    if not in_command:  # free decoding that never wrote <command>: no COMMAND line at all
        return Decoded(
            command="",
            rationale=vocab.text(tokens[2:]),
            text=f"RATIONALE: {vocab.text(tokens[2:])}",
            forced=forced,
            tokens=tokens,
            grounded=grounded,
        )
    return Decoded(
        command=command,
        rationale=rationale,
        text=format_output(command, rationale),
        forced=forced,
        tokens=tokens,
        grounded=grounded,
    )
