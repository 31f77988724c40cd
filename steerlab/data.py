"""Episode records: the schema every stage shares, atomic storage and lazy loading.

One episode is one ``.npz`` file. Arrays are indexed by time; observations have
``T + 1`` entries (the state before each action and the final one), actions ``T``.
Pixel coordinates follow the command convention (`steerlab.conventions`): integers 0..255,
``[x, y]`` = (column from the left, row from the top) of the policy camera image, whatever the
render size.

Taught in notebook 01_scripted_demonstrations.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from steerlab.conventions import (
    ACTION_DIM,
    AXES,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    MAX_TRANSLATION,
    STATE_DIM,
)
from steerlab.io import atomic_write, read_json, write_json

FORMAT_VERSION = 1

#: name -> (dtype kind, shape with "T" for T+1 observations, "A" for T actions, "N" objects)
ARRAY_FIELDS: dict[str, tuple[str, tuple]] = {
    "images": ("u1", ("T", "H", "W", 3)),  # policy camera, uint8 RGB
    "states": ("f4", ("T", STATE_DIM)),  # STATE_NAMES: [x, y, z, roll, pitch, yaw, gripper]
    "actions": ("f4", ("A", ACTION_DIM)),  # ACTION_NAMES (the expert's, unperturbed)
    "object_pos": ("f4", ("T", "N", 3)),  # base frame, metres
    "object_quat": ("f4", ("T", "N", 4)),  # wxyz
    "object_pixels": ("i2", ("T", "N", 2)),  # [x, y] in 0..255
    "object_visible": ("b1", ("T", "N")),  # any pixel of the object in the segmentation
    "object_boxes": ("i2", ("T", "N", 4)),  # [x0, y0, x1, y1] in 0..255 (-1 if not visible)
    "gripper_pixel": ("i2", ("T", 2)),  # tool site projected, [x, y] in 0..255
    "grasped": ("b1", ("T", "N")),  # both fingers touch the object
    "subtask_index": ("i2", ("A",)),  # index into meta["subtasks"] for each action step
    "qpos": ("f4", ("T", "Q")),  # full MuJoCo qpos, for 3-D replay in meshcat
}

#: keys every episode's meta must carry
META_FIELDS = (
    "format_version",
    "task",
    "object_names",
    "subtasks",
    "seed",
    "success",
    "image_size",
)


#: `record_episode`'s options a collection passes on (its settings of the same names)
RECORD_OPTIONS = (
    "split",
    "image_size",
    "perturb",
    "detour",
    "hold",
    "held_detour",
    "visit",
    "detour_stop",
)
#: options added after collections were first recorded, at the value a record without them ran
LATER_OPTIONS = {"held_detour": 0.0, "visit": 0.0, "detour_stop": 0}
#: a dataset folder's record of the run that collected it (`collect`)
COLLECTION_FILE = "collection.json"
COLLECTION_VERSION = 1
#: steerlab's own files in a dataset folder, all that ``collect(overwrite=True)`` removes; the
#: labels file is `steerlab.commands.LABELS_FILE`, written by the labeller
DATASET_FILES = ("episode_*.npz", COLLECTION_FILE, "labels.json")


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

    @property
    def detours(self) -> list[dict]:
        """The episode's steering detours (`record_episode`), in time order: each ``{"direction",
        "start", "end"}`` in action steps; ``meta["detour"]`` at the start, ``meta["held_detour"]``
        once the object is lifted (either absent or None when there was none), and the still runs
        ``meta["stops"]`` after them (``"direction"``: `STOP_DIRECTION`). A detour that carries the
        held object above another one has ``"direction": None`` and ``"object"``, its scene name."""
        moves = [d for d in (self.meta.get("detour"), self.meta.get("held_detour")) if d]
        return sorted([*moves, *(self.meta.get("stops") or [])], key=lambda d: d["start"])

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
                raise EpisodeError(
                    f"episode {self.name!r}: field {key!r} has dtype {arr.dtype}, expected "
                    f"{np.dtype(kind)}"
                )
            if arr.ndim != len(shape):
                raise EpisodeError(
                    f"episode {self.name!r}: field {key!r} has shape {arr.shape}, expected {shape}"
                )
            for size, want in zip(arr.shape, shape):
                if isinstance(want, int):
                    if size != want:
                        raise EpisodeError(
                            f"episode {self.name!r}: field {key!r} has shape {arr.shape}, "
                            f"expected {shape}"
                        )
                elif dims.setdefault(want, size) != size:
                    raise EpisodeError(
                        f"episode {self.name!r}: field {key!r} has {want}={size}, other fields "
                        f"say {dims[want]}"
                    )
        if dims["T"] != dims["A"] + 1:
            raise EpisodeError(
                f"episode {self.name!r}: {dims['T']} observations for {dims['A']} actions (want T "
                "+ 1)"
            )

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
    def load(cls, path: str | os.PathLike) -> Episode:
        """Open an episode; arrays are decompressed lazily, on first access."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"episode file {str(path)!r} does not exist")
        try:
            npz = np.load(path, allow_pickle=False)
            meta = json.loads(bytes(npz["meta_json"]).decode())
        except Exception as exc:  # zip, json or key errors all mean a damaged file
            raise EpisodeError(f"episode {str(path)!r} is unreadable: {exc}") from exc
        episode = cls(arrays=_LazyArrays(npz, path), meta=meta, name=path.stem, _path=path)
        return episode


