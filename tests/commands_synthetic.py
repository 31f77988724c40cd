"""Synthetic pick-and-place `Episode`s that fill every schema field, for the command tests.

Not a simulator: a kinematic stand-in for the scripted expert (reach above the object,
descend, close, lift, carry above the target, lower, open, retreat) with ~1 cm steps and
millimetre noise, objects projected by a pinhole camera onto the 0..255 pixel grid.
"""

from __future__ import annotations

import numpy as np

from steerlab.data import FORMAT_VERSION, Episode

OBJECTS = (
    "carrot",
    "spoon",
    "mushroom",
    "eggplant",
    "corn",
    "banana",
    "green_block",
    "yellow_block",
)
TARGETS = ("plate", "bowl", "pot", "towel")
_IN_TARGETS = ("bowl", "pot")


def project(p: np.ndarray) -> np.ndarray:
    """Base-frame points (..., 3) -> integer pixels (..., 2) in 0..255 of an over-the-shoulder
    camera."""
    eye, look = np.array([-0.15, 0.0, 0.45]), np.array([0.32, 0.0, 0.0])
    fwd = (look - eye) / np.linalg.norm(look - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    rel = p - eye
    depth = rel @ fwd
    f = 128 / np.tan(np.radians(25))
    u = 128 + f * (rel @ right) / depth
    v = 128 + f * (rel @ down) / depth
    return np.clip(np.floor(np.stack([u, v], -1)), 0, 255).astype(np.int16)


def _path(a: np.ndarray, b: np.ndarray, step: float) -> list[np.ndarray]:
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
    return [a + (b - a) * (k + 1) / n for k in range(n)]


def make_episode(
    seed: int = 0,
    name: str | None = None,
    obj: str | None = None,
    target: str | None = None,
    image_size: int = 16,
) -> Episode:
    """One put-``obj``-on-``target`` episode; every choice comes from ``seed``."""
    rng = np.random.default_rng(seed)
    obj = obj or str(rng.choice(OBJECTS))
    target = target or str(rng.choice(TARGETS))
    distractor = str(rng.choice([o for o in OBJECTS if o != obj]))
    names = [obj, target, distractor]
    start_pos = np.array(
        [
            [0.30 + rng.uniform(-0.05, 0.05), 0.10 + rng.uniform(-0.05, 0.05), 0.02],
            [0.33 + rng.uniform(-0.04, 0.04), -0.10 + rng.uniform(-0.04, 0.04), 0.005],
            [0.22 + rng.uniform(-0.03, 0.03), 0.0 + rng.uniform(-0.05, 0.05), 0.02],
        ]
    )
    yaw_goal = rng.uniform(-0.6, 0.6)
    pose = np.array([0.20, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0])
    step = rng.uniform(0.009, 0.013)
    plan = [  # (subtask, object, target, list of next poses)
        (
            "reach",
            obj,
            None,
            _path(pose[:3], start_pos[0] + [0, 0, 0.06], step)
            + _path(start_pos[0] + [0, 0, 0.06], start_pos[0] + [0, 0, 0.005], step),
        ),
    ]
    states = [pose.copy()]
    grasped_flags = [False]
    segments, subtask_of_step = [], []

    def emit(name_, o, t, poses, grip, holding):
        start = len(states) - 1
        for k, xyz in enumerate(poses):
            s = states[-1].copy()
            s[:3] = xyz + rng.normal(0, 0.0005, 3)
            if name_ == "reach":
                s[5] = yaw_goal * (k + 1) / len(poses)
            s[6] = grip(k, len(poses))
            states.append(s)
            grasped_flags.append(holding(k, len(poses)))
            subtask_of_step.append(len(segments))
        segments.append(
            {"name": name_, "object": o, "target": t, "start": start, "end": len(states) - 1}
        )

    above_obj = start_pos[0] + [0, 0, 0.10]
    above_tgt = start_pos[1] + [0, 0, 0.10]
    on_tgt = start_pos[1] + [0, 0, 0.04]
    emit("reach", obj, None, plan[0][3], lambda k, n: 1.0, lambda k, n: False)
    here = states[-1][:3].copy()
    emit(
        "grasp",
        obj,
        None,
        [here] * 3,
        lambda k, n: 1.0 - 0.45 * (k + 1) / n,
        lambda k, n: k == n - 1,
    )
    emit("lift", obj, None, _path(here, above_obj, step), lambda k, n: 0.55, lambda k, n: True)
    emit(
        "move", obj, target, _path(above_obj, above_tgt, step), lambda k, n: 0.55, lambda k, n: True
    )
    emit("place", obj, target, _path(above_tgt, on_tgt, step), lambda k, n: 0.55, lambda k, n: True)
    emit(
        "release",
        obj,
        target,
        [on_tgt] * 2,
        lambda k, n: 0.55 + 0.45 * (k + 1) / n,
        lambda k, n: k < n - 1,
    )
    emit(
        "retreat",
        None,
        None,
        _path(on_tgt, on_tgt + [-0.05, 0, 0.08], step),
        lambda k, n: 1.0,
        lambda k, n: False,
    )

    states = np.array(states, dtype=np.float32)
    T = len(states) - 1
    actions = np.diff(states, axis=0)
    commanded_open = {
        "reach": 1.0,
        "grasp": 0.0,
        "lift": 0.0,
        "move": 0.0,
        "place": 0.0,
        "release": 1.0,
        "retreat": 1.0,
    }
    actions[:, 6] = [commanded_open[segments[k]["name"]] for k in subtask_of_step]
    held = np.array(grasped_flags)
    obj_pos = np.repeat(start_pos[None], T + 1, axis=0)
    release_at = None
    for t in range(T + 1):
        if held[t]:
            obj_pos[t, 0] = states[t, :3] - [0, 0, 0.005]
        elif t > 0 and held[:t].any():
            release_at = release_at or t
            obj_pos[t, 0] = obj_pos[release_at - 1, 0] - [0, 0, 0.015]
    pixels = project(obj_pos)
    half = np.array([12, 9], dtype=np.int16)
    boxes = np.concatenate(
        [np.clip(pixels - half, 0, 255), np.clip(pixels + half, 0, 255)], -1
    ).astype(np.int16)
    grasped = np.zeros((T + 1, 3), dtype=bool)
    grasped[:, 0] = held
    prep = "in" if target in _IN_TARGETS else "on"
    label = lambda n: n.replace("_", " ")  # noqa: E731
    meta = {
        "format_version": FORMAT_VERSION,
        "task": {
            "family": "put",
            "objects": [obj],
            "target": target,
            "split": "train",
            "instruction": f"put the {label(obj)} {prep} the {label(target)}",
        },
        "object_names": names,
        "subtasks": segments,
        "seed": seed,
        "success": {"success": True, "partial": True},
        "image_size": [image_size, image_size],
    }
    images = rng.integers(0, 256, size=(T + 1, image_size, image_size, 3), dtype=np.uint8)
    arrays = {
        "images": images,
        "states": states,
        "actions": actions.astype(np.float32),
        "object_pos": obj_pos.astype(np.float32),
        "object_quat": np.tile(np.array([1, 0, 0, 0], dtype=np.float32), (T + 1, 3, 1)),
        "object_pixels": pixels,
        "object_visible": np.ones((T + 1, 3), dtype=bool),
        "object_boxes": boxes,
        "gripper_pixel": project(states[:, :3].astype(np.float64)),
        "grasped": grasped,
        "subtask_index": np.array(subtask_of_step, dtype=np.int16),
        "qpos": np.concatenate([states, obj_pos.reshape(T + 1, -1)], axis=1).astype(np.float32),
    }
    ep = Episode(arrays=arrays, meta=meta, name=name or f"episode_{seed:06d}")
    ep.validate()
    return ep
