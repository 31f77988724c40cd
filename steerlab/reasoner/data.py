"""Reasoner training examples: (image_t, task) -> ``RATIONALE: … COMMAND: …`` from labelled
episodes.

Every action step ``t`` inside a labelled segment (``labels.json``, see
`steerlab.commands.label_dataset`) is one frame. Its target pairs the segment's
rationale with one command drawn from the segment's pool, freshly and uniformly each
time the frame is drawn (the paper's recipe, appendix "High-level Embodied Reasoner
Training"). Steps outside every segment have no rationale and are left out. Pool
commands that the grammar rejects or that do not survive tokenisation are dropped and
counted. The non-reasoning ablation uses the same frames without the rationale.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from steerlab.data import Episode
from steerlab.policy import Augment, LabelsError, normalize_command, prepare_images
from steerlab.reasoner.text import ReasonerVocab, check_round_trip


@dataclass
class ReasonerFrames:
    """Untokenised reasoner frames of some episodes.

    images (N, 3, S, S) uint8; states (N, 7) float32; task_of_frame (N,) into ``tasks``;
    pool_of_frame (N,) into ``pools`` and ``rationales`` (one per segment); episode_of_frame (N,)
    into ``episode_names``; step_of_frame (N,) the action step; dropped: pool commands left out.
    """

    images: torch.Tensor
    states: np.ndarray
    task_of_frame: np.ndarray
    pool_of_frame: np.ndarray
    tasks: list[str]
    pools: list[list[str]]
    rationales: list[str]
    episode_of_frame: np.ndarray
    step_of_frame: np.ndarray
    episode_names: list[str]
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.pool_of_frame)

    def commands(self) -> list[str]:
        """Every distinct pool command."""
        return sorted({c for pool in self.pools for c in pool})


def _usable(command: str, parse) -> bool:
    try:
        parse(command)
    except ValueError:
        return False
    return check_round_trip(command)


def collect_reasoner_frames(
    episodes: list[Episode], labels: dict[str, list[dict]], image_size: int, parse=None
) -> ReasonerFrames:
    """Gather the labelled frames of ``episodes``; raises `LabelsError` naming a bad segment."""
    if parse is None:
        from steerlab.commands import parse
    if not episodes:
        raise ValueError("collect_reasoner_frames: no episodes given")
    images, states, task_idx, pool_idx, ep_idx, steps = [], [], [], [], [], []
    tasks, pools, rationales, dropped = [], [], [], 0
    for e, ep in enumerate(episodes):
        if ep.name not in labels:
            raise LabelsError(f"labels.json has no entry for episode {ep.name!r}")
        T = ep.num_steps
        frames = np.full(T, -1, dtype=np.int64)
        for k, seg in enumerate(labels[ep.name]):
            if seg.get("detour"):  # the arm wanders off the task: nothing for a reasoner to learn
                continue
            where = f"labels for episode {ep.name!r} segment {k}"
            if not isinstance(seg.get("rationale"), str) or not seg["rationale"].strip():
                raise LabelsError(f"{where}: field 'rationale' is missing or empty")
            if seg["end"] > T or (frames[seg["start"] : seg["end"]] >= 0).any():
                raise LabelsError(
                    f"{where}: [{seg['start']}, {seg['end']}) overlaps another or runs past {T} "
                    "actions"
                )
            seen, pool = set(), []
            for c in seg["commands"]:
                key = normalize_command(c)
                if key in seen:
                    continue
                seen.add(key)
                if _usable(key, parse):
                    pool.append(key)
                else:
                    dropped += 1
            if not pool:
                continue
            frames[seg["start"] : seg["end"]] = len(pools)
            pools.append(pool)
            rationales.append(seg["rationale"].strip())
        keep = np.flatnonzero(frames >= 0)
        if not len(keep):
            continue
        images.append(prepare_images(np.asarray(ep["images"])[keep], image_size))
        states.append(np.asarray(ep["states"], dtype=np.float32)[keep])
        tasks.append(ep.instruction)
        task_idx.append(np.full(len(keep), len(tasks) - 1, dtype=np.int64))
        pool_idx.append(frames[keep])
        ep_idx.append(np.full(len(keep), e, dtype=np.int64))
        steps.append(keep)
    if not images:
        raise LabelsError(
            "collect_reasoner_frames: no episode has a labelled segment with a usable command"
        )
    return ReasonerFrames(
        images=torch.cat(images),
        states=np.concatenate(states),
        task_of_frame=np.concatenate(task_idx),
        pool_of_frame=np.concatenate(pool_idx),
        tasks=tasks,
        pools=pools,
        rationales=rationales,
        episode_of_frame=np.concatenate(ep_idx),
        step_of_frame=np.concatenate(steps),
        episode_names=[ep.name for ep in episodes],
        dropped=dropped,
    )


class ReasonerDataset:
    """Tokenised reasoner frames served in batches; each draw picks a fresh pool command.

    ``batch(indices)`` returns ``images (B, 3, S, S)`` float in [0, 1], ``tasks (B, Lt)``
    ``states (B, 7)`` float32 and ``targets (B, L)`` int64, ``L`` the longest target of the batch.
    ``with_rationale=False`` gives the non-reasoning ablation's targets. ``seed`` drives the draws
    and the colour jitter.
    """

    def __init__(
        self,
        frames: ReasonerFrames,
        vocab: ReasonerVocab,
        task_len: int,
        seed: int,
        with_rationale: bool = True,
        augment: Augment | None = None,
    ):
        self.frames, self.augment = frames, augment
        self.generator = torch.Generator().manual_seed(int(seed))
        self.task_tokens = torch.as_tensor(
            np.stack([vocab.encode_task(t, task_len) for t in frames.tasks])
        )
        targets = [
            vocab.encode_target(c, r if with_rationale else None)
            for pool, r in zip(frames.pools, frames.rationales)
            for c in pool
        ]
        self.targets = torch.as_tensor(np.stack(targets))
        sizes = np.array([len(p) for p in frames.pools], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self.pool_start = torch.as_tensor(starts[frames.pool_of_frame])
        self.pool_size = torch.as_tensor(sizes[frames.pool_of_frame])
        self.task_of_frame = torch.as_tensor(frames.task_of_frame)
        self.states = torch.as_tensor(frames.states)

    def __len__(self) -> int:
        return len(self.frames)

    def batch(self, indices) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(indices, dtype=torch.long)
        pick = (torch.rand(len(idx), generator=self.generator) * self.pool_size[idx]).long()
        images = self.frames.images[idx]
        targets = self.targets[self.pool_start[idx] + pick]
        length = int((targets != 0).sum(1).max())  # padded to the batch's longest target only
        return {
            "images": self.augment(images, self.generator)
            if self.augment
            else images.float() / 255.0,
            "tasks": self.task_tokens[self.task_of_frame[idx]],
            "states": self.states[idx],
            "targets": targets[:, :length],
        }