class _LazyArrays(dict):
    """A dict view over an open ``NpzFile`` that decompresses each array once, on access; a
    damaged array (bad CRC, broken deflate stream) raises `EpisodeError` naming file and field."""

    def __init__(self, npz, path: Path):
        super().__init__()
        self._npz = npz
        self._path = path
        self._keys = [k for k in npz.files if k != "meta_json"]

    def __missing__(self, key):
        if key not in self._keys:
            raise KeyError(key)
        try:
            value = self._npz[key]
        except Exception as exc:  # zipfile.BadZipFile (CRC), zlib.error, EOFError, ValueError
            raise EpisodeError(
                f"episode {str(self._path)!r}: field {key!r} is unreadable "
                f"({type(exc).__name__}: {exc}); the file is damaged, collect it again"
            ) from exc
        self[key] = value
        return value

    def __contains__(self, key):
        return key in self._keys

    def keys(self):
        return list(self._keys)

    def items(self):
        return [(k, self[k]) for k in self._keys]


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


# ---------------------------------------------------------------- collection

#: the families of the default training dataset (the multi-step ones are for evaluation)
TRAINING_FAMILIES = ("put", "move_near", "stack", "reach")

#: the privileged-truth keys recorded per observation, in schema order
_TRUTH_KEYS = (
    "object_pos",
    "object_quat",
    "object_pixels",
    "object_visible",
    "object_boxes",
    "gripper_pixel",
    "grasped",
)


#: DART perturbation (`record_episode`): chance that a moving step is pushed, and the push's std (m
#: per axis)
PERTURB_CHANCE = 0.5
DEFAULT_PERTURB = 0.006  # m: `collect`'s default noise std
MIN_PERTURBED_STEP = 0.005  # m: steps shorter than this (landings, holds, grasps) are never pushed
DEFAULT_DETOUR = 0.5  # `collect`'s default chance that an episode starts with a steering detour
DEFAULT_HOLD = (
    3  # `collect`'s default still steps recorded after the expert is done (`record_episode`)
)
DETOUR_STEPS = (3, 6)  # steps of one detour (both ends included)
DETOUR_SPEED = (0.012, 0.025)  # m per step, the expert's fine-to-travel range
DETOUR_MARGIN = 0.03  # m: a detour ends at least this far inside the clamp box on the tool target
DETOUR_FLOOR = 0.05  # m: ... and at least this high above the table
#: the ``"direction"`` of a still run said "stop" after a detour (`Episode.detours`)
STOP_DIRECTION = "stop"
VISIT_STEPS = (2, 12)  # steps of a detour carrying the held object above another object
VISIT_MIN = 0.04  # m (xy): an object closer than this to the held one is not worth a visit


