"""Training the embodied reasoner (or its non-reasoning ablation) with next-token loss.

``train_reasoner(ReasonerConfig(...))`` reads a labelled dataset folder, holds out whole
episodes for validation, trains `ReasonerNet` on ``<bos> <rationale> … <command> …
<eos>`` targets (one pool command drawn per frame per draw) and writes one checkpoint
(`steerlab.reasoner.save_reasoner`); the loop and schedule are `steerlab.policy.trainer`'s,
the command line is ``steerlab train-reasoner``. Coordinate tokens are trained against a
Gaussian over neighbouring values (``coord_sigma``), so a near miss costs less than a far one.
With ``init`` the reasoner is the pretrained tiny VLM fine-tuned (`steerlab.vlm`): its
vocabulary extended by the words only the robot data has, its weights loaded
(`steerlab.vlm.TinyVLM.load_pretrained`); without, it starts from scratch.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from steerlab.data import load_episodes
from steerlab.io import file_digest
from steerlab.policy import Augment, load_labels, trainer
from steerlab.reasoner.checkpoint import save_reasoner
from steerlab.reasoner.data import ReasonerDataset, collect_reasoner_frames
from steerlab.reasoner.decode import command_templates
from steerlab.reasoner.model import ReasonerNet, ReasonerNetConfig
from steerlab.reasoner.text import ReasonerVocab
from steerlab.vlm.checkpoint import load_vlm_checkpoint
from steerlab.vlm.model import ARCHITECTURE, TinyVLM
from steerlab.vlm.training import token_loss
from steerlab.vlm.vocab import VLMVocab


@dataclass
class ReasonerConfig(trainer.RunConfig):
    """Everything a reasoner training run depends on; stored in the checkpoint.

    The `steerlab.policy.trainer.RunConfig` fields (data, out, steps, batch_size, lr, ...;
    defaults below), and:

    data: as there; ``labels.json`` must hold rationales.
    augment: as there, with no crop by default: a crop would move the objects away from their
        coordinates.
    with_rationale: train on ``RATIONALE + COMMAND`` (False: the non-reasoning ablation).
    coord_sigma: width (in coordinate values, of 256) of the soft target of a coordinate token.
    net: `ReasonerNetConfig` overrides (with ``init``, only those that keep the VLM's
        architecture: dropout, use_state).
    init: a VLM checkpoint (`steerlab pretrain-vlm`) to fine-tune; None: from scratch.
    num_threads: as there; None: `steerlab.policy.trainer.set_threads` picks (the idle CPUs).
    """

    steps: int = 600
    batch_size: int = 32
    lr: float = 1e-3
    warmup_steps: int = 60
    val_every: int = 300
    val_frames: int = 512
    augment: dict | None = field(default_factory=lambda: {"crop_scale": 1.0})
    with_rationale: bool = True
    coord_sigma: float = 3.0
    net: dict = field(default_factory=dict)
    init: str | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.coord_sigma < 0:
            raise ValueError(f"ReasonerConfig.coord_sigma must be >= 0, got {self.coord_sigma}")


def _validate(net: ReasonerNet, val_set: ReasonerDataset, cfg: ReasonerConfig) -> float:
    def measure(indices: list[int]) -> list[float]:
        b = val_set.batch(indices)
        logits = net(b["images"], b["tasks"], b["targets"], b["states"])
        n = len(b["targets"])
        return [token_loss(logits, b["targets"], cfg.coord_sigma).item() * n, n]

    total, count = trainer.validation_sums(net, val_set, cfg, measure, 2, 128)
    return float(total / max(count, 1))


def _batches(train_set: ReasonerDataset, cfg: ReasonerConfig) -> Iterator[dict]:
    """Batches of ``cfg.batch_size`` frames, each pass over the frames in a fresh seeded order."""
    order_rng = np.random.default_rng(cfg.seed)
    while True:
        order = order_rng.permutation(len(train_set))
        for start in range(0, len(order) - cfg.batch_size + 1, cfg.batch_size):
            yield train_set.batch(order[start : start + cfg.batch_size])


def _pretrained(cfg: ReasonerConfig) -> tuple[TinyVLM, VLMVocab] | None:
    """The VLM of ``cfg.init`` and its vocabulary (None without), checked against ``cfg``;
    raises `CheckpointError` for a file that is not a VLM checkpoint of this version, ValueError
    for a config the VLM's architecture does not allow."""
    if cfg.init is None:
        return None
    _, vlm, vocab = load_vlm_checkpoint(cfg.init)
    given = {
        k: v for k, v in {"image_size": cfg.image_size, **cfg.net}.items() if k in ARCHITECTURE
    }
    wanted = type(vlm.cfg)(**{**vlm.cfg.to_dict(), **given})  # lists read as the config does
    clash = {k: getattr(wanted, k) for k in given if getattr(wanted, k) != getattr(vlm.cfg, k)}
    if clash:
        raise ValueError(
            f"ReasonerConfig: the VLM {cfg.init!r} fixes the architecture: "
            + ", ".join(f"{k} must be {getattr(vlm.cfg, k)!r}, got {v!r}" for k, v in clash.items())
        )
    return vlm, vocab


