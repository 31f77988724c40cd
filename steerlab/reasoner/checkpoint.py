"""Reasoner checkpoints: one atomic ``.pt`` file with weights, configs, vocabulary, templates.

The same file as policy checkpoints (`steerlab.policy.trainer.write_checkpoint`): a plain
dict loadable with ``torch.load(weights_only=True)``, written to a temp file then renamed,
and `CheckpointError` naming the path and the problem for a missing, corrupt, foreign
or other-version file. Keys: ``format_version``, ``kind``, ``net_config``,
``train_config``, ``vocab`` (JSON-able state), ``templates`` (``(K, L)`` int16 command
templates for the constrained decoder, see `steerlab.reasoner.decode`),
``with_rationale``, ``state_dict``, ``history``, ``info``.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from steerlab.policy import trainer
from steerlab.reasoner.model import ReasonerNet, ReasonerNetConfig
from steerlab.reasoner.text import ReasonerVocab

FORMAT_VERSION = 1
KIND = "steerlab.reasoner"
_KEYS = (
    "net_config",
    "train_config",
    "vocab",
    "templates",
    "with_rationale",
    "state_dict",
    "history",
    "info",
)


def save_reasoner(
    path: str | os.PathLike,
    net: ReasonerNet,
    vocab: ReasonerVocab,
    templates: torch.Tensor,
    with_rationale: bool,
    train_config: dict,
    history: dict,
    info: dict,
) -> Path:
    """Write a reasoner checkpoint atomically; returns its path."""
    payload = {
        "net_config": net.cfg.to_dict(),
        "train_config": train_config,
        "vocab": vocab.state_dict(),
        "templates": templates.to(torch.int16),
        "with_rationale": bool(with_rationale),
        "state_dict": trainer.cpu_state(net),
        "history": history,
        "info": info,
    }
    return trainer.write_checkpoint(path, KIND, FORMAT_VERSION, payload)


def load_reasoner_checkpoint(path: str | os.PathLike) -> tuple[dict, ReasonerNet, ReasonerVocab]:
    """``(checkpoint dict, network in eval mode, vocabulary)``; raises `CheckpointError` or
    FileNotFoundError."""
    ckpt = trainer.read_checkpoint(
        path, KIND, FORMAT_VERSION, _KEYS, "reasoner", "steerlab train-reasoner"
    )
    with trainer.checkpoint_part("reasoner", path, "has a bad config or vocabulary"):
        cfg = ReasonerNetConfig(**ckpt["net_config"])
        vocab = ReasonerVocab.from_state(ckpt["vocab"])
        if (cfg.vocab_size, cfg.max_len) != (vocab.size, vocab.max_len):
            raise ValueError("network config and vocabulary disagree")
    net = trainer.load_weights(ReasonerNet(cfg), ckpt, "reasoner", path, "network config")
    return ckpt, net.eval(), vocab
