"""Reasoner checkpoints: one atomic ``.pt`` file with weights, configs, vocabulary, command templates and history.

Same conventions as policy checkpoints (`steerlab.policy.save_checkpoint`): a plain dict
loadable with ``torch.load(weights_only=True)``, written to a temp file then renamed,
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

from steerlab.io import atomic_write
from steerlab.policy import CheckpointError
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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format_version": FORMAT_VERSION,
        "kind": KIND,
        "net_config": net.cfg.to_dict(),
        "train_config": train_config,
        "vocab": vocab.state_dict(),
        "templates": templates.to(torch.int16),
        "with_rationale": bool(with_rationale),
        "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        "history": history,
        "info": info,
    }
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_reasoner_checkpoint(path: str | os.PathLike) -> tuple[dict, ReasonerNet, ReasonerVocab]:
    """``(checkpoint dict, network in eval mode, vocabulary)``; raises `CheckpointError` or FileNotFoundError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"reasoner checkpoint {str(path)!r} does not exist "
            f"(train one with `python -m steerlab.reasoner.train`)"
        )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, wrong file type, unpickling refusals
        raise CheckpointError(
            f"reasoner checkpoint {str(path)!r} is corrupt or not a checkpoint: {exc}"
        ) from exc
    if not isinstance(ckpt, dict) or ckpt.get("kind") != KIND:
        raise CheckpointError(
            f"reasoner checkpoint {str(path)!r} is not a steerlab reasoner checkpoint "
            f"(kind {ckpt.get('kind') if isinstance(ckpt, dict) else None!r})"
        )
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"reasoner checkpoint {str(path)!r} has format_version {ckpt.get('format_version')!r}; "
            f"this steerlab reads {FORMAT_VERSION} (retrain it with `python -m steerlab.reasoner.train`)"
        )
    missing = [k for k in _KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"reasoner checkpoint {str(path)!r} lacks {missing}")
    try:
        cfg = ReasonerNetConfig(**ckpt["net_config"])
        vocab = ReasonerVocab.from_state(ckpt["vocab"])
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(
            f"reasoner checkpoint {str(path)!r} has a bad config or vocabulary: {exc}"
        ) from exc
    if cfg.vocab_size != vocab.size or cfg.max_len != vocab.max_len:
        raise CheckpointError(
            f"reasoner checkpoint {str(path)!r}: network config and vocabulary disagree"
        )
    net = ReasonerNet(cfg)
    try:
        net.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"reasoner checkpoint {str(path)!r} does not fit its network config: {exc}"
        ) from exc
    return ckpt, net.eval(), vocab
