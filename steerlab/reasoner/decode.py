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

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from steerlab.policy import prepare_images
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.reasoner.model import ReasonerNet
from steerlab.reasoner.text import ReasonerVocab, format_output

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


@dataclass
class Decoded:
    """One decoded reasoner answer: the text (``RATIONALE: …\\nCOMMAND: …``) and its parts."""

    command: str
    rationale: str | None
    text: str
    forced: bool = False
    tokens: list[int] = field(default_factory=list, repr=False)


def _pick(logits: torch.Tensor, allowed: list[int] | None, temperature: float, generator) -> int:
    if allowed is not None:
        masked = torch.full_like(logits, float("-inf"))
        idx = torch.as_tensor(allowed)
        masked[idx] = logits[idx]
        logits = masked
    if generator is None:
        return int(logits.argmax())
    probs = torch.softmax(logits / temperature, -1)
    return int(torch.multinomial(probs, 1, generator=generator))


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
    memory, mask, cond = net.encode(x, tasks, states)
    kv = [layer.memory(memory) for layer in net.layers]
    caches = [{} for _ in net.layers]
    tokens = [vocab.bos, vocab.rationale if with_rationale else vocab.command]
    in_command, node, forced = not with_rationale, trie.root, False
    budget = cfg.max_len - trie.depth - 1
    rationale_ids = [vocab.tokenizer.token_id(w) for w in vocab.rationale_words] + [vocab.command]
    logits = net.decode(net.embed_tokens(torch.tensor([tokens])), kv, mask, cond, caches)[0, -1]
    while len(tokens) < cfg.max_len:
        if not constrained:
            allowed = None
        elif in_command:
            allowed = trie.allowed(node)
        elif len(tokens) >= budget:
            allowed, forced = [vocab.command], True
        else:
            allowed = rationale_ids
        token = _pick(logits, allowed, temperature, generator)
        tokens.append(token)
        if token == vocab.eos and (in_command or not constrained):
            break
        if in_command and constrained:
            node = trie.step(node, token)
        if token == vocab.command and not in_command:
            in_command = True
        ids = torch.tensor([tokens])
        logits = net.decode(net.embed_tokens(ids)[:, -1:], kv, mask, cond, caches)[0, -1]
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
        )
    return Decoded(
        command=command,
        rationale=rationale,
        text=format_output(command, rationale),
        forced=forced,
        tokens=tokens,
    )
