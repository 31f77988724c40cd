"""Greedy decoding of the tiny VLM, batched, free or along a template of allowed ids per step;
`Stepper`, the one-token-at-a-time decoder under it and under the reasoner's decoder.

`greedy` encodes a batch of images and prompts once, then extends ``<bos>`` one token at a time
until every row has written ``<eos>`` (or the network's ``max_len``). A ``template`` gives the
ids allowed at each step: `point_template` is the ``[x, y]`` of the pixel grammar, so a pointing
answer always parses. A batch of one decodes on one torch thread, as the reasoner's answers do
(`steerlab.reasoner.decode`): its operations are too small to share, and beside another busy
program two threads wait on each other at every one.
"""

from __future__ import annotations

from contextlib import nullcontext

import torch
import torch.nn.functional as F

from steerlab import runtime
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.vlm.model import TinyVLM
from steerlab.vlm.vocab import VLMVocab


def point_template(vocab: VLMVocab) -> list[list[int]]:
    """Allowed ids per step of ``[ x , y ] <eos>``: x and y any coordinate value."""
    coords = list(range(COORD_OFFSET, COORD_OFFSET + NUM_COORDS))
    word = vocab.tokenizer.token_id
    return [[word("[")], coords, [word(",")], coords, [word("]")], [vocab.eos]]


def _norm(m: torch.nn.LayerNorm) -> tuple:
    """The arguments after the input of ``F.layer_norm``, as ``m`` calls it."""
    return m.normalized_shape, m.weight, m.bias, m.eps


def _linear(m: torch.nn.Linear) -> tuple:
    """``(bias, weight.T)``: ``torch.addmm(bias, x, weight.T)`` is what ``m`` computes for a
    contiguous ``(B, D)`` or ``(B, 1, D)`` ``x``."""
    return m.bias, m.weight.t()