def perturb_action(action: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    """The action the arm executes when recording with DART noise (Laskey et al., 2017).

    With chance `PERTURB_CHANCE`, a step that moves the tool by at least `MIN_PERTURBED_STEP`
    gets Gaussian noise of ``std`` metres per axis on its translation (clipped to the
    Bridge range); everything else runs as commanded. The expert closes the loop on where
    the arm really is, so the recorded (clean) actions of the following steps show how to
    recover from being off course: the states a cloned policy drifts into.
    """
    if (
        std <= 0
        or np.linalg.norm(action[:3]) < MIN_PERTURBED_STEP
        or rng.random() >= PERTURB_CHANCE
    ):
        return action
    out = action.copy()
    out[:3] = np.clip(out[:3] + rng.normal(0.0, std, size=3), -MAX_TRANSLATION, MAX_TRANSLATION)
    return out


def _hand_kept(state: np.ndarray) -> float:
    """The gripper command that keeps the hand of ``state`` (7,) as it is."""
    return GRIPPER_OPEN if state[6] > 0.5 else GRIPPER_CLOSED


def detour_actions(state: np.ndarray, rng: np.random.Generator) -> tuple[str, np.ndarray]:
    """A steering detour from ``state`` (7,): a direction word and ``(k, 7)`` actions going that
    way.

    k is drawn from `DETOUR_STEPS`, the speed (m per step) from `DETOUR_SPEED`, slowed so the
    tool stays `DETOUR_MARGIN` inside the target clamp box and `DETOUR_FLOOR` above the table;
    a millimetre of noise per axis, no rotation, the hand kept as it is.
    """
    from steerlab.sim.env import TARGET_HIGH, TARGET_LOW

    word = str(rng.choice(list(AXES)))
    axis = np.asarray(AXES[word], dtype=np.float64)
    k = int(rng.integers(DETOUR_STEPS[0], DETOUR_STEPS[1] + 1))
    low = np.maximum(TARGET_LOW + DETOUR_MARGIN, [-np.inf, -np.inf, DETOUR_FLOOR])
    high = TARGET_HIGH - DETOUR_MARGIN
    i = int(np.flatnonzero(axis)[0])  # the one axis it moves along
    room = high[i] - state[i] if axis[i] > 0 else state[i] - low[i]
    speed = min(rng.uniform(*DETOUR_SPEED), max(float(room), 0.0) / k)
    actions = np.zeros((k, ACTION_DIM), dtype=np.float32)
    actions[:, :3] = speed * axis + rng.normal(0.0, 0.001, size=(k, 3))
    actions[:, 6] = _hand_kept(state)
    return word, actions


def visit_actions(
    state: np.ndarray, offset: np.ndarray, goal: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """``(k, 7)`` actions carrying what the hand holds from ``state`` (7,) to above ``goal`` (2,
    m, xy): the tool goes level to ``goal + offset`` (``offset``: tool minus held object, xy),
    kept `DETOUR_MARGIN` inside the clamp box, in k = distance / a speed from `DETOUR_SPEED`
    steps (within `VISIT_STEPS`); a millimetre of noise per axis, no rotation, the hand closed."""
    from steerlab.sim.env import TARGET_HIGH, TARGET_LOW

    low, high = TARGET_LOW[:2] + DETOUR_MARGIN, TARGET_HIGH[:2] - DETOUR_MARGIN
    way = np.clip(np.asarray(goal) + offset, low, high) - np.asarray(state[:2], dtype=np.float64)
    k = int(np.clip(np.ceil(np.linalg.norm(way) / rng.uniform(*DETOUR_SPEED)), *VISIT_STEPS))
    actions = np.zeros((k, ACTION_DIM), dtype=np.float32)
    actions[:, :2] = way / k
    actions[:, :3] += rng.normal(0.0, 0.001, size=(k, 3))
    actions[:, :3] = np.clip(actions[:, :3], -MAX_TRANSLATION, MAX_TRANSLATION)
    actions[:, 6] = GRIPPER_CLOSED
    return actions


def record_episode(
    family: str,
    seed: int,
    split: str = "in_distribution",
    image_size: int = 128,
    perturb: float = 0.0,
    detour: float = 0.0,
    hold: int = 0,
    held_detour: float = 0.0,
    visit: float = 0.0,
    detour_stop: int = 0,
) -> Episode:
    """Run the scripted expert once on a seeded task and record everything (see `ARRAY_FIELDS`).

    perturb: std (m) of DART noise on the executed translation (`perturb_action`); the
    recorded actions stay the expert's own. 0 records the expert as it acts.
    detour: chance that the episode starts with a steering detour (`detour_actions`), the
    way a teleoperator wanders, before the expert takes over from wherever it led;
    ``meta["detour"]`` is then ``{"direction", "start": 0, "end"}`` (action steps), else None.
    Its steps carry subtask index 0, a placeholder (`frame_keypoints` leaves them without object).
    held_detour: chance of a detour with the object in hand, at the moment the expert has lifted
    it and would start to carry it (``meta["held_detour"]``, its steps carrying the lift's subtask
    index); the expert then carries it on from wherever the detour left it. Its own random stream:
    an episode without one is the same whatever ``held_detour`` is.
    visit: chance that a held detour carries the object above another scene object (not the
    subtask's target, `visit_actions`) instead of one way: ``"direction": None, "object"`` in its
    meta. Its own random stream, as ``held_detour``'s.
    detour_stop: still steps after each detour (the hand kept as it is), ``meta["stops"]``: where
    a policy learns that "stop" ends a motion; the expert carries on afterwards.
    hold: still steps (hand open) recorded once the expert is done, inside the horizon; they belong
    to no subtask (``meta["hold"] = {"start", "end"}``, else None), so the labels give them the task
    instruction alone. Success is read at an episode's last step: a policy has to learn to stop
    there, and without these it saw the finished scene in one frame per demonstration.
    """
    from steerlab.expert import ScriptedExpert
    from steerlab.sim import SteerEnv, sample_task

    rng = np.random.default_rng(seed)
    push_rng = np.random.default_rng([seed, 1])  # its own stream: the expert's draws stay the same
    task, layout = sample_task(family, rng, split=split)
    env = SteerEnv(task, image_size=image_size)
    try:
        obs, info = env.reset(seed=seed, options={"layout": layout})
        expert = ScriptedExpert(rng)
        images, states, actions, truth, subtask_index = [], [], [], {k: [] for k in _TRUTH_KEYS}, []
        subtasks: list[dict] = []

        qpos = []

        def observe(obs):
            images.append(obs["image"])
            qpos.append(env.data.qpos.copy())
            states.append(obs["state"])
            priv = env.privileged()
            for key in _TRUTH_KEYS:
                truth[key].append(priv[key])
            return priv

        def run(moves: np.ndarray, index: int) -> tuple[int, int]:
            """Step ``moves`` under subtask ``index`` (until the episode ends); their span."""
            nonlocal obs, info, over
            start = len(actions)
            for move in moves:
                obs, _, terminated, truncated, info = env.step(move)
                actions.append(move)
                subtask_index.append(index)
                observe(obs)
                over = terminated or truncated
                if over:
                    break
            return start, len(actions)

        def wander(rng: np.random.Generator, index: int, visit_to: str | None = None) -> dict:
            """A steering detour from here, its steps under subtask ``index``: one way
            (`detour_actions`), or carrying the held object above ``visit_to`` (`visit_actions`);
            then `detour_stop` still steps (``stops``). Returns its meta."""
            if visit_to is None:
                word, moves = detour_actions(obs["state"], rng)
                meta = {"direction": word}
            else:
                p = env.privileged()
                names = list(p["object_names"])
                held = p["object_pos"][names.index(sub["object"]), :2]
                goal = p["object_pos"][names.index(visit_to), :2]
                moves = visit_actions(obs["state"], p["tool_pos"][:2] - held, goal, rng)
                meta = {"direction": None, "object": visit_to}
            start, end = run(moves, index)
            if detour_stop and not over:
                still = np.zeros((detour_stop, ACTION_DIM), dtype=np.float32)
                still[:, 6] = _hand_kept(obs["state"])
                first, last = run(still, index)
                stops.append({"direction": STOP_DIRECTION, "start": first, "end": last})
            return {**meta, "start": start, "end": end}

        def visit_choice() -> str | None:
            """Another scene object to carry the held one above (not the subtask's target), far
            enough away and near enough for `VISIT_STEPS`; None when none qualifies."""
            p = env.privileged()
            names = list(p["object_names"])
            held = p["object_pos"][names.index(sub["object"])][:2]
            reach = VISIT_STEPS[1] * DETOUR_SPEED[1]
            options = [
                n
                for n, pos in zip(names, p["object_pos"])
                if n not in (sub["object"], sub.get("target"))
                and VISIT_MIN <= np.linalg.norm(pos[:2] - held) <= reach
            ]
            return str(visit_rng.choice(options)) if options else None

        priv = observe(obs)
        detour_meta, over, stops = None, False, []
        detour_rng = np.random.default_rng([seed, 2])  # its own stream, as the pushes
        if detour > 0 and detour_rng.random() < detour:
            detour_meta = wander(detour_rng, 0)
        expert.reset(env)  # plans from here
        held_rng = np.random.default_rng([seed, 3])
        held_due, held_meta = held_detour > 0 and held_rng.random() < held_detour, None
        visit_rng = np.random.default_rng([seed, 4])
        visiting = held_due and visit > 0 and visit_rng.random() < visit
        while not over and len(actions) < env.max_steps:
            step = len(actions)
            action = expert.act(env)
            sub = expert.subtask  # what the action just returned does
            if held_due and sub["name"] == "move":  # the expert carries only what it lifted
                held_due = False  # wander instead of this carry step
                to = visit_choice() if visiting else None
                held_meta = wander(held_rng, len(subtasks) - 1, to)
                continue  # the expert's next action carries on from where the detour left the arm
            if not subtasks or any(
                subtasks[-1][k] != sub.get(k) for k in ("name", "object", "target")
            ):
                subtasks.append(
                    {
                        "name": sub["name"],
                        "object": sub.get("object"),
                        "target": sub.get("target"),
                        "start": step,
                        "end": step,
                    }
                )
            subtasks[-1]["end"] = step + 1
            subtask_index.append(len(subtasks) - 1)
            obs, _, terminated, truncated, info = env.step(
                perturb_action(action, perturb, push_rng)
            )
            actions.append(action)
            observe(obs)
            over = terminated or truncated
            if over or expert.done:
                break
        start = len(actions)
        for _ in range(min(hold, env.max_steps - start) if expert.done and not over else 0):
            action = expert.act(env)  # done: it holds still, hand open
            subtask_index.append(len(subtasks) - 1)
            obs, _, terminated, truncated, info = env.step(action)
            actions.append(action)
            observe(obs)
            if terminated or truncated:
                break
        hold_meta = {"start": start, "end": len(actions)} if len(actions) > start else None
    finally:
        env.close()
    dtypes = {k: np.dtype(kind) for k, (kind, _) in ARRAY_FIELDS.items()}
    arrays = {
        "images": np.stack(images).astype(dtypes["images"]),
        "states": np.stack(states).astype(dtypes["states"]),
        "actions": np.stack(actions).astype(dtypes["actions"]),
        "subtask_index": np.asarray(subtask_index, dtypes["subtask_index"]),
        "qpos": np.stack(qpos).astype(dtypes["qpos"]),
        **{k: np.stack(v).astype(dtypes[k]) for k, v in truth.items()},
    }
    meta = {
        "format_version": FORMAT_VERSION,
        "task": task.to_dict(),
        "object_names": list(priv["object_names"]),
        "subtasks": subtasks,
        "seed": int(seed),
        "success": {
            k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
            for k, v in info["success"].items()
        },
        "unstable": bool(info.get("unstable", False)),
        "image_size": int(image_size),
        "family": family,
        "split": split,
        "perturb": float(perturb),
        "detour": detour_meta,
        "held_detour": held_meta,
        "stops": stops,
        "hold": hold_meta,
    }
    return Episode(arrays, meta, name=f"episode_{seed:05d}")


def _record_and_save(job: tuple) -> dict:
    """Worker entry point: record one episode, save it, return its summary line."""
    family, seed, options, path = job
    episode = record_episode(family, seed, **options)
    episode.save(path)
    return _summary_line(episode)


def _summary_line(episode: Episode) -> dict:
    return {
        "family": episode.meta["family"],
        "seed": episode.meta["seed"],
        "success": episode.meta["success"]["success"],
        "steps": episode.num_steps,
    }


def stale_temp_files(folder: str | os.PathLike) -> list[Path]:
    """The temp files a killed `steerlab.io.atomic_write` left beside the `DATASET_FILES` of
    ``folder`` (``.<name>.<random>.tmp``)."""
    folder = Path(folder)
    return sorted(p for pattern in DATASET_FILES for p in folder.glob(f".{pattern}.*.tmp"))


def _check_settings(out: Path, settings: dict) -> None:
    """Raise unless ``out/collection.json`` records a run of exactly ``settings``."""
    path = out / COLLECTION_FILE
    doc = read_json(
        path, "collection file", hint=": not a resumable run (start over with --overwrite)"
    )
    recorded = doc.get("settings") if isinstance(doc, dict) else None
    if not isinstance(recorded, dict) or doc.get("format_version") != COLLECTION_VERSION:
        raise ValueError(
            f"collection file {str(path)!r} is not a steerlab collection record (format_version "
            f"{COLLECTION_VERSION} with 'settings'); start over with --overwrite"
        )
    recorded = {**LATER_OPTIONS, **recorded}
    differ = [
        k for k in sorted(settings.keys() | recorded.keys()) if recorded.get(k) != settings.get(k)
    ]
    if differ:
        was = ", ".join(f"{k}={recorded.get(k)!r}" for k in differ)
        now = ", ".join(f"{k}={settings.get(k)!r}" for k in differ)
        raise ValueError(
            f"cannot resume {str(out)!r}: its run had {was}, this one asks {now}; resume with the "
            "same settings, or start over with --overwrite"
        )


def _prepare_folder(out: Path, settings: dict, resume: bool, overwrite: bool) -> dict[str, dict]:
    """Make ``out`` ready for the run of ``settings`` and record them; returns the summary lines of
    the episodes a resumed run keeps, by file name. Refuses before anything changes."""
    stale = stale_temp_files(out)
    content = sorted(p.name for p in out.iterdir() if p not in stale)
    if content and not (resume or overwrite):
        raise FileExistsError(
            f"dataset folder {str(out)!r} is not empty (it holds {content[0]!r} and "
            f"{len(content) - 1} more): collect with --resume to continue the run that made it, "
            "or --overwrite to replace its dataset files"
        )
    kept = {}
    if resume and content:
        _check_settings(out, settings)
        seeds = {
            f"episode_{settings['seed'] + i:05d}.npz": settings["seed"] + i
            for i in range(settings["episodes"])
        }
        for path in sorted(out.glob("episode_*.npz")):
            if path.name not in seeds:
                raise ValueError(
                    f"cannot resume {str(out)!r}: {path.name} is not an episode of its run "
                    f"(seeds {settings['seed']}..{settings['seed'] + settings['episodes'] - 1})"
                )
            episode = Episode.load(path)
            if episode.meta.get("seed") != seeds[path.name]:
                raise EpisodeError(
                    f"episode {str(path)!r} has seed {episode.meta.get('seed')!r}, its name says "
                    f"{seeds[path.name]}; start over with --overwrite"
                )
            kept[path.name] = _summary_line(episode)
    if overwrite:
        for pattern in DATASET_FILES:
            for path in out.glob(pattern):
                path.unlink()
    for path in stale:
        path.unlink(missing_ok=True)
    write_json(out / COLLECTION_FILE, {"format_version": COLLECTION_VERSION, "settings": settings})
    return kept


def collect(
    out: str | os.PathLike,
    episodes: int = 64,
    workers: int = 2,
    families: list[str] | None = None,
    seed: int = 0,
    split: str = "in_distribution",
    image_size: int = 128,
    perturb: float = DEFAULT_PERTURB,
    detour: float = DEFAULT_DETOUR,
    hold: int = DEFAULT_HOLD,
    held_detour: float = 0.0,
    visit: float = 0.0,
    detour_stop: int = 0,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
) -> dict:
    """Collect ``episodes`` expert demonstrations into ``out/episode_NNNNN.npz``.

    perturb: DART noise std in metres; detour: chance of a starting steering detour; hold:
    still steps after the expert is done; held_detour: chance of a detour with the lifted object
    in hand; visit: chance such a detour goes above another object; detour_stop: still steps
    after each detour (all `record_episode`).

    Families are interleaved round-robin; episode ``i`` uses seed ``seed + i``. The run's
    settings go to ``out/collection.json`` before its first episode. A folder that holds
    anything is refused (FileExistsError) unless ``resume`` (continue the run recorded there:
    same settings, checked; its episodes are kept, the missing ones recorded) or ``overwrite``
    (remove the `DATASET_FILES` first; nothing else). Stale temp files of a killed run are
    removed. Workers are *spawned* processes (forked ones hang after EGL rendering). Returns a
    summary: episodes, steps, success rate per family (of the whole run), ``resumed`` (episodes
    kept), wall seconds.
    """
    import multiprocessing as mp
    import time
    from concurrent.futures import ProcessPoolExecutor

    from tqdm.auto import tqdm

    from steerlab.sim.tasks import FAMILIES, SPLIT_FAMILIES

    families = list(families or TRAINING_FAMILIES)
    if episodes < 1 or workers < 1:
        raise ValueError(f"episodes and workers must be ≥ 1 (got {episodes}, {workers})")
    for family in families:
        if family not in FAMILIES or family not in SPLIT_FAMILIES.get(split, ()):
            raise ValueError(
                f"family {family!r} is not collectable in split {split!r}; "
                f"families there: {', '.join(SPLIT_FAMILIES.get(split, ()))}"
            )
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: pick one")
    if (
        perturb < 0
        or not 0 <= detour <= 1
        or not 0 <= held_detour <= 1
        or not 0 <= visit <= 1
        or detour_stop < 0
        or hold < 0
        or image_size < 1
    ):
        raise ValueError(
            "want perturb >= 0, 0 <= detour <= 1, 0 <= held_detour <= 1, 0 <= visit <= 1, "
            f"detour_stop >= 0, hold >= 0, image_size >= 1; got perturb={perturb}, detour={detour}"
            f", held_detour={held_detour}, visit={visit}, detour_stop={detour_stop}, hold={hold}, "
            f"image_size={image_size}"
        )
    settings = {
        "episodes": int(episodes),
        "families": families,
        "seed": int(seed),
        "split": split,
        "image_size": int(image_size),
        "perturb": float(perturb),
        "detour": float(detour),
        "hold": int(hold),
        "held_detour": float(held_detour),
        "visit": float(visit),
        "detour_stop": int(detour_stop),
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    kept = _prepare_folder(out, settings, resume, overwrite)
    options = {k: settings[k] for k in RECORD_OPTIONS}
    jobs = [
        (families[i % len(families)], seed + i, options, out / f"episode_{seed + i:05d}.npz")
        for i in range(episodes)
        if f"episode_{seed + i:05d}.npz" not in kept
    ]
    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc="collecting", unit="ep", disable=not progress)
    results = list(kept.values())
    if workers == 1:
        for job in jobs:
            results.append(_record_and_save(job))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            for result in pool.map(_record_and_save, jobs):
                results.append(result)
                bar.update()
    bar.close()
    seconds = time.perf_counter() - t0
    per_family = {}
    for fam in families:
        rows = [r for r in results if r["family"] == fam]
        if rows:
            per_family[fam] = round(sum(r["success"] for r in rows) / len(rows), 3)
    return {
        "episodes": len(results),
        "resumed": len(kept),
        "steps": int(sum(r["steps"] for r in results)),
        "success_rate": per_family,
        "seconds": round(seconds, 1),
        "episodes_per_min": round(60 * len(jobs) / max(seconds, 1e-6), 1),
        "out": str(out),
    }


def dataset_stats(episodes: list[Episode]) -> dict:
    """Counts and action statistics of a dataset, to set beside Bridge's (facts §2).

    Returns episodes, frames, mean episode length (steps), success rate per family,
    subtask counts by name, and per-dimension action mean/std (first 6 dims: m, rad;
    the gripper's mean is the fraction of steps commanded open).
    """
    actions = np.concatenate([ep["actions"] for ep in episodes])
    families: dict[str, list[bool]] = {}
    subtasks: dict[str, int] = {}
    for ep in episodes:
        families.setdefault(ep.meta["task"]["family"], []).append(
            bool(ep.meta["success"]["success"])
        )
        for sub in ep.meta["subtasks"]:
            subtasks[sub["name"]] = subtasks.get(sub["name"], 0) + 1
    return {
        "episodes": len(episodes),
        "frames": int(actions.shape[0]),
        "mean_length": float(actions.shape[0] / len(episodes)),
        "success_rate": {f: float(np.mean(v)) for f, v in families.items()},
        "subtasks": subtasks,
        "action_mean": actions.mean(0).round(5).tolist(),
        "action_std": actions.std(0).round(5).tolist(),
    }
