"""A synthetic reaching dataset in the episode schema, for policy tests and benchmarks without the
sim.

A flat square world seen from above: a dark "gripper" square moves in x/y toward one of
two coloured blocks and closes on it. Episodes follow `steerlab.data` (every array field,
all meta fields; those a flat world has no use for are zeros) and a ``labels.json`` in the command
pipeline's format is written beside them, with pools that mix the task, the subtask, a motion and a
point command whose coordinates are the target's pixel. The images depend on the state and the
actions on the commanded target, so a policy can actually learn it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from steerlab.commands.labels import episode_digests
from steerlab.conventions import COORD_MAX, FRAME
from steerlab.data import ARRAY_FIELDS, FORMAT_VERSION, Episode
from steerlab.io import write_json
from steerlab.policy.frames import LABELS_FILE, LABELS_FORMAT_VERSION

COLOURS = {"red": (220, 40, 40), "green": (40, 200, 60)}
_HALF = 0.15  # the world spans [-_HALF, _HALF] metres in x and y
_STEP = 0.03  # metres per action at most


def _pixel(xy: np.ndarray) -> np.ndarray:
    """World (x forward, y left) -> [col, row] in 0..255: forward is up, left is left."""
    col = (_HALF - xy[..., 1]) / (2 * _HALF) * FRAME
    row = (_HALF - xy[..., 0]) / (2 * _HALF) * FRAME
    return np.clip(np.stack([col, row], -1), 0, COORD_MAX).astype(np.int16)


def _render(gripper: np.ndarray, blocks: np.ndarray, size: int) -> np.ndarray:
    img = np.full((size, size, 3), 150, dtype=np.uint8)
    r = max(1, size // 16)
    for (col, row), colour in [
        *zip(_pixel(blocks), COLOURS.values()),
        (_pixel(gripper), (20, 20, 20)),
    ]:
        c, w = int(col) * size // FRAME, int(row) * size // FRAME
        img[max(0, w - r) : w + r + 1, max(0, c - r) : c + r + 1] = colour
    return img


def synthetic_episode(
    seed: int, steps: int = 12, image_size: int = 32
) -> tuple[Episode, list[dict]]:
    """One reaching episode and its label segments (reach, then grasp), from ``seed``."""
    rng = np.random.default_rng(seed)
    names = list(COLOURS)
    blocks = rng.uniform(-0.8 * _HALF, 0.8 * _HALF, size=(2, 2))
    target = int(rng.integers(2))
    pos = start = rng.uniform(-0.8 * _HALF, 0.8 * _HALF, size=2)
    if steps < 3:
        raise ValueError(f"synthetic_episode: steps must be >= 3, got {steps}")
    reach_end = steps - 2
    states, actions, images, grip = [], [], [], 1.0
    for t in range(steps + 1):
        states.append([pos[0], pos[1], 0.1, 0.0, 0.0, 0.0, grip])
        images.append(_render(pos, blocks, image_size))
        if t == steps:
            break
        delta = np.clip(blocks[target] - pos, -_STEP, _STEP) if t < reach_end else np.zeros(2)
        grip = 1.0 if t < reach_end else 0.0
        actions.append([delta[0], delta[1], 0.0, 0.0, 0.0, 0.0, grip])
        pos = pos + delta
    states = np.asarray(states, dtype=np.float32)
    T1, N = steps + 1, 2
    obj_pos = np.zeros((T1, N, 3), np.float32)
    obj_pos[:, :, :2] = blocks
    pixels = np.broadcast_to(_pixel(blocks), (T1, N, 2)).astype(np.int16)
    boxes = np.concatenate([pixels - 4, pixels + 4], -1).clip(0, COORD_MAX).astype(np.int16)
    arrays = {
        "images": np.stack(images),
        "states": states,
        "actions": np.asarray(actions, dtype=np.float32),
        "object_pos": obj_pos,
        "object_quat": np.tile(np.array([1, 0, 0, 0], np.float32), (T1, N, 1)),
        "object_pixels": pixels,
        "object_visible": np.ones((T1, N), bool),
        "object_boxes": boxes,
        "gripper_pixel": _pixel(states[:, :2]),
        "grasped": np.zeros((T1, N), bool),
        "subtask_index": np.where(np.arange(steps) < reach_end, 0, 1).astype(np.int16),
    }
    sizes = {"T": T1, "A": steps, "N": N}
    for key, (
        kind,
        shape,
    ) in ARRAY_FIELDS.items():  # fields a flat world has no use for (qpos): zeros
        if key not in arrays:
            arrays[key] = np.zeros(
                [sizes.get(d, 1) if isinstance(d, str) else d for d in shape], dtype=kind
            )
    name = names[target]
    task = {
        "family": "reach",
        "objects": names,
        "target": name,
        "instruction": f"reach the {name} block",
        "split": "train",
    }
    subtasks = [
        {
            "name": f"reach for the {name} block",
            "object": name,
            "target": None,
            "start": 0,
            "end": reach_end,
        },
        {
            "name": f"grasp the {name} block",
            "object": name,
            "target": None,
            "start": reach_end,
            "end": steps,
        },
    ]
    meta = {
        "format_version": FORMAT_VERSION,
        "task": task,
        "object_names": names,
        "subtasks": subtasks,
        "seed": int(seed),
        "success": {"success": True},
        "image_size": [image_size, image_size],
    }
    x, y = (int(v) for v in pixels[0, target])
    side = "left" if blocks[target, 1] > start[1] else "right"
    segments = [
        {
            "subtask": subtasks[0]["name"],
            "start": 0,
            "end": reach_end,
            "commands": [f"move {side}", f"move to the {name} block at [{x}, {y}]"],
            "styles": ["motion", "point"],
            "rationale": f"the {name} block is the target",
        },
        {
            "subtask": subtasks[1]["name"],
            "start": reach_end,
            "end": steps,
            "commands": ["close the gripper", f"grasp the object at [{x}, {y}]"],
            "styles": ["motion", "point"],
            "rationale": "the gripper is over the block",
        },
    ]
    return Episode(arrays=arrays, meta=meta, name=f"episode_{seed:04d}"), segments


def synthetic_dataset(
    folder: str | os.PathLike,
    num_episodes: int = 8,
    steps: int = 12,
    image_size: int = 32,
    seed: int = 0,
) -> Path:
    """Write ``num_episodes`` synthetic episodes and ``labels.json`` into ``folder``."""
    folder = Path(folder)
    labels = {}
    for k in range(num_episodes):
        episode, segments = synthetic_episode(seed * 100_003 + k, steps, image_size)
        episode.name = f"episode_{k:04d}"
        episode.save(folder / f"{episode.name}.npz")
        labels[episode.name] = segments
    write_json(
        folder / LABELS_FILE,
        {
            "format_version": LABELS_FORMAT_VERSION,
            "episodes": labels,
            "episode_digests": episode_digests(folder),
        },
    )
    return folder
