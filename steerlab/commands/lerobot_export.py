"""Export of a labelled dataset to the LeRobot v3.0 layout, and its steering commands read back.

Layout (one chunk, one file; images inline as PNG ``{bytes, path}`` structs, no video)::

    README.md  meta/info.json  meta/stats.json  meta/tasks.parquet
    meta/episodes/chunk-000/file-000.parquet  data/chunk-000/file-000.parquet

A frame is (observation t, action t) for t < T. Its task is one command drawn uniformly from
the pool of t's segment (`frame_commands`, seeded), so a VLA trained on the export with LeRobot
sees the same mix of steering commands as ours. The whole pools go into LeRobot's language
columns (`steerlab.commands.lerobot_language`; ``language=False`` leaves them out, for LeRobot
0.4 readers, which refuse a feature of dtype ``language``). The data parquet's columns are in
info.json's feature order and carry the HF ``datasets`` features in the schema metadata, so plain
``datasets`` decodes the images; ``meta/episodes`` holds per-episode ``stats/<feature>/<stat>``;
README.md is a dataset card with LeRobot's front matter. ``tasks.parquet`` is written with
pandas, its index the task strings, so ``tasks.loc[text, "task_index"]`` works.
`read_lerobot_commands` reads the language columns back into per-frame commands.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import io
import json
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
from steerlab.commands.lerobot_language import (
    LANGUAGE_COLUMNS,
    LANGUAGE_EVENTS,
    LANGUAGE_PERSISTENT,
    commands_in_force,
    event_row_type,
    language_features,
    language_rows,
    persistent_row_type,
)
from steerlab.data import load_episodes
from steerlab.io import atomic_write, write_json

CODEBASE_VERSION = "v3.0"
IMAGE_KEY = "observation.images.image"
STATE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]
ACTION_NAMES = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
CARD_FILE = "README.md"
_INDEX_KEYS = ("frame_index", "episode_index", "index", "task_index")
_QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
_HF_DTYPES = {
    pa.float32(): "float32",
    pa.float64(): "float64",
    pa.int64(): "int64",
    pa.string(): "string",
    pa.binary(): "binary",
}


def lerobot_features(height: int, width: int, fps: int, language: bool = True) -> dict[str, dict]:
    """The ``features`` entry of info.json for our episodes, in the data parquet's column order."""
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
    feats = {k: {**v, "fps": fps} for k, v in feats.items()}
    return {**feats, **language_features(fps)} if language else feats


def _data_schema(language: bool) -> pa.Schema:
    fields = [
        (IMAGE_KEY, pa.struct([("bytes", pa.binary()), ("path", pa.string())])),
        ("observation.state", pa.list_(pa.float32(), 7)),
        ("action", pa.list_(pa.float32(), 7)),
        ("timestamp", pa.float32()),
        *[(k, pa.int64()) for k in _INDEX_KEYS],
    ]
    if language:
        fields += [
            (LANGUAGE_PERSISTENT, pa.list_(persistent_row_type())),
            (LANGUAGE_EVENTS, pa.list_(event_row_type())),
        ]
    return _with_hf_features(pa.schema(fields), images=(IMAGE_KEY,))


def _hf_feature(t: pa.DataType) -> dict:
    """HF ``datasets``' serialised feature for an arrow type (as ``Features.to_dict`` writes it)."""
    if pa.types.is_fixed_size_list(t):
        return {"feature": _hf_feature(t.value_type), "length": t.list_size, "_type": "List"}
    if pa.types.is_list(t):
        return {"feature": _hf_feature(t.value_type), "_type": "List"}
    if pa.types.is_struct(t):
        return {f.name: _hf_feature(f.type) for f in t}
    if t not in _HF_DTYPES:
        raise TypeError(f"no HF datasets feature for arrow type {t}")
    return {"dtype": _HF_DTYPES[t], "_type": "Value"}


