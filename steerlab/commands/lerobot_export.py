"""Export of a labelled dataset to the LeRobot v3.0 layout, one steering command per frame as its task.

Layout (one chunk, one file; images inline as PNG ``{bytes, path}`` structs, no video)::

    meta/info.json  meta/stats.json  meta/tasks.parquet  meta/episodes/chunk-000/file-000.parquet
    data/chunk-000/file-000.parquet

A frame is (observation t, action t) for t < T. Its task is one command drawn uniformly
from the pool of t's segment (`frame_commands`, seeded), so a VLA trained on the export
with LeRobot sees the same mix of steering commands as ours. ``tasks.parquet`` is written
with pandas, its index the task strings, so ``tasks.loc[text, "task_index"]`` works.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from steerlab.commands.labels import episode_rng, frame_commands, read_labels
from steerlab.data import load_episodes
from steerlab.io import write_json

CODEBASE_VERSION = "v3.0"
IMAGE_KEY = "observation.images.image"
STATE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]
ACTION_NAMES = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
_INDEX_KEYS = ("frame_index", "episode_index", "index", "task_index")
_QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


def lerobot_features(height: int, width: int) -> dict[str, dict]:
    """The ``features`` entry of info.json for our episodes."""
    feats = {
        IMAGE_KEY: {
            "dtype": "image",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": [7], "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": [7], "names": ACTION_NAMES},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    }
    feats.update({k: {"dtype": "int64", "shape": [1], "names": None} for k in _INDEX_KEYS})
    return feats


def _png(image: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _vector_stats(x: np.ndarray) -> dict[str, list]:
    """min/max/mean/std/count and quantiles over axis 0 of ``(M, d)``."""
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}
    out.update({k: np.quantile(x, q, axis=0) for k, q in _QUANTILES.items()})
    stats = {k: np.asarray(v, dtype=np.float64).tolist() for k, v in out.items()}
    stats["count"] = [int(len(x))]
    return stats


def _image_stats(images: np.ndarray) -> dict[str, list]:
    """Per-channel stats of ``(M, H, W, 3)`` uint8 images scaled to [0, 1], shaped (3, 1, 1)."""
    pixels = images.reshape(-1, 3).astype(np.float32) / 255.0
    stats = _vector_stats(pixels)
    return {
        k: ([[[v]] for v in vals] if k != "count" else [len(images)]) for k, vals in stats.items()
    }


def export_lerobot(
    folder: str | os.PathLike,
    out: str | os.PathLike,
    seed: int = 0,
    fps: int = 5,
    robot_type: str = "widowx250",
    max_stat_images: int = 500,
) -> Path:
    """Write the labelled episodes of ``folder`` as a LeRobot v3.0 dataset at ``out`` (must not exist).

    Needs ``folder/labels.json`` (`label_dataset`); ``seed`` fixes the per-frame command draws.
    The tree is built in a temporary folder beside ``out`` and renamed into place.
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"export target {str(out)!r} already exists; choose a new folder")
    labels = read_labels(folder)["episodes"]
    episodes = [ep for ep in load_episodes(folder) if ep.name in labels]
    if not episodes:
        raise ValueError(f"no episode of {str(folder)!r} has labels in labels.json")
    height, width = (int(v) for v in episodes[0]["images"].shape[1:3])
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}."))
    try:
        _write_tree(tmp, episodes, labels, seed, fps, robot_type, (height, width), max_stat_images)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_tree(root: Path, episodes, labels, seed, fps, robot_type, size, max_stat_images) -> None:
    task_index: dict[str, int] = {}
    cols: dict[str, list] = {
        k: [] for k in (IMAGE_KEY, "observation.state", "action", "timestamp", *_INDEX_KEYS)
    }
    ep_rows = []
    for e, ep in enumerate(episodes):
        T = ep.num_steps
        images = np.asarray(ep["images"])
        if images.shape[1:3] != size:
            raise ValueError(
                f"episode {ep.name!r}: images are {images.shape[1:3]}, the first episode's are {size}"
            )
        texts = frame_commands(labels[ep.name], T, ep.instruction, episode_rng(seed, ep.name))
        ids = [task_index.setdefault(t, len(task_index)) for t in texts]
        first = len(cols["index"])
        cols[IMAGE_KEY] += [{"bytes": _png(images[t]), "path": None} for t in range(T)]
        cols["observation.state"] += np.asarray(ep["states"][:T], dtype=np.float32).tolist()
        cols["action"] += np.asarray(ep["actions"], dtype=np.float32).tolist()
        cols["timestamp"] += (np.arange(T, dtype=np.float32) / fps).tolist()
        cols["frame_index"] += list(range(T))
        cols["episode_index"] += [e] * T
        cols["index"] += list(range(first, first + T))
        cols["task_index"] += ids
        ep_rows.append(
            {
                "episode_index": e,
                "tasks": list(dict.fromkeys(texts)),
                "length": T,
                "dataset_from_index": first,
                "dataset_to_index": first + T,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
            }
        )
    schema = pa.schema(
        [
            (IMAGE_KEY, pa.struct([("bytes", pa.binary()), ("path", pa.string())])),
            ("observation.state", pa.list_(pa.float32(), 7)),
            ("action", pa.list_(pa.float32(), 7)),
            ("timestamp", pa.float32()),
            *[(k, pa.int64()) for k in _INDEX_KEYS],
        ]
    )
    (root / DATA_FILE).parent.mkdir(parents=True)
    pq.write_table(pa.table(cols, schema=schema), root / DATA_FILE)
    (root / EPISODES_FILE).parent.mkdir(parents=True)
    pd.DataFrame(ep_rows).to_parquet(root / EPISODES_FILE, index=False)
    tasks = pd.DataFrame(
        {"task_index": np.arange(len(task_index), dtype=np.int64)},
        index=pd.Index(list(task_index), name="task"),
    )
    tasks.to_parquet(root / "meta/tasks.parquet")
    total = len(cols["index"])
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "fps": fps,
        "total_episodes": len(episodes),
        "total_frames": total,
        "total_tasks": len(task_index),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "splits": {"train": f"0:{len(episodes)}"},
        "features": lerobot_features(*size),
    }
    write_json(root / "meta/info.json", info)
    stats = {
        "observation.state": _vector_stats(np.asarray(cols["observation.state"], dtype=np.float64)),
        "action": _vector_stats(np.asarray(cols["action"], dtype=np.float64)),
        "timestamp": _vector_stats(np.asarray(cols["timestamp"], dtype=np.float64)[:, None]),
    }
    stats.update(
        {k: _vector_stats(np.asarray(cols[k], dtype=np.float64)[:, None]) for k in _INDEX_KEYS}
    )
    pick = np.linspace(0, total - 1, min(total, max_stat_images)).round().astype(int)
    frames = [(ep, t) for ep in episodes for t in range(ep.num_steps)]
    stats[IMAGE_KEY] = _image_stats(
        np.stack([np.asarray(frames[i][0]["images"][frames[i][1]]) for i in pick])
    )
    write_json(root / "meta/stats.json", stats)
