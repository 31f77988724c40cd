"""Labelling a dataset: segments, command pools and rationales per episode, written to labels.json.

``labels.json`` = ``{"format_version": 2, "episodes": {name: [segment, ...]}, "episode_digests":
{name: digest}, "seed", "stats": {...}}`` with each segment ``{"subtask", "start", "end",
"commands", "styles", "rationale"}``: the subtask label, action steps ``[start, end)``, the pool
(task instruction and subtask label included, as the paper's recipe) with the style of each
entry, and why this subtask comes next. An episode that starts with a steering detour
(`steerlab.data.record_episode`) starts with a detour segment: ``"detour": true``, empty subtask
and rationale, a pool of its motion and trace only (`detour_pool`); a detour with the object in
hand (``held_detour``) is one more such segment, and so is each still run said "stop" after a
detour (detours come first). `frame_commands` fixes one
command per step, drawn uniformly from its segment's pool (the paper's recipe; the LeRobot export
writes these); policy training draws afresh every time a frame is used
(`steerlab.policy.FrameDataset`, which gives the task label a larger share). No text that names a
held-out object is written: an episode whose instruction names one is skipped, any other such
text is dropped, both counted. ``episode_digests`` holds the `steerlab.io.file_digest` of every
episode file the labeller saw (skipped ones too): `read_labels` refuses labels whose episodes
have changed, come or gone since.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

import os
import re
import warnings
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from steerlab.commands.features import MotionThresholds, extract_features
from steerlab.commands.generate import detour_pool, segment_pool
from steerlab.commands.grammar import render
from steerlab.commands.lexer import CommandSyntaxError
from steerlab.commands.paraphrase import Paraphraser, paraphrase_pool
from steerlab.commands.parser import parse
from steerlab.commands.rationales import rationale
from steerlab.commands.stats import LabelStats, compute_stats
from steerlab.data import Episode, EpisodeError, load_episodes
from steerlab.io import file_digest, read_json, write_json

LABELS_FILE = "labels.json"
FORMAT_VERSION = 2  # 2: episode_digests


class LabelsError(ValueError):
    """``labels.json`` is malformed or disagrees with the episodes; names the file and the field."""


def default_held_out() -> tuple[str, ...]:
    """Names of the semantic split's held-out objects, from the sim catalogue."""
    from steerlab.sim.catalog import HELD_OUT_NAMES

    return tuple(HELD_OUT_NAMES)


class HeldOutFilter:
    """``filter(text)`` is true when ``text`` names one of ``names`` (whole words; "_" read as
    space)."""

    def __init__(self, names: Iterable[str]):
        phrases = sorted(
            {n.replace("_", " ").lower().strip() for n in names if n.strip()}, key=len, reverse=True
        )
        self.names = tuple(phrases)
        self._re = (
            re.compile(r"\b(?:" + "|".join(re.escape(p) for p in phrases) + r")s?\b")
            if phrases
            else None
        )

    def __call__(self, text: str) -> bool:
        return bool(self._re and self._re.search(text.lower()))