def _with_hf_features(schema: pa.Schema, images: tuple[str, ...] = ()) -> pa.Schema:
    """``schema`` with HF ``datasets``' features under the b"huggingface" metadata key."""
    feats = {
        f.name: {"_type": "Image"} if f.name in images else _hf_feature(f.type) for f in schema
    }
    return schema.with_metadata({b"huggingface": json.dumps({"info": {"features": feats}})})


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
    """Per-channel stats of ``(M, H, W, 3)`` uint8 images scaled to [0, 1], shaped (3, 1, 1).

    From each channel's histogram of the 256 intensities: the same figures as `_vector_stats` on
    the pixels (quantiles by numpy's linear rule) at a fraction of the cost.
    """
    top = np.iinfo(np.uint8).max
    pixels = images.reshape(-1, 3)
    n = len(pixels)
    hist = np.stack([np.bincount(pixels[:, c], minlength=top + 1) for c in range(3)])  # (3, 256)
    levels = np.arange(top + 1) / top  # uint8 intensities to [0, 1]
    cum = hist.cumsum(1)

    def order_stat(k: np.ndarray) -> np.ndarray:  # the k-th smallest value (0-based) per channel
        return levels[(cum <= k).sum(1)]

    mean = hist @ levels / n
    out = {
        "min": order_stat(0),
        "max": order_stat(n - 1),
        "mean": mean,
        "std": np.sqrt((hist * (levels - mean[:, None]) ** 2).sum(1) / n),
    }
    for name, q in _QUANTILES.items():
        h = (n - 1) * q
        lo = int(np.floor(h))
        below, above = order_stat(lo), order_stat(min(lo + 1, n - 1))
        out[name] = below + (h - lo) * (above - below)
    stats = {k: [[[float(v)]] for v in vals] for k, vals in out.items()}
    return {**stats, "count": [len(images)]}


def _feature_stats(cols: dict[str, list], images: np.ndarray) -> dict[str, dict]:
    """Stats of every non-language feature over the frames in ``cols``; ``images`` (M, H, W, 3)."""
    stats = {IMAGE_KEY: _image_stats(images)}
    for key in ("observation.state", "action", "timestamp", *_INDEX_KEYS):
        x = np.asarray(cols[key], dtype=np.float64)
        stats[key] = _vector_stats(x if x.ndim == 2 else x[:, None])
    return stats


def _pick(n: int, most: int) -> np.ndarray:
    """Up to ``most`` evenly spaced indices into ``n`` frames."""
    return np.linspace(0, n - 1, min(n, most)).round().astype(int)


