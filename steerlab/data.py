"""Episode records: the schema every stage shares, atomic storage and lazy loading.

One episode is one ``.npz`` file. Arrays are indexed by time; observations have
``T + 1`` entries (the state before each action and the final one), actions ``T``.
Pixel coordinates follow the command convention: integers 0..255, ``[x, y]`` = (column
from the left, row from the top) of the policy camera image, whatever the render size.

Taught in notebook 01_scripted_demonstrations.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1

#: name -> (dtype kind, shape with "T" for T+1 observations, "A" for T actions, "N" objects)
ARRAY_FIELDS: dict[str, tuple[str, tuple]] = {
    "images": ("u1", ("T", "H", "W", 3)),        # policy camera, uint8 RGB
    "states": ("f4", ("T", 7)),                   # [x, y, z, roll, pitch, yaw, gripper]
    "actions": ("f4", ("A", 7)),                  # Bridge 7-D deltas + absolute gripper
    "object_pos": ("f4", ("T", "N", 3)),          # base frame, metres
    "object_quat": ("f4", ("T", "N", 4)),         # wxyz
    "object_pixels": ("i2", ("T", "N", 2)),       # [x, y] in 0..255
    "object_visible": ("b1", ("T", "N")),         # any pixel of the object in the segmentation
    "object_boxes": ("i2", ("T", "N", 4)),        # [x0, y0, x1, y1] in 0..255 (-1 if not visible)
    "gripper_pixel": ("i2", ("T", 2)),            # tool site projected, [x, y] in 0..255
    "grasped": ("b1", ("T", "N")),                # both fingers touch the object
    "subtask_index": ("i2", ("A",)),              # index into meta["subtasks"] for each action step
}

#: keys every episode's meta must carry
META_FIELDS = ("format_version", "task", "object_names", "subtasks", "seed", "success", "image_size")


class EpisodeError(ValueError):
    """An episode file or record is malformed; the message names the episode and field."""


@dataclass
class Episode:
    """One demonstration: arrays (see ``ARRAY_FIELDS``) plus a JSON-able ``meta`` dict.

    ``meta["task"]`` is the task spec as a dict (family, objects, target, instruction,
    split); ``meta["subtasks"]`` a list of ``{"name", "object", "target", "start", "end"}``
    with ``start``/``end`` action-step indices (end exclusive); ``meta["success"]`` the
    SimplerEnv-style result dict read at the final step.
    """

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]
    name: str = "episode"
    _path: Path | None = field(default=None, repr=False)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def num_steps(self) -> int:
        """Number of actions T (observations are T + 1)."""
        return int(self.arrays["actions"].shape[0])

    @property
    def instruction(self) -> str:
        return self.meta["task"]["instruction"]

    def validate(self) -> None:
        """Raise `EpisodeError` naming this episode and the first bad field."""
        for key in META_FIELDS:
            if key not in self.meta:
                raise EpisodeError(f"episode {self.name!r}: meta field {key!r} is missing")
        if self.meta["format_version"] != FORMAT_VERSION:
            raise EpisodeError(
                f"episode {self.name!r}: format_version {self.meta['format_version']} "
                f"but this steerlab reads {FORMAT_VERSION}"
            )
        dims: dict[str, int] = {"N": len(self.meta["object_names"])}
        for key, (kind, shape) in ARRAY_FIELDS.items():
            if key not in self.arrays:
                raise EpisodeError(f"episode {self.name!r}: array field {key!r} is missing")
            arr = self.arrays[key]
            if arr.dtype != np.dtype(kind):
                raise EpisodeError(f"episode {self.name!r}: field {key!r} has dtype {arr.dtype}, expected {np.dtype(kind)}")
            if arr.ndim != len(shape):
                raise EpisodeError(f"episode {self.name!r}: field {key!r} has shape {arr.shape}, expected {shape}")
            for size, want in zip(arr.shape, shape):
                if isinstance(want, int):
                    if size != want:
                        raise EpisodeError(f"episode {self.name!r}: field {key!r} has shape {arr.shape}, expected {shape}")
                elif dims.setdefault(want, size) != size:
                    raise EpisodeError(
                        f"episode {self.name!r}: field {key!r} has {want}={size}, other fields say {dims[want]}"
                    )
        if dims["T"] != dims["A"] + 1:
            raise EpisodeError(f"episode {self.name!r}: {dims['T']} observations for {dims['A']} actions (want T + 1)")

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically: a temporary file in the same folder, then ``os.replace``."""
        self.validate()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {k: np.ascontiguousarray(v) for k, v in self.arrays.items()}
        payload["meta_json"] = np.frombuffer(json.dumps(self.meta).encode(), dtype=np.uint8)
        atomic_write(path, lambda f: np.savez_compressed(f, **payload))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Episode":
        """Open an episode; arrays are decompressed lazily, on first access."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"episode file {str(path)!r} does not exist")
        try:
            npz = np.load(path, allow_pickle=False)
            meta = json.loads(bytes(npz["meta_json"]).decode())
        except Exception as exc:  # zip, json or key errors all mean a damaged file
            raise EpisodeError(f"episode {str(path)!r} is unreadable: {exc}") from exc
        episode = cls(arrays=_LazyArrays(npz), meta=meta, name=path.stem, _path=path)
        return episode


class _LazyArrays(dict):
    """A dict view over an open ``NpzFile`` that decompresses each array once, on access."""

    def __init__(self, npz):
        super().__init__()
        self._npz = npz
        self._keys = [k for k in npz.files if k != "meta_json"]

    def __missing__(self, key):
        if key not in self._keys:
            raise KeyError(key)
        value = self._npz[key]
        self[key] = value
        return value

    def __contains__(self, key):
        return key in self._keys

    def keys(self):
        return list(self._keys)

    def items(self):
        return [(k, self[k]) for k in self._keys]


def atomic_write(path: Path, write) -> None:
    """Call ``write(fileobj)`` on a temp file beside ``path`` and rename it into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(json.dumps(obj, indent=2, sort_keys=True).encode()))
    return path


def episode_paths(folder: str | os.PathLike) -> list[Path]:
    """Episode files in ``folder``, sorted by name; raises if the folder is missing or empty."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"dataset folder {str(folder)!r} does not exist")
    paths = sorted(folder.glob("episode_*.npz"))
    if not paths:
        raise FileNotFoundError(f"dataset folder {str(folder)!r} holds no episode_*.npz files")
    return paths


def load_episodes(folder: str | os.PathLike) -> list[Episode]:
    """All episodes of a dataset folder, opened lazily."""
    return [Episode.load(p) for p in episode_paths(folder)]
