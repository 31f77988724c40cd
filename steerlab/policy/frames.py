"""Training frames: (image_t, one command drawn from t's segment pool, action bins_t), in memory.

A dataset folder holds ``episode_*.npz`` files (`steerlab.data`) and, for steerable
training, ``labels.json`` from the command pipeline: per episode a list of segments
``{"subtask", "start", "end", "commands", ...}`` covering action steps ``[start, end)``.
A frame's pool is its segment's commands together with the task instruction and the
subtask label (the paper's recipe); a step outside every segment (the hold at the end)
falls back to the task instruction. The baseline uses the task instruction only. Every time
a frame is drawn it gets a fresh command from its pool: the task instruction with chance
``task_share``, else a uniformly chosen one (the paper's draw).

*No-op* steps are dropped by default (`noop_steps`): the expert's pauses and holds leave
the scene as it was, so their frames look exactly like frames where the expert moves on,
and a single-frame policy that learns "sometimes stand still" from them stalls for ever
(the greedy arg-max bin of a spread-out motion is easily beaten by the spike at zero).
Bridge-trained VLAs filter these the same way. The episode's final still steps stay
(`dropped_steps`): the task is done there, and standing still is the lesson; so do the still
runs after a steering detour, whose only command is "stop".

Frames are resized once and kept as uint8 tensors; a batch is gathered, augmented
(random resized crop, colour jitter) and tokenised with a few vectorised tensor ops, so
the model, not the data pipeline, sets the training speed.

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from steerlab.commands.generate import POINT_VERBS_BY_SKILL

# LABELS_FORMAT_VERSION: the labels format's version under the name policy.synthetic imports
from steerlab.commands.labels import FORMAT_VERSION as LABELS_FORMAT_VERSION  # noqa: F401
from steerlab.commands.labels import LABELS_FILE, LabelsError, read_labels
from steerlab.conventions import REST_ACTION, pixels_to_unit
from steerlab.data import STOP_DIRECTION, Episode
from steerlab.policy.model import grasp_axis, prepare_images
from steerlab.policy.tokens import ActionTokenizer, CommandTokenizer, normalize_command


def load_labels(folder: str | os.PathLike) -> dict[str, list[dict]]:
    """``{episode_name: [segment, ...]}`` from ``folder/labels.json``, read by
    `steerlab.commands.read_labels` (which checks it against the episodes) and structurally
    checked; every problem raises `LabelsError`."""
    try:
        episodes = read_labels(folder)["episodes"]
    except FileNotFoundError as exc:
        raise LabelsError(f"{exc} (steerable training needs command pools)") from None
    except OSError as exc:
        raise LabelsError(f"unreadable labels: {exc}") from None
    path = Path(folder) / LABELS_FILE
    for name, segments in episodes.items():
        if not isinstance(segments, list):
            raise LabelsError(
                f"labels file {str(path)!r}: episode {name!r} must map to a list of segments"
            )
        for k, seg in enumerate(segments):
            where = f"labels file {str(path)!r}: episode {name!r} segment {k}"
            if not isinstance(seg, dict):
                raise LabelsError(f"{where} is not an object")
            for key, kind in (("subtask", str), ("start", int), ("end", int), ("commands", list)):
                if not isinstance(seg.get(key), kind):
                    raise LabelsError(f"{where}: field {key!r} is missing or not a {kind.__name__}")
            if not all(isinstance(c, str) and c.strip() for c in seg["commands"]):
                raise LabelsError(f"{where}: 'commands' must be non-empty strings")
            if not 0 <= seg["start"] < seg["end"]:
                raise LabelsError(
                    f"{where}: want 0 <= start < end, got [{seg['start']}, {seg['end']})"
                )
    return episodes


def _dedupe(texts: list[str]) -> list[str]:
    seen, out = set(), []
    for t in texts:
        key = normalize_command(t)
        if key not in seen:
            seen.add(key)
            out.append(t)
    return out


def frame_pools(
    episode: Episode, segments: list[dict] | None
) -> tuple[list[list[str]], np.ndarray]:
    """Command pools of one episode and the pool index of each action step ``(T,)``.

    ``segments=None`` means the baseline: one pool holding the task instruction. A detour
    segment's pool is its own commands only: neither task nor subtask is what the arm does.
    Raises `LabelsError` if segments overlap or run past the episode's end.
    """
    T, task = episode.num_steps, episode.instruction
    pools, pool_of_step = [[task]], np.zeros(T, dtype=np.int64)
    if segments is None:
        return pools, pool_of_step
    covered = np.zeros(T, dtype=bool)
    for k, seg in enumerate(segments):
        start, end = seg["start"], seg["end"]
        if end > T:
            raise LabelsError(
                f"labels for episode {episode.name!r}: segment {k} ends at {end} > {T} actions"
            )
        if covered[start:end].any():
            raise LabelsError(
                f"labels for episode {episode.name!r}: segment {k} [{start}, {end}) overlaps "
                "another"
            )
        covered[start:end] = True
        pools.append(
            _dedupe(
                seg["commands"] if seg.get("detour") else [task, seg["subtask"], *seg["commands"]]
            )
        )
        pool_of_step[start:end] = len(pools) - 1
    return pools, pool_of_step


@dataclass
class FrameTable:
    """Untokenised frames of some episodes.

    images (N, 3, S, S) uint8; states (N, 7), actions (N, 7) and last_actions (N, 7, the
    episode's previous step, `REST_ACTION` at its start) float32; points (N, 3, 2)
    float32, the `KEYPOINTS` in normalised image units [-1, 1], and point_valid (N, 3)
    bool (`frame_keypoints`); grasp_yaw (N,) float32 rad (`frame_grasp_yaw`); pool_of_frame
    (N,) index into ``pools``; pool_has_task (P,) bool, the pool's first command is its
    episode's task instruction (every pool but a detour's); episode_of_frame (N,) index into
    ``episode_names``.
    """

    images: torch.Tensor
    states: np.ndarray
    actions: np.ndarray
    last_actions: np.ndarray
    points: np.ndarray
    point_valid: np.ndarray
    grasp_yaw: np.ndarray
    pool_of_frame: np.ndarray
    pools: list[list[str]]
    pool_has_task: np.ndarray
    episode_of_frame: np.ndarray
    episode_names: list[str]

    def __len__(self) -> int:
        return len(self.actions)

    def texts(self) -> list[str]:
        """Every distinct command of every pool (for building a vocabulary)."""
        return sorted({t for pool in self.pools for t in pool})


def noop_steps(actions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """``(T,)`` bool: steps that neither move the arm nor change the gripper.

    actions ``(T, 7)``; states ``(T, 7)`` (the observation each action was taken from).
    A step is a no-op when its six arm deltas are zero and its gripper command (1 open,
    0 closed) matches the gripper's measured state (open when ``state[6] >= 0.5``).
    """
    still = np.all(np.abs(actions[:, :6]) < 1e-6, axis=1)
    return still & ((actions[:, 6] >= 0.5) == (states[:, 6] >= 0.5))


def dropped_steps(actions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """``(T,)`` bool: the `noop_steps` training leaves out: all but the episode's final still run.

    There the expert has finished and stands still: the one place a policy can see it stop.
    """
    noop = noop_steps(actions, states)
    return noop & ~np.logical_and.accumulate(noop[::-1])[::-1]


def detour_steps(episode: Episode, stops_only: bool = False) -> np.ndarray:
    """``(T,)`` bool: the action steps of the episode's steering detours (`Episode.detours`), or
    only of its still runs said "stop" (``stops_only``)."""
    out = np.zeros(episode.num_steps, dtype=bool)
    for detour in episode.detours:
        if detour["direction"] == STOP_DIRECTION or not stops_only:
            out[detour["start"] : detour["end"]] = True
    return out


#: what the auxiliary keypoint head locates in every frame (`frame_keypoints`)
KEYPOINTS = ("gripper", "object", "target")


def frame_keypoints(episode: Episode) -> tuple[np.ndarray, np.ndarray]:
    """Where the gripper, the current subtask's object and its target are, per step.

    Returns points ``(T, 3, 2)`` float32 in normalised image units [-1, 1] (pixel centres
    of the 0..255 grid, x then y) and valid ``(T, 3)`` bool: a point is invalid when the
    subtask names no such object (a reach has no target; "the table" is no point), the
    object is out of view, or the arm is on a detour (`detour_steps`: no subtask at all).

    The target point marks where the object is going. On a target (put, stack) that is the
    target object; *beside* one (``move_near``) it is the spot where the demonstration left the
    object, read at its last frame (hindsight): otherwise "to the right of the plate" and "on the
    plate" would give the head the same point to steer by.
    """
    T, names = episode.num_steps, episode.meta["object_names"]
    subtasks, index = (
        episode.meta["subtasks"],
        np.asarray(episode["subtask_index"][:T], dtype=np.int64),
    )
    pixels = np.asarray(episode["object_pixels"][:T], dtype=np.float32)  # (T, N, 2) in 0..255
    visible = np.asarray(episode["object_visible"][:T], dtype=bool)
    points = np.zeros((T, 3, 2), dtype=np.float32)
    valid = np.zeros((T, 3), dtype=bool)
    points[:, 0] = np.asarray(episode["gripper_pixel"][:T], dtype=np.float32)
    valid[:, 0] = True
    which = {
        key: np.array([names.index(sub[key]) if sub.get(key) in names else -1 for sub in subtasks])[
            index
        ]
        for key in ("object", "target")
    }
    for slot, key in ((1, "object"), (2, "target")):
        has = which[key] >= 0
        points[has, slot] = pixels[np.flatnonzero(has), which[key][has]]
        valid[has, slot] = visible[np.flatnonzero(has), which[key][has]]
    if episode.meta["task"]["family"] == "move_near":
        has = (which["target"] >= 0) & (which["object"] >= 0)
        last = episode.num_steps  # the observation after the last action
        points[has, 2] = np.asarray(episode["object_pixels"][last], dtype=np.float32)[
            which["object"][has]
        ]
        valid[has, 2] = np.asarray(episode["object_visible"][last], dtype=bool)[
            which["object"][has]
        ]
    valid[detour_steps(episode), 1:] = False
    return pixels_to_unit(points), valid


#: a point command's verb -> the keypoint its pixel is, as `frame_keypoints` labels it: the
#: object while the hand goes to it, the target while the object goes to it. Not a lift's (the
#: object rises from the pixel), nor "next to" (move_near's target point is the spot beside).
POINTED_KEYPOINT = {
    **{verb: 1 for skill in ("reach", "grasp") for verb in POINT_VERBS_BY_SKILL[skill]},
    **{
        verb: 2
        for skill in ("move", "place/on", "place/in", "release/on", "release/in")
        for verb in POINT_VERBS_BY_SKILL[skill]
    },
}


def command_keypoints(command) -> np.ndarray:
    """``(3, 2)`` float32 keypoints (`KEYPOINTS`, unit coordinates) a parsed command gives: its
    pixel in the slot `POINTED_KEYPOINT` names for a `Point` (or a `Combination` with a verb,
    an object and a point), NaN everywhere else."""
    out = np.full((3, 2), np.nan, dtype=np.float32)
    slot = POINTED_KEYPOINT.get(getattr(command, "verb", None))
    if slot is not None and getattr(command, "obj", None) and command.point is not None:
        out[slot] = pixels_to_unit(np.asarray(command.point, dtype=np.float32))
    return out


def frame_grasp_yaw(episode: Episode) -> np.ndarray:
    """``(T,)`` float32: the tool yaw (rad) at the episode's next grasp, per step.

    A grasp starts where the hand is open and the action closes it; after the last one (and in an
    episode without any) it is the yaw the episode ends with. The expert turns the hand on the
    way to an object so the fingers close across its narrow axis: this is where it is turning
    to, read in hindsight, as `frame_keypoints` reads a move_near's spot."""
    T = episode.num_steps
    states = np.asarray(episode["states"][: T + 1], dtype=np.float32)
    actions = np.asarray(episode["actions"], dtype=np.float32)
    closes = np.flatnonzero((states[:T, 6] >= 0.5) & (actions[:, 6] < 0.5))
    at = np.append(states[closes, 5], states[-1, 5])  # each grasp's yaw, then the final one
    return at[np.searchsorted(closes, np.arange(T))].astype(np.float32)