def train_reasoner(config: ReasonerConfig) -> Path:
    """Train per ``config``; returns the checkpoint path."""
    cfg = config
    started = time.perf_counter()
    trainer.set_threads(cfg.num_threads)
    pretrained = _pretrained(cfg)  # before the data: a bad --init fails at once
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
            f"dataset {cfg.data!r} has no usable labelled episodes "
            f"(only_successful={cfg.only_successful})"
        )
    train_idx, val_idx = trainer.split_episodes(
        [ep.name for ep in episodes], cfg.val_fraction, cfg.seed
    )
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
        () if pretrained is None else pretrained[1].words,
    )
    templates = command_templates(train_frames.commands(), vocab)
    task_len = max(len(vocab.ids(t)) for t in train_frames.tasks) + 4

    torch.manual_seed(cfg.seed)
    arch = {} if pretrained is None else pretrained[0].cfg.to_dict()
    arch = {k: v for k, v in arch.items() if k in ARCHITECTURE and k != "image_size"}
    net = ReasonerNet(
        ReasonerNetConfig(
            vocab_size=vocab.size,
            max_len=vocab.max_len,
            task_len=task_len,
            image_size=cfg.image_size,
            **{**arch, **cfg.net},
        )
    )
    if pretrained is not None:
        net.load_pretrained(pretrained[0].state_dict(), pretrained[0].cfg)
    net.set_state_stats(train_frames.states)
    augment = None if cfg.augment is None else Augment(**cfg.augment)
    train_set = ReasonerDataset(
        train_frames, vocab, task_len, trainer.train_seed(cfg.seed), cfg.with_rationale, augment
    )
    val_set = (
        ReasonerDataset(val_frames, vocab, task_len, cfg.seed, cfg.with_rationale)
        if val_frames
        else None
    )
    trainer.check_batch(cfg, len(train_set))
    history, train_seconds = trainer.fit(
        cfg,
        net,
        lambda b: token_loss(
            net(b["images"], b["tasks"], b["targets"], b["states"]), b["targets"], cfg.coord_sigma
        ),
        _batches(train_set, cfg),
        None if val_set is None else lambda step: _validate(net, val_set, cfg),
        desc="reasoner" if cfg.with_rationale else "no-reasoning",
    )
    info = trainer.run_info(
        net,
        started,
        train_seconds,
        train_frames=len(train_set),
        val_frames=len(val_set) if val_set else 0,
        train_episodes=[episodes[i].name for i in train_idx],
        val_episodes=[episodes[i].name for i in val_idx],
        dropped_commands=train_frames.dropped + (val_frames.dropped if val_frames else 0),
        templates=len(templates),
        threads=torch.get_num_threads(),
        init=None if cfg.init is None else {"path": cfg.init, "digest": file_digest(cfg.init)},
    )
    return save_reasoner(
        cfg.out, net, vocab, templates, cfg.with_rationale, asdict(cfg), history, info
    )
