"""The tiny VLM: a causal transformer decoder of text tokens, on an image and a prompt.

Image + text in, text out. The embodied reasoner is this network (`steerlab.reasoner.ReasonerNet`
subclasses it), so fine-tuning starts from the pretrained weights (`TinyVLM.load_pretrained`).
Architecture (`TinyVLMConfig` holds every size):

* **Prompt encoder.** The policy's `CommandEncoder` (token + coordinate embeddings, a small
  transformer) over the prompt: a question, or the reasoner's task text.
* **Image encoder.** The policy's FiLM CNN (`steerlab.policy.model.FiLMTrunk`, modulated by
  the pooled prompt, with CoordConv channels), ending in a ``G x G`` feature map; each cell
  becomes one memory token with a learned 2-D position embedding.
* **Grounding** (``ground``). A 1x1 convolution of the last feature map scores every cell as
  the place the prompt refers to (a heat map, trained on pointing questions); the point at its
  peak (`peak_point`) enters the memory as two coordinate tokens and the condition, so the
  decoder can read a point off the image.
* **Global condition.** The pooled image features and (``use_state``) the normalised
  7-D robot state, projected to one vector added to every decoder input, so the scene
  reaches each token directly and not only through attention.
* **Decoder.** Pre-norm blocks of causal self-attention (with a key/value cache for
  decoding), cross-attention to [image cells, prompt tokens] and an MLP. Coordinate tokens
  also get Fourier features of their value and an x/y role embedding, as in the policy
  (`steerlab.policy.model.CoordinateTokens`).
* **Head.** Logits over the whole vocabulary.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from steerlab.conventions import COORD_MAX, unit_to_pixels
from steerlab.policy.model import (
    CommandEncoder,
    CoordinateTokens,
    FiLMTrunk,
    ModelConfig,
)
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS


@dataclass
class TinyVLMConfig:
    """Sizes of `TinyVLM`.

    vocab_size, max_len: from the vocabulary (max_len = longest target, tokens).
    task_len: prompt tokens kept (the task of a reasoner). image_size: square input side in
    pixels.
    dim, heads: model width and attention heads. task_layers, layers: task-encoder and
    decoder depth. channels, strides: CNN widths (the first a stride-2 5x5 stem) and the
    strides of the 3x3 blocks after it. dropout: on each block's residual branches
    (not inside attention, which would force PyTorch's slow reference kernel on CPU).
    use_state: condition on the 7-D state [x, y, z, roll, pitch, yaw, gripper] too (the
    reasoner does, `steerlab.reasoner.ReasonerNetConfig`; the pretrained VLM sees no robot).
    ground: with the grounding head (`TinyVLM.encode_grounded`).
    """

    vocab_size: int
    max_len: int
    task_len: int = 24
    image_size: int = 64
    dim: int = 128
    heads: int = 4
    task_layers: int = 1
    layers: int = 2
    channels: tuple[int, ...] = (32, 64, 96)
    strides: tuple[int, ...] = (2, 1)
    dropout: float = 0.1
    use_state: bool = False
    ground: bool = True

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        self.strides = tuple(int(s) for s in self.strides)
        if len(self.strides) != len(self.channels) - 1:
            raise ValueError(
                f"{type(self).__name__}: {len(self.channels)} channels need "
                f"{len(self.channels) - 1} strides"
            )
        if self.dim % self.heads:
            raise ValueError(
                f"{type(self).__name__}: dim {self.dim} is not divisible by heads {self.heads}"
            )
        if (
            self.vocab_size <= COORD_OFFSET + NUM_COORDS
            or min(self.max_len, self.task_len) < 1
            or self.image_size < 16
        ):
            raise ValueError(
                f"{type(self).__name__}: bad sizes vocab_size={self.vocab_size} "
                f"max_len={self.max_len} task_len={self.task_len} image_size={self.image_size}"
            )

    @property
    def grid(self) -> int:
        """Side of the image feature map (memory cells per row)."""
        side = math.ceil(self.image_size / 2)
        for s in self.strides:
            side = math.ceil(side / s)
        return side

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"], d["strides"] = list(self.channels), list(self.strides)
        return d


#: the sizes two networks must share for one to start from the other's weights
ARCHITECTURE = (
    "image_size",
    "dim",
    "heads",
    "task_layers",
    "layers",
    "channels",
    "strides",
    "ground",
)
#: the condition's input layer: pooled image features, then the 7-D state (``use_state``)
COND_INPUT = "cond.0.weight"


def _heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    B, T, D = x.shape
    return x.view(B, T, heads, D // heads).transpose(1, 2)


def cell_centres(side: int) -> torch.Tensor:
    """``(side,)`` unit coordinates of the centres of ``side`` cells across the image."""
    return (torch.arange(side, dtype=torch.float32) + 0.5) / side * 2.0 - 1.0


def peak_point(heat: torch.Tensor) -> torch.Tensor:
    """``(B, G, G)`` heat logits -> ``(B, 2)`` unit ``[x, y]``: the softmax-weighted mean of the
    cell centres in the 3 x 3 cells around the highest one (so two candidates far apart are
    never averaged into a point between them)."""
    B, G, _ = heat.shape
    top = heat.flatten(1).argmax(1)
    row, col = top // G, top % G
    rows, cols = torch.arange(G, device=heat.device), torch.arange(G, device=heat.device)
    near = ((rows[None, :, None] - row[:, None, None]).abs() <= 1) & (
        (cols[None, None, :] - col[:, None, None]).abs() <= 1
    )
    weight = torch.softmax(heat.masked_fill(~near, float("-inf")).flatten(1), 1).view(B, G, G)
    centre = cell_centres(G).to(heat.device)
    return torch.stack([(weight.sum(1) * centre).sum(-1), (weight.sum(2) * centre).sum(-1)], -1)


class DecoderBlock(nn.Module):
    """Causal self-attention (optionally cached) -> cross-attention to memory -> MLP, pre-norm."""

    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.qkv, self.self_out = nn.Linear(dim, 3 * dim), nn.Linear(dim, dim)
        self.q, self.kv, self.cross_out = (
            nn.Linear(dim, dim),
            nn.Linear(dim, 2 * dim),
            nn.Linear(dim, dim),
        )
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))
        self.drop = nn.Dropout(dropout)

    def memory(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Cross-attention keys and values ``(B, H, M, D/H)`` of the memory, once per query."""
        k, v = self.kv(memory).chunk(2, dim=-1)
        return _heads(k, self.heads), _heads(v, self.heads)

    def forward(self, x, memory_kv, memory_mask, cache: dict | None = None) -> torch.Tensor:
        """x ``(B, T, D)``; memory_mask ``(B, 1, 1, M)`` bool (True = attend); ``cache`` grows by
        T."""
        q, k, v = (_heads(t, self.heads) for t in self.qkv(self.norm1(x)).chunk(3, dim=-1))
        causal = True
        if cache is not None:
            if "k" in cache:
                if x.shape[1] != 1:
                    raise ValueError("DecoderBlock: a warm cache takes one new token at a time")
                k, v, causal = torch.cat([cache["k"], k], 2), torch.cat([cache["v"], v], 2), False
            cache["k"], cache["v"] = k, v
        h = F.scaled_dot_product_attention(q, k, v, is_causal=causal and x.shape[1] > 1)
        x = x + self.drop(self.self_out(h.transpose(1, 2).flatten(2)))
        q = _heads(self.q(self.norm2(x)), self.heads)
        h = F.scaled_dot_product_attention(q, *memory_kv, attn_mask=memory_mask)
        x = x + self.drop(self.cross_out(h.transpose(1, 2).flatten(2)))
        return x + self.drop(self.mlp(self.norm3(x)))


class TinyVLM(FiLMTrunk, CoordinateTokens):
    """``(images (B,3,S,S) float in [0,1], tasks (B,Lt), tokens (B,T)[, states (B,7)])
    -> logits (B, T, V)``; ``tasks`` are the prompt's ids."""

    def __init__(self, cfg: TinyVLMConfig, fourier: int = 16):
        super().__init__()
        self.cfg = cfg
        d, ch = cfg.dim, cfg.channels
        text_cfg = ModelConfig(
            vocab_size=cfg.vocab_size,
            max_len=cfg.task_len,
            image_size=cfg.image_size,
            text_dim=d,
            text_layers=cfg.task_layers,
            text_heads=cfg.heads,
            dropout=cfg.dropout,
        )
        self.task = CommandEncoder(text_cfg)
        self.init_trunk(ch, cfg.strides, d)
        self.cell = nn.Linear(ch[-1], d)
        self.cell_pos = nn.Parameter(torch.randn(cfg.grid * cfg.grid, d) * 0.02)
        self.kind = nn.Embedding(2, d)  # 0 image cell, 1 task token
        self.register_buffer("state_mean", torch.zeros(7))
        self.register_buffer("state_std", torch.ones(7))
        self.cond = nn.Sequential(
            nn.Linear(ch[-1] + (7 if cfg.use_state else 0), d), nn.GELU(), nn.Linear(d, d)
        )
        self.embed = nn.Embedding(cfg.vocab_size, d, padding_idx=0)
        self.pos = nn.Parameter(torch.randn(cfg.max_len, d) * 0.02)
        self.init_coordinates(d, fourier)
        self.layers = nn.ModuleList(
            DecoderBlock(d, cfg.heads, cfg.dropout) for _ in range(cfg.layers)
        )
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, cfg.vocab_size)
        if cfg.ground:
            self.ground = nn.Conv2d(ch[-1], 1, 1)

    def set_state_stats(self, states) -> None:
        """Store the mean / std of ``(N, 7)`` training states used to normalise the state input."""
        states = torch.as_tensor(states, dtype=torch.float32)
        self.state_mean.copy_(states.mean(0))
        self.state_std.copy_(states.std(0).clamp(min=1e-3))

    def encode(self, images: torch.Tensor, tasks: torch.Tensor, states: torch.Tensor | None = None):
        """Memory ``(B, M, D)``, its mask ``(B, 1, 1, M)`` (True = attend) and the condition
        ``(B, D)``; see `encode_grounded`."""
        return self.encode_grounded(images, tasks, states)[:3]

    def encode_grounded(
        self,
        images: torch.Tensor,
        tasks: torch.Tensor,
        states: torch.Tensor | None = None,
        where: torch.Tensor | None = None,
    ):
        """``(memory, mask, condition, heat)``: memory ``(B, M, D)`` holds the ``G*G`` image
        cells, the ``Lt`` prompt tokens and (``ground``) the x and y of the grounded point, the
        `peak_point` of the ``heat (B, G, G)`` logits (None without ``ground``). A given
        ``where (B, 2)`` in unit coordinates (`steerlab.conventions`; training: the true point,
        NaN rows keep the network's own) feeds the memory in place of the network's point.
        """
        cfg = self.cfg
        self.check_inputs(images, tasks, cfg.task_len, "tasks")
        task_tokens, pooled = self.task(tasks)
        x = self.trunk(images, tasks, pooled, 1, 0.06)[-1]
        cells = self.cell(x.flatten(2).transpose(1, 2)) + self.cell_pos + self.kind.weight[0]
        parts = [cells, task_tokens + self.kind.weight[1]]
        keep = [torch.ones(cells.shape[:2], dtype=torch.bool, device=tasks.device), tasks != 0]
        feats = [x.mean((2, 3))]
        if cfg.use_state:
            if states is None or states.shape != (images.shape[0], 7):
                raise ValueError(
                    "this network conditions on the 7-D state: pass states "
                    f"({images.shape[0]}, 7), got {None if states is None else tuple(states.shape)}"
                )
            feats.append((states - self.state_mean) / self.state_std)
        cond = self.cond(torch.cat(feats, dim=1))
        heat = None
        if cfg.ground:
            heat = self.ground(x)[:, 0]
            found = peak_point(heat)
            used = found if where is None else torch.where(where.isnan(), found, where)
            point = self.point_tokens(used)
            parts.append(point)
            keep.append(torch.ones(point.shape[:2], dtype=torch.bool, device=tasks.device))
            cond = cond + point.sum(1)
        memory, keep = torch.cat(parts, dim=1), torch.cat(keep, dim=1)
        return memory, keep[:, None, None, :], cond, heat

    def point_tokens(self, where: torch.Tensor) -> torch.Tensor:
        """``(B, 2)`` unit coordinates -> ``(B, 2, D)``: embedded as the coordinate tokens of
        its x and y would be (`CoordinateTokens`), at continuous values."""
        value = (unit_to_pixels(where).clamp(0, COORD_MAX) / COORD_MAX)[..., None] * self.freqs
        return self.coord_proj(torch.cat([value.sin(), value.cos()], -1)) + self.role.weight

    def embed_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(B, T)`` ids -> ``(B, T, D)`` input embeddings (positions count from 0)."""
        if tokens.shape[1] > self.cfg.max_len:
            raise ValueError(f"tokens: {tokens.shape[1]} > max_len {self.cfg.max_len}")
        return self.embed(tokens) + self.pos[: tokens.shape[1]] + self.coordinate_embedding(tokens)

    def decode(
        self,
        x: torch.Tensor,
        memory_kv: list,
        memory_mask: torch.Tensor,
        cond: torch.Tensor,
        caches: list | None = None,
    ):
        """Run the decoder blocks on embeddings ``x (B, T, D)`` plus ``cond (B, D)`` -> logits
        ``(B, T, V)``."""
        x = x + cond[:, None]
        for i, layer in enumerate(self.layers):
            x = layer(x, memory_kv[i], memory_mask, None if caches is None else caches[i])
        return self.head(self.norm(x))

    def forward(
        self,
        images: torch.Tensor,
        tasks: torch.Tensor,
        tokens: torch.Tensor,
        states: torch.Tensor | None = None,
    ) -> torch.Tensor:
        return self.forward_grounded(images, tasks, tokens, states)[0]

    def forward_grounded(
        self,
        images: torch.Tensor,
        tasks: torch.Tensor,
        tokens: torch.Tensor,
        states: torch.Tensor | None = None,
        where: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(logits (B, T, V), heat (B, G, G) or None)``; see `encode_grounded`."""
        memory, mask, cond, heat = self.encode_grounded(images, tasks, states, where)
        kv = [layer.memory(memory) for layer in self.layers]
        return self.decode(self.embed_tokens(tokens), kv, mask, cond), heat

    def load_pretrained(self, state: dict[str, torch.Tensor], source: TinyVLMConfig) -> list[str]:
        """Start from the weights ``state`` of a network of config ``source``; returns the names
        of the tensors copied only in part.

        Every size in `ARCHITECTURE` must agree (ValueError naming them otherwise). The rows of
        the vocabulary (``embed``, ``head``: the first ``source.vocab_size`` ids, which a
        vocabulary extended from the source's keeps) and of the position tables (``pos``,
        ``task.pos``) are copied as far as both have them; the rest keep their fresh
        initialisation. Gaining the state input (``use_state``), the condition's state columns
        start at zero, so the network starts out as the source.
        """
        differ = {
            k: (getattr(source, k), getattr(self.cfg, k))
            for k in ARCHITECTURE
            if getattr(source, k) != getattr(self.cfg, k)
        }
        if differ:
            raise ValueError(
                "pretrained weights have another architecture: "
                + ", ".join(f"{k} {a} (expected {b})" for k, (a, b) in differ.items())
            )
        own, partial = self.state_dict(), []
        with torch.no_grad():
            for name, target in own.items():
                value = state[name]
                if value.shape == target.shape:
                    target.copy_(value)
                    continue
                if value.ndim != target.ndim or (
                    value.shape[1:] != target.shape[1:] and name != COND_INPUT
                ):
                    raise ValueError(
                        f"pretrained {name} has shape {tuple(value.shape)}, "
                        f"expected {tuple(target.shape)}"
                    )
                if name == COND_INPUT:  # columns: image features, then (maybe) the state
                    target.zero_()
                    cols = min(value.shape[1], target.shape[1])
                    target[:, :cols] = value[:, :cols]
                else:
                    rows = min(len(value), len(target))
                    target[:rows] = value[:rows]
                partial.append(name)
        return partial