class Stepper:
    """A `TinyVLM` (in eval mode) decoding one token at a time after one encoding.

    The same arithmetic as `TinyVLM.decode` on `TinyVLM.embed_tokens` of the whole prefix with
    `DecoderBlock` caches, so the same logits bit for bit (tests/test_vlm_decode.py), at a
    fraction of the cost at batch 1, where per-call overhead outweighs the arithmetic: the
    memory's keys and values and the float form of its mask are made once, the self-attention
    keys and values go into preallocated ``max_len`` buffers, a new word is embedded alone,
    and the blocks run as the kernels their modules call, on parameters looked up once (no
    module calls, no dropout).

    memory ``(B, M, D)``, mask ``(B, 1, 1, M)`` bool and cond ``(B, D)``: `TinyVLM.encode`'s;
    prefix ``(B, T)`` ids, run in one pass. ``logits`` ``(B, V)``: the next token's, updated by
    `step`.
    """

    def __init__(self, net: TinyVLM, memory, mask, cond, prefix: torch.Tensor):
        if net.training:
            raise ValueError("Stepper: the network must be in eval mode (net.eval())")
        self.net, self.cond = net, cond
        self.kv = [layer.memory(memory) for layer in net.layers]
        self.mask = torch.where(mask, 0.0, float("-inf")).to(memory.dtype)
        caches = [{} for _ in net.layers]
        self.logits = net.decode(net.embed_tokens(prefix), self.kv, mask, cond, caches)[:, -1]
        T = prefix.shape[1]
        self.keys, self.values = [], []
        for cache in caches:
            for buffers, part in ((self.keys, cache["k"]), (self.values, cache["v"])):
                buffer = part.new_empty(*part.shape[:2], net.cfg.max_len, part.shape[3])
                buffer[:, :, :T] = part
                buffers.append(buffer)
        self.tokens = prefix
        self.blocks = [
            (b.heads, _norm(b.norm1), _linear(b.qkv), _linear(b.self_out), _norm(b.norm2))
            + (_linear(b.q), _linear(b.cross_out), _norm(b.norm3), _linear(b.mlp[0]))
            + (_linear(b.mlp[2]),)
            for b in net.layers
        ]
        self.out = _norm(net.norm), _linear(net.head)

    @property
    def length(self) -> int:
        """Tokens decoded so far, the prefix included."""
        return self.tokens.shape[1]

    def _embed(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(B,)`` ids at position ``length`` -> ``(B, D)``, as `TinyVLM.embed_tokens` of the
        whole sequence embeds them. The coordinate embedding (zero but on coordinates; its
        x / y role counts the coordinates before) is made only for a step that has a
        coordinate, and then of the whole sequence: a linear layer's last bits depend on how
        many rows it is given."""
        net, T = self.net, self.length
        x = net.embed(tokens) + net.pos[T]
        if ((tokens >= COORD_OFFSET) & (tokens < COORD_OFFSET + NUM_COORDS)).any():
            whole = torch.cat([self.tokens, tokens[:, None]], 1)
            x = x + net.coordinate_embedding(whole)[:, -1]
        return x

    def _block(self, i: int, x: torch.Tensor) -> torch.Tensor:
        """`DecoderBlock.forward` of one new token ``x (B, D)`` on a warm cache, in eval."""
        heads, norm1, qkv, self_out, norm2, q_in, cross_out, norm3, up, down = self.blocks[i]
        B, D = x.shape
        split = lambda t: t.view(B, 1, heads, D // heads).transpose(1, 2)  # noqa: E731
        merge = lambda h: h.transpose(1, 2).reshape(B, D)  # noqa: E731
        mixed = torch.addmm(qkv[0], F.layer_norm(x, *norm1), qkv[1])
        q, k, v = (split(t) for t in mixed.chunk(3, dim=-1))
        T = self.length
        self.keys[i][:, :, T : T + 1], self.values[i][:, :, T : T + 1] = k, v
        h = F.scaled_dot_product_attention(
            q, self.keys[i][:, :, : T + 1], self.values[i][:, :, : T + 1]
        )
        x = x + torch.addmm(self_out[0], merge(h), self_out[1])
        q = split(torch.addmm(q_in[0], F.layer_norm(x, *norm2), q_in[1]))
        h = F.scaled_dot_product_attention(q, *self.kv[i], attn_mask=self.mask)
        x = x + torch.addmm(cross_out[0], merge(h), cross_out[1])
        hidden = F.gelu(torch.addmm(up[0], F.layer_norm(x, *norm3), up[1]))
        return x + torch.addmm(down[0], hidden, down[1])

    def step(self, tokens: torch.Tensor) -> torch.Tensor:
        """Append ``(B,)`` ids; returns (and keeps in ``logits``) the next token's ``(B, V)``."""
        net = self.net
        if self.length >= net.cfg.max_len:
            raise ValueError(f"Stepper: the sequence is full (max_len {net.cfg.max_len})")
        x = self._embed(tokens) + self.cond
        for i in range(len(net.layers)):
            x = self._block(i, x)
        self.tokens = torch.cat([self.tokens, tokens[:, None]], 1)
        (norm, (bias, weight)) = self.out
        self.logits = torch.addmm(bias, F.layer_norm(x, *norm), weight)
        return self.logits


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
    B = len(images)
    with runtime.using_threads(1) if B == 1 else nullcontext():  # see the module's docstring
        return _greedy(net, vocab, images, prompts, template, states)


def _greedy(net, vocab, images, prompts, template, states) -> list[list[int]]:
    B = len(images)
    tokens = torch.full((B, 1), vocab.bos, dtype=torch.long)
    stepper = Stepper(net, *net.encode(images, prompts, states), tokens)
    logits = stepper.logits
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
        logits = stepper.step(nxt)
    out = []
    for row in tokens[:, 1:].tolist():
        row = [t for t in row if t != 0]
        out.append(row[: row.index(vocab.eos)] if vocab.eos in row else row)
    return out
