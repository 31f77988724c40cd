"""Greedy decoding of the tiny VLM, batched, free or along a template of allowed ids per step.

`greedy` encodes a batch of images and prompts once, then extends ``<bos>`` one token at a time
with the decoder's key/value caches until every row has written ``<eos>`` (or the network's
``max_len``). A ``template`` gives the ids allowed at each step: `point_template` is the
``[x, y]`` of the pixel grammar, so a pointing answer always parses.
"""

from __future__ import annotations

import torch

from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.vlm.model import TinyVLM
from steerlab.vlm.vocab import VLMVocab


def point_template(vocab: VLMVocab) -> list[list[int]]:
    """Allowed ids per step of ``[ x , y ] <eos>``: x and y any coordinate value."""
    coords = list(range(COORD_OFFSET, COORD_OFFSET + NUM_COORDS))
    word = vocab.tokenizer.token_id
    return [[word("[")], coords, [word(",")], coords, [word("]")], [vocab.eos]]


@torch.inference_mode()
def greedy(
    net: TinyVLM,
    vocab: VLMVocab,
    images: torch.Tensor,
    prompts: torch.Tensor,
    template: list[list[int]] | None = None,
    states: torch.Tensor | None = None,
) -> list[list[int]]:
    """Answer ids (``<bos>`` and ``<eos>`` dropped) of images ``(B, 3, S, S)`` float in [0, 1]
    and prompt ids ``(B, Lq)``; ``template``: allowed ids at each step (its length bounds the
    answer)."""
    memory, mask, cond = net.encode(images, prompts, states)
    kv = [layer.memory(memory) for layer in net.layers]
    caches = [{} for _ in net.layers]
    B = len(images)
    tokens = torch.full((B, 1), vocab.bos, dtype=torch.long)
    logits = net.decode(net.embed_tokens(tokens), kv, mask, cond, caches)[:, -1]
    done = torch.zeros(B, dtype=torch.bool)
    steps = len(template) if template is not None else net.cfg.max_len - 1
    for k in range(steps):
        if template is not None:
            allowed = torch.full_like(logits, float("-inf"))
            allowed[:, template[k]] = 0.0
            logits = logits + allowed
        nxt = torch.where(done, 0, logits.argmax(-1))
        tokens = torch.cat([tokens, nxt[:, None]], 1)
        done |= nxt == vocab.eos
        if bool(done.all()) or k == steps - 1:
            break
        x = net.embed_tokens(tokens)[:, -1:]
        logits = net.decode(x, kv, mask, cond, caches)[:, -1]
    out = []
    for row in tokens[:, 1:].tolist():
        row = [t for t in row if t != 0]
        out.append(row[: row.index(vocab.eos)] if vocab.eos in row else row)
    return out