def collect_frames(
    episodes: list[Episode],
    labels: dict[str, list[dict]] | None,
    image_size: int,
    drop_noops: bool = True,
) -> FrameTable:
    """Gather the frames of ``episodes``; ``labels=None`` gives the task-only baseline.

    drop_noops: leave out the `dropped_steps` (pool assignment is unaffected), except the still
    runs said "stop" after a detour. The baseline also leaves out the `detour_steps`: under the
    task label alone they would teach wandering (and stopping).
    """
    if not episodes:
        raise ValueError("collect_frames: no episodes given")
    images, states, actions, last_actions, points, point_valid, grasp_yaw, pool_idx, ep_idx = (
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
    )
    pools, has_task = [], []
    for e, ep in enumerate(episodes):
        if labels is not None and ep.name not in labels:
            raise LabelsError(f"labels.json has no entry for episode {ep.name!r}")
        ep_pools, pool_of_step = frame_pools(ep, None if labels is None else labels[ep.name])
        T = ep.num_steps
        ep_states = np.asarray(ep["states"][:T], dtype=np.float32)
        ep_actions = np.asarray(ep["actions"], dtype=np.float32)
        keep = ~dropped_steps(ep_actions, ep_states) if drop_noops else np.ones(T, dtype=bool)
        if labels is None:
            keep &= ~detour_steps(ep)
        else:
            keep |= detour_steps(ep, stops_only=True)  # still on purpose: the lesson of "stop"
        images.append(prepare_images(ep["images"][:T][keep], image_size))
        states.append(ep_states[keep])
        actions.append(ep_actions[keep])
        last_actions.append(np.concatenate([REST_ACTION[None], ep_actions[:-1]])[keep])
        ep_points, ep_valid = frame_keypoints(ep)
        points.append(ep_points[keep])
        point_valid.append(ep_valid[keep])
        grasp_yaw.append(frame_grasp_yaw(ep)[keep])
        pool_idx.append(pool_of_step[keep] + len(pools))
        ep_idx.append(np.full(int(keep.sum()), e, dtype=np.int64))
        pools.extend(ep_pools)
        has_task.extend(pool[0] == ep.instruction for pool in ep_pools)
    return FrameTable(
        images=torch.cat(images),
        states=np.concatenate(states),
        actions=np.concatenate(actions),
        last_actions=np.concatenate(last_actions),
        points=np.concatenate(points),
        point_valid=np.concatenate(point_valid),
        grasp_yaw=np.concatenate(grasp_yaw),
        pool_of_frame=np.concatenate(pool_idx),
        pools=pools,
        pool_has_task=np.array(has_task, dtype=bool),
        episode_of_frame=np.concatenate(ep_idx),
        episode_names=[ep.name for ep in episodes],
    )