def episode_rng(seed: int, name: str) -> np.random.Generator:
    """The generator for one episode: fixed by (seed, episode name), independent of order."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def label_episode(
    ep: Episode,
    rng: np.random.Generator,
    paraphraser: Paraphraser | None = None,
    held_out: HeldOutFilter | None = None,
    thresholds: MotionThresholds = MotionThresholds(),
) -> tuple[list[dict], dict[str, int]]:
    """Segments of one episode as labels.json entries, and counters of what was dropped.

    Raises `EpisodeError` (naming the episode and the field) for a malformed episode or an
    instruction outside the command grammar.
    """
    held_out = held_out or HeldOutFilter(())
    features = extract_features(ep, thresholds)
    try:
        parse(features.instruction)
    except CommandSyntaxError as exc:
        raise EpisodeError(
            f"episode {ep.name!r}: meta['task']['instruction'] is not a command: {exc}"
        ) from None
    counters = {"dropped_paraphrases": 0, "dropped_held_out": 0, "skipped_segments": 0}
    pool_rng, why_rng, paraphrase_rng, detour_rng = rng.spawn(
        4
    )  # a paraphraser does not shift the pools' draws
    out = []
    for detour in ep.detours:
        pool = [(t, s) for t, s in detour_pool(features, detour, detour_rng) if not held_out(t)]
        out.append(
            {
                "subtask": "",
                "start": detour["start"],
                "end": detour["end"],
                "detour": True,
                "commands": [t for t, _ in pool],
                "styles": [s for _, s in pool],
                "rationale": "",
            }
        )
    for k, seg in enumerate(features.segments):
        label = render(seg.label())
        if held_out(label):  # a segment about a held-out object: nothing of it may be written
            counters["dropped_held_out"] += 1
            continue
        pool = segment_pool(features, seg, ep.meta["task"], pool_rng)
        if paraphraser is not None:
            pool, dropped = paraphrase_pool(pool, paraphraser, paraphrase_rng)
            counters["dropped_paraphrases"] += dropped
        kept = [(text, style) for text, style in pool if not held_out(text)]
        counters["dropped_held_out"] += len(pool) - len(kept)
        why = rationale(features, k, why_rng, hide=held_out)
        if held_out(why):
            counters["dropped_held_out"] += 1
            why = ""
        out.append(
            {
                "subtask": label,
                "start": seg.start,
                "end": seg.end,
                "commands": [t for t, _ in kept],
                "styles": [s for _, s in kept],
                "rationale": why,
            }
        )
    counters["skipped_segments"] = len(ep.meta["subtasks"]) - len(features.segments)
    return out, counters


def label_episodes(
    episodes: Iterable[Episode],
    seed: int = 0,
    paraphraser: Paraphraser | None = None,
    held_out: Iterable[str] | None = None,
    thresholds: MotionThresholds = MotionThresholds(),
) -> tuple[dict[str, list[dict]], LabelStats]:
    """Label episodes in memory: ``({episode name: segments}, stats)``.

    ``held_out`` defaults to the catalogue's held-out objects; episodes whose instruction
    names one are skipped with a warning.
    """
    check = HeldOutFilter(default_held_out() if held_out is None else held_out)
    labels: dict[str, list[dict]] = {}
    totals = {
        "skipped_episodes": 0,
        "skipped_segments": 0,
        "dropped_paraphrases": 0,
        "dropped_held_out": 0,
    }
    for ep in episodes:
        if ep.name in labels:
            raise EpisodeError(f"episode {ep.name!r} appears twice")
        instruction = (
            ep.meta.get("task", {}).get("instruction", "")
            if isinstance(ep.meta.get("task"), dict)
            else ""
        )
        if check(instruction):
            warnings.warn(
                f"episode {ep.name!r}: the instruction names a held-out object; skipped",
                stacklevel=2,
            )
            totals["skipped_episodes"] += 1
            continue
        segments, counters = label_episode(
            ep, episode_rng(seed, ep.name), paraphraser, check, thresholds
        )
        for key, n in counters.items():
            totals[key] += n
        labels[ep.name] = segments
    return labels, compute_stats(labels, **totals)


def label_dataset(
    folder: str | os.PathLike,
    seed: int = 0,
    paraphraser: Paraphraser | None = None,
    held_out: Iterable[str] | None = None,
) -> LabelStats:
    """Label every episode of ``folder`` and write ``folder/labels.json`` atomically, with the
    digests of the episode files it read."""
    digests = episode_digests(folder)
    labels, stats = label_episodes(load_episodes(folder), seed, paraphraser, held_out)
    write_json(
        Path(folder) / LABELS_FILE,
        {
            "format_version": FORMAT_VERSION,
            "seed": seed,
            "episodes": labels,
            "episode_digests": digests,
            "stats": stats.to_dict(),
        },
    )
    return stats


def episode_digests(folder: str | os.PathLike) -> dict[str, str]:
    """``{episode name: steerlab.io.file_digest}`` of every ``episode_*.npz`` in ``folder``."""
    return {p.stem: file_digest(p) for p in sorted(Path(folder).glob("episode_*.npz"))}


def read_labels(folder: str | os.PathLike) -> dict:
    """The labels.json document of ``folder``, checked against the episode files there.

    FileNotFoundError if it is missing; `LabelsError` if it is not JSON, of another format, or
    does not match the episodes (one changed, added or removed since labelling: the first such
    is named, with the command that relabels).
    """
    path = Path(folder) / LABELS_FILE
    relabel = f"relabel with `steerlab label {folder}`"
    doc = read_json(
        path,
        "labels file",
        LabelsError,
        hint=f"; label the episodes first: `steerlab label {folder}` (label_dataset)",
    )
    version = doc.get("format_version") if isinstance(doc, dict) else None
    if version == 1:
        raise LabelsError(
            f"labels file {str(path)!r} has format_version 1, which records no episode digests "
            f"to check it against the episodes: {relabel}"
        )
    if version != FORMAT_VERSION or not all(
        isinstance(doc.get(k), dict) for k in ("episodes", "episode_digests")
    ):
        raise LabelsError(
            f"labels file {str(path)!r} has format_version {version!r}: want format_version "
            f"{FORMAT_VERSION} with 'episodes' and 'episode_digests' objects ({relabel})"
        )
    labelled, now = doc["episode_digests"], episode_digests(folder)
    for name in sorted(labelled.keys() | now.keys()):
        if name not in labelled:
            problem = f"{name}.npz is not in it (collected after labelling)"
        elif name not in now:
            problem = f"{name}.npz, which it labelled, is gone"
        elif labelled[name] != now[name]:
            problem = (
                f"{name}.npz changed since it was labelled (digest {now[name]}, "
                f"labelled {labelled[name]})"
            )
        else:
            continue
        raise LabelsError(
            f"labels file {str(path)!r} does not match the episodes: {problem}; {relabel}"
        )
    return doc


def frame_commands(
    segments: list[dict], num_steps: int, instruction: str, rng: np.random.Generator
) -> list[str]:
    """One command per action step, drawn uniformly from its segment's pool; the instruction
    elsewhere."""
    out = [instruction] * num_steps
    for seg in segments:
        pool = seg["commands"] or [instruction]
        picks = rng.integers(len(pool), size=max(0, min(seg["end"], num_steps) - seg["start"]))
        for t, i in zip(range(seg["start"], seg["end"]), picks):
            out[t] = pool[i]
    return out
