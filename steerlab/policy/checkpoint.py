"""Policy checkpoints: one atomic ``.pt`` file with weights, model config, tokenizers and history.

The file is a plain dict loadable with ``torch.load(weights_only=True)`` (no pickled
code): ``format_version``, ``kind``, ``model_config``, ``train_config``,
``command_tokenizer``, ``action_tokenizer`` (JSON-able states), ``state_dict``,
``history`` (``{"train": [[step, loss], ...], "val": [[step, loss], ...], "val_metrics":
[[step, {"loss", "xyz_error_mm", "gripper_accuracy"}], ...]}``) and
``info`` (timings, sample counts, versions).

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import torch

from steerlab.io import atomic_write
from steerlab.policy.inference import ARM_DECODING, TEMPERATURE, Policy
from steerlab.policy.model import ModelConfig, SteerablePolicyNet
from steerlab.policy.tokens import ActionTokenizer, CommandTokenizer

FORMAT_VERSION = 3  # 2: the previous action as input; 3: the calibrated camera and `decision_order`
KIND = "steerlab.policy"
_KEYS = (
    "model_config",
    "train_config",
    "command_tokenizer",
    "action_tokenizer",
    "state_dict",
    "history",
    "info",
)


class CheckpointError(ValueError):
    """A checkpoint file is corrupt, of another format version, or does not fit the model."""


def save_checkpoint(
    path: str | os.PathLike,
    model: SteerablePolicyNet,
    command_tokenizer: CommandTokenizer,
    action_tokenizer: ActionTokenizer,
    train_config: dict,
    history: dict,
    info: dict,
) -> Path:
    """Write the checkpoint atomically (temp file beside ``path``, then ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format_version": FORMAT_VERSION,
        "kind": KIND,
        "model_config": model.cfg.to_dict(),
        "train_config": train_config,
        "command_tokenizer": command_tokenizer.state_dict(),
        "action_tokenizer": action_tokenizer.state_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "history": history,
        "info": info,
    }
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The checkpoint dict, checked for kind, version and keys; raises `CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy checkpoint {str(path)!r} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, wrong file type, unpickling refusals
        raise CheckpointError(
            f"policy checkpoint {str(path)!r} is corrupt or not a checkpoint: {exc}"
        ) from exc
    if not isinstance(ckpt, dict) or ckpt.get("kind") != KIND:
        raise CheckpointError(
            f"policy checkpoint {str(path)!r} is not a steerlab policy checkpoint"
        )
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"policy checkpoint {str(path)!r} has format_version {ckpt.get('format_version')!r}; "
            f"this steerlab reads {FORMAT_VERSION} (retrain it with `python -m steerlab.policy.train`)"
        )
    missing = [k for k in _KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"policy checkpoint {str(path)!r} lacks {missing}")
    return ckpt


def load_policy(
    path: str | os.PathLike,
    parse: Callable[[str], object] | None = None,
    device: str | torch.device = "cpu",
    temperature: float = TEMPERATURE,
    arm: str = ARM_DECODING,
) -> Policy:
    """A ready `Policy` from a checkpoint (``temperature``, ``arm`` as `Policy`); names the path and the problem on
    any failure."""
    ckpt = load_checkpoint(path)
    try:
        cfg = ModelConfig(**ckpt["model_config"])
        command_tokenizer = CommandTokenizer.from_state(ckpt["command_tokenizer"])
        action_tokenizer = ActionTokenizer.from_state(ckpt["action_tokenizer"])
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(
            f"policy checkpoint {str(path)!r} has a bad config or tokenizer: {exc}"
        ) from exc
    if cfg.vocab_size != command_tokenizer.vocab_size or cfg.max_len != command_tokenizer.max_len:
        raise CheckpointError(
            f"policy checkpoint {str(path)!r}: model config and command tokenizer disagree"
        )
    model = SteerablePolicyNet(cfg)
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"policy checkpoint {str(path)!r} does not fit its model config: {exc}"
        ) from exc
    return Policy(
        model,
        command_tokenizer,
        action_tokenizer,
        parse=parse,
        device=device,
        temperature=temperature,
        arm=arm,
    )
