"""Training the embodied reasoner (or its non-reasoning ablation) with next-token loss.

``train_reasoner(ReasonerConfig(...))`` reads a labelled dataset folder, holds out whole
episodes for validation, trains `ReasonerNet` on ``<bos> <rationale> … <command> …
<eos>`` targets (one pool command drawn per frame per draw) and writes one checkpoint
(`steerlab.reasoner.save_reasoner`); the command line is `steerlab.reasoner.train`. Coordinate tokens are trained against a Gaussian
over neighbouring values (``coord_sigma``), so a near miss costs less than a far one.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from steerlab.data import load_episodes
from steerlab.policy import Augment, load_labels, split_episodes
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.reasoner.checkpoint import save_reasoner
from steerlab.reasoner.data import ReasonerDataset, collect_reasoner_frames
from steerlab.reasoner.decode import command_templates
from steerlab.reasoner.model import ReasonerNet, ReasonerNetConfig
from steerlab.reasoner.text import ReasonerVocab


@dataclass
class ReasonerConfig:
    """Everything a reasoner training run depends on; stored in the checkpoint.

    data: dataset folder with ``episode_*.npz`` and ``labels.json`` (with rationales).
    out: checkpoint path to write.
    with_rationale: train on ``RATIONALE + COMMAND`` (False: the non-reasoning ablation).
    steps, batch_size: optimiser steps and frames per step.
    lr, weight_decay, warmup_steps, final_lr_fraction, grad_clip: AdamW with linear
        warm-up then cosine decay to ``lr * final_lr_fraction``; max grad norm.
    coord_sigma: width (in coordinate values, of 256) of the soft target of a coordinate token.
    seed: seeds the split, initialisation, command draws and colour jitter.
    val_fraction: share of episodes held out; val_every: steps between validation passes
        (one always runs at the end); val_frames: at most this many frames per pass.
    log_every: steps between training-loss records. image_size: network input side.
    net: `ReasonerNetConfig` overrides. augment: `steerlab.policy.Augment` overrides
        (no crop by default: a crop would move the objects away from their coordinates);
        ``None`` turns it off.
    only_successful: train on successful demonstrations only.
    max_episodes: use at most this many episodes (first by name), for quick runs.
    num_threads: torch CPU threads (None: torch's default). progress: show a tqdm bar.
    """

    data: str
    out: str
    with_rationale: bool = True
    steps: int = 600
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 60
    final_lr_fraction: float = 0.1
    grad_clip: float = 1.0
    coord_sigma: float = 3.0
    seed: int = 0
    val_fraction: float = 0.1
    val_every: int = 300
    val_frames: int = 512
    log_every: int = 10
    image_size: int = 64
    net: dict = field(default_factory=dict)
    augment: dict | None = field(default_factory=lambda: {"crop_scale": 1.0})
    only_successful: bool = True
    max_episodes: int | None = None
    num_threads: int | None = None
    progress: bool = True

    def __post_init__(self):
        for name in ("steps", "batch_size", "val_every", "val_frames", "log_every"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(
                    f"ReasonerConfig.{name} must be a positive int, got {getattr(self, name)!r}"
                )
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(
                f"ReasonerConfig.val_fraction must lie in [0, 1), got {self.val_fraction}"
            )
        if self.coord_sigma < 0:
            raise ValueError(f"ReasonerConfig.coord_sigma must be >= 0, got {self.coord_sigma}")


def token_loss(logits: torch.Tensor, targets: torch.Tensor, coord_sigma: float) -> torch.Tensor:
    """Mean next-token loss of ``(B, T, V)`` logits (predicting ``targets[:, 1:]``) over non-pad targets.

    Word targets are one-hot; a coordinate target ``v`` is a Gaussian over values
    ``0..255`` centred on ``v`` with width ``coord_sigma`` (0: one-hot).
    """
    logp = F.log_softmax(logits[:, :-1].float(), -1)
    target = targets[:, 1:]
    keep = target != 0
    nll = -logp.gather(-1, target[..., None])[..., 0]
    is_coord = (target >= COORD_OFFSET) & (target < COORD_OFFSET + NUM_COORDS)
    if coord_sigma > 0 and is_coord.any():
        value = (target[is_coord] - COORD_OFFSET).float()
        grid = torch.arange(NUM_COORDS, dtype=torch.float32)
        soft = torch.softmax(-0.5 * ((grid - value[:, None]) / coord_sigma) ** 2, -1)
        nll[is_coord] = -(soft * logp[is_coord][:, COORD_OFFSET : COORD_OFFSET + NUM_COORDS]).sum(
            -1
        )
    return (nll * keep).sum() / keep.sum().clamp(min=1)


def _lr_factor(step: int, cfg: ReasonerConfig) -> float:
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.final_lr_fraction + (1 - cfg.final_lr_fraction) * 0.5 * (
        1 + math.cos(math.pi * min(t, 1.0))
    )


def _validate(net: ReasonerNet, val_set: ReasonerDataset, cfg: ReasonerConfig) -> float:
    val_set.generator.manual_seed(cfg.seed)  # same command draws at every pass
    net.eval()
    total, count = 0.0, 0
    indices = list(range(min(len(val_set), cfg.val_frames)))
    with torch.no_grad():
        for start in range(0, len(indices), 128):
            b = val_set.batch(indices[start : start + 128])
            logits = net(b["images"], b["tasks"], b["targets"], b["states"])
            total += token_loss(logits, b["targets"], cfg.coord_sigma).item() * len(b["targets"])
            count += len(b["targets"])
    net.train()
    return total / max(count, 1)


def train_reasoner(config: ReasonerConfig) -> Path:
    """Train per ``config``; returns the checkpoint path."""
    cfg = config
    started = time.perf_counter()
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    episodes = load_episodes(cfg.data)
    labels = load_labels(cfg.data)
    episodes = [
        ep
        for ep in episodes
        if ep.name in labels and (ep.meta["success"]["success"] or not cfg.only_successful)
    ]
    episodes = episodes[: cfg.max_episodes]
    if len(episodes) < 1:
        raise ValueError(
            f"dataset {cfg.data!r} has no usable labelled episodes (only_successful={cfg.only_successful})"
        )
    train_idx, val_idx = split_episodes([ep.name for ep in episodes], cfg.val_fraction, cfg.seed)
    train_frames = collect_reasoner_frames([episodes[i] for i in train_idx], labels, cfg.image_size)
    val_frames = (
        collect_reasoner_frames([episodes[i] for i in val_idx], labels, cfg.image_size)
        if val_idx
        else None
    )
    commands = train_frames.commands() + (val_frames.commands() if val_frames else [])
    rationales = train_frames.rationales + (val_frames.rationales if val_frames else [])
    vocab = ReasonerVocab.from_texts(train_frames.commands(), train_frames.rationales)
    vocab = ReasonerVocab(
        vocab.command_words,
        vocab.rationale_words,
        ReasonerVocab.from_texts(commands, rationales).max_len,
    )
    templates = command_templates(train_frames.commands(), vocab)
    task_len = max(len(vocab.ids(t)) for t in train_frames.tasks) + 4

    torch.manual_seed(cfg.seed)
    net = ReasonerNet(
        ReasonerNetConfig(
            vocab_size=vocab.size,
            max_len=vocab.max_len,
            task_len=task_len,
            image_size=cfg.image_size,
            **cfg.net,
        )
    )
    net.set_state_stats(train_frames.states)
    augment = None if cfg.augment is None else Augment(**cfg.augment)
    train_set = ReasonerDataset(
        train_frames, vocab, task_len, cfg.seed + 7919, cfg.with_rationale, augment
    )
    val_set = (
        ReasonerDataset(val_frames, vocab, task_len, cfg.seed, cfg.with_rationale)
        if val_frames
        else None
    )
    if len(train_set) < cfg.batch_size:
        raise ValueError(
            f"dataset {cfg.data!r}: {len(train_set)} training frames is fewer than one batch of {cfg.batch_size}"
        )
    optimizer = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: _lr_factor(s, cfg))
    order_rng = np.random.default_rng(cfg.seed)
    history: dict[str, list] = {"train": [], "val": []}
    bar = tqdm(
        total=cfg.steps,
        desc="reasoner" if cfg.with_rationale else "no-reasoning",
        disable=not cfg.progress,
    )
    order, cursor, window, window_n = order_rng.permutation(len(train_set)), 0, 0.0, 0
    train_started = time.perf_counter()
    net.train()
    for step in range(1, cfg.steps + 1):
        if cursor + cfg.batch_size > len(order):
            order, cursor = order_rng.permutation(len(train_set)), 0
        b = train_set.batch(order[cursor : cursor + cfg.batch_size])
        cursor += cfg.batch_size
        loss = token_loss(
            net(b["images"], b["tasks"], b["targets"], b["states"]), b["targets"], cfg.coord_sigma
        )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
        optimizer.step()
        scheduler.step()
        window, window_n = window + loss.item(), window_n + 1
        if step == 1 or step % cfg.log_every == 0 or step == cfg.steps:
            history["train"].append([step, window / window_n])
            bar.set_postfix(loss=f"{window / window_n:.3f}")
            window, window_n = 0.0, 0
        if val_set is not None and (step % cfg.val_every == 0 or step == cfg.steps):
            history["val"].append([step, _validate(net, val_set, cfg)])
        bar.update(1)
    bar.close()
    train_seconds = time.perf_counter() - train_started
    info = {
        "train_frames": len(train_set),
        "val_frames": len(val_set) if val_set else 0,
        "train_episodes": [episodes[i].name for i in train_idx],
        "val_episodes": [episodes[i].name for i in val_idx],
        "dropped_commands": train_frames.dropped + (val_frames.dropped if val_frames else 0),
        "templates": len(templates),
        "train_seconds": train_seconds,
        "total_seconds": time.perf_counter() - started,
        "threads": torch.get_num_threads(),
        "num_parameters": net.num_parameters(),
        "torch": str(torch.__version__),
        "python": platform.python_version(),
    }
    return save_reasoner(
        cfg.out, net, vocab, templates, cfg.with_rationale, asdict(cfg), history, info
    )