def export_lerobot(
    folder: str | os.PathLike,
    out: str | os.PathLike,
    seed: int = 0,
    fps: int = 5,
    robot_type: str = "widowx250",
    max_stat_images: int = 500,
    language: bool = True,
) -> Path:
    """Write the labelled episodes of ``folder`` as a LeRobot v3.0 dataset at ``out`` (new).

    Needs ``folder/labels.json`` (`label_dataset`); ``seed`` fixes the per-frame command draws;
    ``language=False`` leaves out the language columns. The tree is built in a temporary folder
    beside ``out`` and renamed into place.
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
        _write_tree(
            tmp,
            episodes,
            labels,
            seed,
            fps,
            robot_type,
            (height, width),
            max_stat_images,
            language,
        )
        os.chmod(tmp, os.stat(tmp / "data").st_mode)  # mkdtemp's 0700 -> the umask's mode
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_tree(
    root: Path, episodes, labels, seed, fps, robot_type, size, max_stat_images, language
) -> None:
    schema = _data_schema(language)
    task_index: dict[str, int] = {}
    cols: dict[str, list] = {k: [] for k in schema.names}
    ep_rows = []
    for e, ep in enumerate(episodes):
        T = ep.num_steps
        images = np.asarray(ep["images"])
        if images.shape[1:3] != size:
            raise ValueError(
                f"episode {ep.name!r}: images are {images.shape[1:3]}, "
                f"the first episode's are {size}"
            )
        texts = frame_commands(labels[ep.name], T, ep.instruction, episode_rng(seed, ep.name))
        ids = [task_index.setdefault(t, len(task_index)) for t in texts]
        first = len(cols["index"])
        times = (np.arange(T, dtype=np.float32) / np.float32(fps)).tolist()
        ep_cols = {
            IMAGE_KEY: [{"bytes": _png(images[t]), "path": None} for t in range(T)],
            "observation.state": np.asarray(ep["states"][:T], dtype=np.float32).tolist(),
            "action": np.asarray(ep["actions"], dtype=np.float32).tolist(),
            "timestamp": times,
            "frame_index": list(range(T)),
            "episode_index": [e] * T,
            "index": list(range(first, first + T)),
            "task_index": ids,
        }
        if language:
            persistent, events = language_rows(labels[ep.name], ep.instruction, times, IMAGE_KEY)
            ep_cols[LANGUAGE_PERSISTENT] = [persistent] * T
            ep_cols[LANGUAGE_EVENTS] = events
        for k, v in ep_cols.items():
            cols[k] += v
        stats = _feature_stats(ep_cols, images[_pick(T, max_stat_images)])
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
                **{f"stats/{k}/{s}": v for k, ks in stats.items() for s, v in ks.items()},
            }
        )
    (root / DATA_FILE).parent.mkdir(parents=True)
    pq.write_table(pa.table(cols, schema=schema), root / DATA_FILE)
    (root / EPISODES_FILE).parent.mkdir(parents=True)
    eps = pa.Table.from_pylist(ep_rows)
    pq.write_table(eps.cast(_with_hf_features(eps.schema)), root / EPISODES_FILE)
    tasks = pd.DataFrame(
        {"task_index": np.arange(len(task_index), dtype=np.int64)},
        index=pd.Index(list(task_index), name="task"),
    )
    tasks.to_parquet(root / "meta/tasks.parquet")
    total = len(cols["index"])
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": total,
        "total_tasks": len(task_index),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": lerobot_features(*size, fps, language),
    }
    # info.json keeps its key order (the features' order is the parquet's); stats.json sorts
    atomic_write(root / "meta/info.json", lambda f: f.write(json.dumps(info, indent=4).encode()))
    frames = [(ep, t) for ep in episodes for t in range(ep.num_steps)]
    sample = [
        np.asarray(frames[i][0]["images"][frames[i][1]]) for i in _pick(total, max_stat_images)
    ]
    write_json(root / "meta/stats.json", _feature_stats(cols, np.stack(sample)))
    _write_card(root / CARD_FILE, info, language)


def _write_card(path: Path, info: dict, language: bool) -> None:
    """A dataset card as LeRobot writes one: YAML front matter (tags, task category, the
    ``default`` config over the data files) and info.json under "Dataset Structure"."""
    styles = (
        "The steering commands of each frame's segment are in the language columns: "
        "`language_persistent` (styles `task_aug`, `subtask`, `motion`) and `language_events` "
        "(`trace`, and the project styles `point` and `combination`, each with the camera key). "
        if language
        else ""
    )
    card = (
        "---\n"
        "tags:\n- LeRobot\n- steerlab\n"
        "task_categories:\n- robotics\n"
        "configs:\n- config_name: default\n  data_files: data/*/*.parquet\n"
        "---\n\n"
        "This dataset was created with steerlab in the "
        "[LeRobot](https://github.com/huggingface/lerobot) v3.0 layout.\n\n"
        "## Dataset Description\n\n"
        f"Scripted demonstrations of a simulated {info['robot_type']} at {info['fps']} Hz. "
        "Each frame's task is one steering command drawn from its subtask's pool. "
        f"{styles}\n\n"
        "## Dataset Structure\n\n"
        f"[meta/info.json](meta/info.json):\n```json\n{json.dumps(info, indent=4)}\n```\n"
    )
    atomic_write(path, lambda f: f.write(card.encode()))


def read_lerobot_commands(root: str | os.PathLike) -> dict[int, list[list[tuple[str, str]]]]:
    """``{episode index: per frame, the (text, style) commands in force}`` from the language columns
    of the LeRobot v3.0 dataset at ``root`` (ours, or any other that has them).

    In force at a frame: of each persistent style the latest rows, every ``task_aug`` row and the
    frame's events (`steerlab.commands.lerobot_language.commands_in_force`); the styles are ours
    (``task_aug`` read as ``task``); the texts parse with `steerlab.commands.parse` when the
    dataset is ours. FileNotFoundError without data files, ValueError (naming the file) without
    the language columns or with an episode's frames not numbered 0..T-1.
    """
    paths = sorted(Path(root).glob("data/*/*.parquet"))
    if not paths:
        raise FileNotFoundError(
            f"{str(root)!r} has no data/*/*.parquet: not a LeRobot v3.0 dataset"
        )
    keys = ("episode_index", "frame_index", "timestamp", *LANGUAGE_COLUMNS)
    frames: dict[int, dict[int, list[tuple[str, str]]]] = {}
    for path in paths:
        missing = [k for k in keys if k not in pq.read_schema(path).names]
        if missing:
            raise ValueError(
                f"{str(path)!r} has no column {', '.join(missing)} (exported with language=False?)"
            )
        table = pq.read_table(path, columns=list(keys))
        for ep, i, t, persistent, events in zip(*(table.column(k).to_pylist() for k in keys)):
            frames.setdefault(ep, {})[i] = commands_in_force(persistent or [], events or [], t)
    for ep, by_frame in frames.items():
        if sorted(by_frame) != list(range(len(by_frame))):
            raise ValueError(f"{str(root)!r}: episode {ep}'s frame_index is not 0..T-1")
    return {
        ep: [by_frame[i] for i in range(len(by_frame))] for ep, by_frame in sorted(frames.items())
    }
