"""The tiny steerable policy: tokenizers, network, training frames, trainer, checkpoints, inference.

Taught in notebook 03_training_a_steerable_policy.
"""

from steerlab.conventions import REST_ACTION, pixels_to_unit, unit_to_pixels
from steerlab.policy.checkpoint import load_checkpoint, load_policy, save_checkpoint
from steerlab.policy.frames import (
    KEYPOINTS,
    Augment,
    FrameDataset,
    FrameTable,
    LabelsError,
    collect_frames,
    dropped_steps,
    frame_grasp_yaw,
    frame_keypoints,
    frame_pools,
    load_labels,
    noop_steps,
)
from steerlab.policy.inference import ARM_DECODING, GROUND_POINTS, TEMPERATURE, Policy
from steerlab.policy.model import ModelConfig, SteerablePolicyNet, prepare_images
from steerlab.policy.synthetic import synthetic_dataset, synthetic_episode
from steerlab.policy.tokens import (
    ActionTokenizer,
    CommandTokenizer,
    normalize_command,
    split_command,
)
from steerlab.policy.trainer import CheckpointError, split_episodes
from steerlab.policy.training import TRAIN_PRESETS, TrainConfig, preset_fields, train

__all__ = [
    "ARM_DECODING",
    "GROUND_POINTS",
    "KEYPOINTS",
    "ActionTokenizer",
    "Augment",
    "CheckpointError",
    "CommandTokenizer",
    "FrameDataset",
    "FrameTable",
    "LabelsError",
    "ModelConfig",
    "Policy",
    "REST_ACTION",
    "SteerablePolicyNet",
    "TEMPERATURE",
    "TRAIN_PRESETS",
    "TrainConfig",
    "preset_fields",
    "collect_frames",
    "dropped_steps",
    "frame_grasp_yaw",
    "frame_keypoints",
    "frame_pools",
    "load_checkpoint",
    "load_labels",
    "load_policy",
    "noop_steps",
    "normalize_command",
    "pixels_to_unit",
    "prepare_images",
    "save_checkpoint",
    "split_command",
    "split_episodes",
    "synthetic_dataset",
    "synthetic_episode",
    "train",
    "unit_to_pixels",
]