@dataclass
class Augment:
    """Batched image augmentation.

    crop_scale: smallest crop area (fraction of the image) of the random resized crop;
    the crop is square, placed uniformly inside the image and resized back.
    brightness, contrast, saturation: jitter strength d, factors drawn from [1 - d, 1 + d].
    """

    crop_scale: float = 0.9
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2

    def __call__(
        self, images: torch.Tensor, generator: torch.Generator, points: torch.Tensor | None = None
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """``(B, 3, S, S)`` uint8 -> augmented ``(B, 3, S, S)`` float in [0, 1].

        With ``points (B, K, 2)`` in normalised image units, also returns them moved with
        the crop (``(in - offset) / side``), so keypoint targets stay on their pixels.
        """
        x = images.float() / 255.0
        B = x.shape[0]

        def uniform(low: float, high: float) -> torch.Tensor:
            return low + (high - low) * torch.rand(B, generator=generator)

        side = uniform(self.crop_scale**0.5, 1.0)
        tx, ty = (1 - side) * uniform(-1, 1), (1 - side) * uniform(-1, 1)
        theta = torch.zeros(B, 2, 3)
        theta[:, 0, 0], theta[:, 1, 1], theta[:, 0, 2], theta[:, 1, 2] = side, side, tx, ty
        grid = F.affine_grid(theta, list(x.shape), align_corners=False)
        x = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
        x = x * uniform(1 - self.brightness, 1 + self.brightness).view(B, 1, 1, 1)
        gray = (0.299 * x[:, 0] + 0.587 * x[:, 1] + 0.114 * x[:, 2])[:, None]
        mean = gray.mean((2, 3), keepdim=True)
        x = (x - mean) * uniform(1 - self.contrast, 1 + self.contrast).view(B, 1, 1, 1) + mean
        x = (x - gray) * uniform(1 - self.saturation, 1 + self.saturation).view(B, 1, 1, 1) + gray
        x = x.clamp_(0.0, 1.0)
        if points is None:
            return x
        return x, (points - torch.stack([tx, ty], -1)[:, None]) / side[:, None, None]


class FrameDataset(Dataset):
    """Map-style dataset of tokenised frames with batched fetching (``__getitems__``).

    A fetched batch is a dict: ``images (B, 3, S, S)`` float in [0, 1], ``tokens (B, L)``
    int64, ``states (B, 7)`` and ``last_actions (B, 7)`` float32, ``bins (B, 7)`` int64, ``points
    (B, 3, 2)`` float32 (moved with the augmentation's crop), ``point_valid (B, 3)`` bool and
    ``grasp_axis (B, 2)`` float32 (`steerlab.policy.model.grasp_axis` of `frame_grasp_yaw`).
    ``seed`` drives the command draws and the augmentation; ``augment=None`` serves the plain
    images. ``forget_last`` is the chance that a frame's previous action is replaced by
    `REST_ACTION` (so the network cannot lean on copying it: the copycat problem of
    history-conditioned cloning). ``keypoint_forcing`` is the chance that a frame also carries
    ``head_points (B, 3, 2)``: its true keypoints, for the head to read in place of the network's
    own (NaN where not forced or not valid; no key at 0), and ``head_axis (B, 2)``, its grasp axis
    likewise. ``task_share`` is the chance that a frame whose pool holds the task instruction gets
    it, instead of a uniform draw from the pool (0: the paper's uniform draw).
    """

    def __init__(
        self,
        table: FrameTable,
        command_tokenizer: CommandTokenizer,
        action_tokenizer: ActionTokenizer,
        seed: int,
        augment: Augment | None = None,
        forget_last: float = 0.0,
        keypoint_forcing: float = 0.0,
        task_share: float = 0.0,
    ):
        self.table = table
        self.augment = augment
        self.forget_last = float(forget_last)
        self.keypoint_forcing = float(keypoint_forcing)
        self.task_share = float(task_share)
        self.generator = torch.Generator().manual_seed(int(seed))
        texts = [t for pool in table.pools for t in pool]
        self.command_tokens = torch.as_tensor(command_tokenizer.encode_batch(texts))
        sizes = np.array([len(pool) for pool in table.pools], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self.pool_start = torch.as_tensor(starts[table.pool_of_frame])
        self.pool_size = torch.as_tensor(sizes[table.pool_of_frame])
        self.has_task = torch.as_tensor(table.pool_has_task[table.pool_of_frame])
        self.states = torch.as_tensor(table.states)
        self.last_actions = torch.as_tensor(table.last_actions)
        self.points = torch.as_tensor(table.points)
        self.point_valid = torch.as_tensor(table.point_valid)
        self.grasp_axis = grasp_axis(torch.as_tensor(table.grasp_yaw))
        self.bins = torch.as_tensor(action_tokenizer.encode(table.actions))

    def __len__(self) -> int:
        return len(self.table)

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(indices, dtype=torch.long)
        pick = (torch.rand(len(idx), generator=self.generator) * self.pool_size[idx]).long()
        if self.task_share:
            task = (
                torch.rand(len(idx), generator=self.generator) < self.task_share
            ) & self.has_task[idx]
            pick = torch.where(task, 0, pick)
        images, points, last = self.table.images[idx], self.points[idx], self.last_actions[idx]
        if self.forget_last:
            forget = torch.rand(len(idx), generator=self.generator) < self.forget_last
            last = torch.where(forget[:, None], torch.as_tensor(REST_ACTION), last)
        if self.augment:
            images, points = self.augment(images, self.generator, points)
        else:
            images = images.float() / 255.0
        batch = {
            "images": images,
            "tokens": self.command_tokens[self.pool_start[idx] + pick],
            "states": self.states[idx],
            "last_actions": last,
            "bins": self.bins[idx],
            "points": points,
            "point_valid": self.point_valid[idx],
            "grasp_axis": self.grasp_axis[idx],
        }
        if self.keypoint_forcing:
            forced = torch.rand(len(idx), generator=self.generator)[:, None] < self.keypoint_forcing
            batch["head_points"] = torch.where(
                (forced & self.point_valid[idx])[..., None], points, torch.nan
            )
            batch["head_axis"] = torch.where(forced, batch["grasp_axis"], torch.nan)
        return batch

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.__getitems__([index]).items()}


def collate_batch(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """DataLoader ``collate_fn`` for `FrameDataset`: its ``__getitems__`` already batched."""
    return batch
