"""VLM checkpoints: one atomic ``.pt`` file with weights, network config, vocabulary and corpus.

The trainer core's file (`steerlab.policy.trainer.write_checkpoint`): a plain dict loadable with
``torch.load(weights_only=True)``, written to a temp file then renamed; `CheckpointError` names
the path and the problem for a missing, corrupt, foreign (a policy's, a reasoner's) or
other-version file. Keys: ``format_version``, ``kind``, ``net_config``, ``vocab`` (JSON-able
state), ``corpus`` (what the VLM was pretrained on: scenes, seeds, render and input sides),
``train_config``, ``state_dict``, ``history``, ``info``.
"""

from __future__ import annotations

import os
from pathlib import Path

from steerlab.policy import trainer
from steerlab.vlm.model import TinyVLM, TinyVLMConfig
from steerlab.vlm.vocab import VLMVocab

FORMAT_VERSION = 1
KIND = "steerlab.vlm"
COMMAND = "steerlab pretrain-vlm"
_KEYS = ("net_config", "vocab", "corpus", "train_config", "state_dict", "history", "info")


def save_vlm(
    path: str | os.PathLike,
    net: TinyVLM,
    vocab: VLMVocab,
    corpus: dict,
    train_config: dict,
    history: dict,
    info: dict,
) -> Path:
    """Write a VLM checkpoint atomically; returns its path."""
    payload = {
        "net_config": net.cfg.to_dict(),
        "vocab": vocab.state_dict(),
        "corpus": corpus,
        "train_config": train_config,
        "state_dict": trainer.cpu_state(net),
        "history": history,
        "info": info,
    }
    return trainer.write_checkpoint(path, KIND, FORMAT_VERSION, payload)


def load_vlm_checkpoint(path: str | os.PathLike) -> tuple[dict, TinyVLM, VLMVocab]:
    """``(checkpoint dict, network in eval mode, vocabulary)``; raises `CheckpointError` or
    FileNotFoundError."""
    ckpt = trainer.read_checkpoint(path, KIND, FORMAT_VERSION, _KEYS, "vlm", COMMAND)
    with trainer.checkpoint_part("vlm", path, "has a bad config or vocabulary"):
        cfg = TinyVLMConfig(**ckpt["net_config"])
        vocab = VLMVocab.from_state(ckpt["vocab"])
        if (cfg.vocab_size, cfg.max_len) != (vocab.size, vocab.max_len):
            raise ValueError("network config and vocabulary disagree")
    net = trainer.load_weights(TinyVLM(cfg), ckpt, "vlm", path, "network config")
    return ckpt, net.eval(), vocab
