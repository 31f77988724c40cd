"""Policy checkpoints: one atomic ``.pt`` file with weights, model config, tokenizers, history.

The file is a plain dict loadable with ``torch.load(weights_only=True)`` (no pickled
code): ``format_version``, ``kind``, ``model_config``, ``train_config``,
``command_tokenizer``, ``action_tokenizer`` (JSON-able states), ``state_dict``,
``history`` (``{"train": [[step, loss], ...], "val": [[step, loss], ...], "val_metrics":
[[step, {"loss", "xyz_error_mm", "gripper_accuracy", "point_error_px"(,
"grasp_axis_error_deg")}], ...]}``) and
``info`` (timings, sample counts, versions). File handling and errors:
`steerlab.policy.trainer`, shared with the reasoner's checkpoints.

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import torch

from steerlab.policy import trainer
from steerlab.policy.inference import ARM_DECODING, GROUND_POINTS, TEMPERATURE, Policy
from steerlab.policy.model import ModelConfig, SteerablePolicyNet
from steerlab.policy.tokens import ActionTokenizer, CommandTokenizer

FORMAT_VERSION = 3  # 2: the previous action as input; 3: the calibrated camera and `decision_order`
KIND = "steerlab.policy"
#: `ModelConfig` fields newer than the format: a checkpoint written before one was added has not
#: got it, and its network is the one without
WITHOUT_LATER = {"use_grasp_axis": False}
_KEYS = (
    "model_config",
    "train_config",
    "command_tokenizer",
    "action_tokenizer",
    "state_dict",
    "history",
    "info",
)


def save_checkpoint(
    path: str | os.PathLike,
    model: SteerablePolicyNet,
    command_tokenizer: CommandTokenizer,
    action_tokenizer: ActionTokenizer,
    train_config: dict,
    history: dict,
    info: dict,
) -> Path:
    """Write the checkpoint atomically (`steerlab.policy.trainer.write_checkpoint`)."""
    payload = {
        "model_config": model.cfg.to_dict(),
        "train_config": train_config,
        "command_tokenizer": command_tokenizer.state_dict(),
        "action_tokenizer": action_tokenizer.state_dict(),
        "state_dict": trainer.cpu_state(model),
        "history": history,
        "info": info,
    }
    return trainer.write_checkpoint(path, KIND, FORMAT_VERSION, payload)


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The checkpoint dict, checked for kind, version and keys; raises `CheckpointError`."""
    return trainer.read_checkpoint(path, KIND, FORMAT_VERSION, _KEYS, "policy", "steerlab train")


def load_policy(
    path: str | os.PathLike,
    parse: Callable[[str], object] | None = None,
    device: str | torch.device = "cpu",
    temperature: float = TEMPERATURE,
    arm: str = ARM_DECODING,
    ground_points: bool = GROUND_POINTS,
) -> Policy:
    """A ready `Policy` from a checkpoint (``temperature``, ``arm``, ``ground_points`` as
    `Policy`); names the path and the problem on any failure."""
    ckpt = load_checkpoint(path)
    with trainer.checkpoint_part("policy", path, "has a bad config or tokenizer"):
        cfg = ModelConfig(**{**WITHOUT_LATER, **ckpt["model_config"]})
        command_tokenizer = CommandTokenizer.from_state(ckpt["command_tokenizer"])
        action_tokenizer = ActionTokenizer.from_state(ckpt["action_tokenizer"])
        sizes = (command_tokenizer.vocab_size, command_tokenizer.max_len)
        if (cfg.vocab_size, cfg.max_len) != sizes:
            raise ValueError("model config and command tokenizer disagree")
    return Policy(
        trainer.load_weights(SteerablePolicyNet(cfg), ckpt, "policy", path, "model config"),
        command_tokenizer,
        action_tokenizer,
        parse=parse,
        device=device,
        temperature=temperature,
        arm=arm,
        ground_points=ground_points,
    )
