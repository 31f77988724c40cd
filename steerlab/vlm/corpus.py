"""The procedural web corpus: seeded scenes of every kind, rendered, with their text tasks.

A corpus is the scenes of some seeds (`steerlab.vlm.scenes`), each resized to the network's
input side as the robot's frames are (`steerlab.policy.prepare_images`), and every question
`steerlab.vlm.questions.scene_questions` asks on it. Pretraining scenes take seeds from
`TRAIN_SEED` up, evaluation scenes from `EVAL_SEED` up, so the two never share a scene; a
corpus is generated on the fly (``workers`` spawned processes) and cached as one ``.npz``
under ``runs/`` keyed by its seeds and image side. Nothing is downloaded.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from steerlab.io import atomic_write
from steerlab.policy import prepare_images
from steerlab.vlm.questions import QA, scene_questions
from steerlab.vlm.scenes import SceneRenderer

CORPUS_VERSION = 3
TRAIN_SEED = 0  # pretraining scene i has seed TRAIN_SEED + i ...
EVAL_SEED = 50_000  # ... evaluation scene i has seed EVAL_SEED + i
_QUESTION_SEED = 1  # questions on scene s are drawn from default_rng([s, _QUESTION_SEED])


@dataclass
class Corpus:
    """Scenes and their questions.

    images (N, 3, S, S) uint8; seeds (N,) scene seeds; qa_scene (M,) the scene of each question;
    kinds, questions, answers, subjects (M,) its `QA` fields; points (M, 2) int16 the answer
    ``[x, y]`` of a point question, -1 otherwise.
    """

    images: torch.Tensor
    seeds: np.ndarray
    qa_scene: np.ndarray
    kinds: list[str]
    questions: list[str]
    answers: list[str]
    subjects: list[str]
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.questions)

    def texts(self) -> list[str]:
        """Every question and answer (what a vocabulary must cover)."""
        return [*self.questions, *self.answers]


def scene_seeds(split: str, count: int) -> list[int]:
    """The first ``count`` scene seeds of ``split`` ("train" or "eval")."""
    base = {"train": TRAIN_SEED, "eval": EVAL_SEED}
    if split not in base:
        raise ValueError(f"scene_seeds: split must be 'train' or 'eval', got {split!r}")
    if split == "train" and count > EVAL_SEED - TRAIN_SEED:
        raise ValueError(f"scene_seeds: at most {EVAL_SEED - TRAIN_SEED} training scenes")
    return list(range(base[split], base[split] + count))


def _render_chunk(seeds: Sequence[int], image_size: int) -> tuple[np.ndarray, list[list[QA]]]:
    renderer = SceneRenderer()
    try:
        renders, qas = [], []
        for s in seeds:
            scene = renderer.render(s)
            renders.append(scene.image)
            qas.append(scene_questions(scene, np.random.default_rng([s, _QUESTION_SEED])))
    finally:
        renderer.close()
    images = [
        prepare_images(np.stack(renders[i : i + 256]), image_size)
        for i in range(0, len(renders), 256)
    ]
    return torch.cat(images).numpy(), qas


def build_corpus(seeds: Sequence[int], image_size: int = 64, workers: int = 1) -> Corpus:
    """Render the scenes of ``seeds`` and ask their questions (``workers`` processes)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("build_corpus: no scene seeds given")
    if workers <= 1:
        images, qas = _render_chunk(seeds, image_size)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        step = -(-len(seeds) // workers)
        chunks = [seeds[i : i + step] for i in range(0, len(seeds), step)]
        with ProcessPoolExecutor(len(chunks), mp_context=mp.get_context("spawn")) as pool:
            parts = list(pool.map(_render_chunk, chunks, [image_size] * len(chunks)))
        images = np.concatenate([im for im, _ in parts])
        qas = [q for _, qs in parts for q in qs]
    rows = [(i, q) for i, qs in enumerate(qas) for q in qs]
    return Corpus(
        images=torch.from_numpy(images),
        seeds=np.asarray(seeds, dtype=np.int64),
        qa_scene=np.array([i for i, _ in rows], dtype=np.int64),
        kinds=[q.kind for _, q in rows],
        questions=[q.question for _, q in rows],
        answers=[q.answer for _, q in rows],
        subjects=[q.subject for _, q in rows],
        points=np.array([q.point or (-1, -1) for _, q in rows], dtype=np.int16).reshape(-1, 2),
    )


def save_corpus(path: str | os.PathLike, corpus: Corpus) -> Path:
    """Write ``corpus`` atomically as one ``.npz``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = {
        "version": CORPUS_VERSION,
        "kinds": corpus.kinds,
        "questions": corpus.questions,
        "answers": corpus.answers,
        "subjects": corpus.subjects,
    }
    arrays = {
        "images": corpus.images.numpy(),
        "seeds": corpus.seeds,
        "qa_scene": corpus.qa_scene,
        "points": corpus.points,
        "text": np.frombuffer(json.dumps(text).encode(), dtype=np.uint8),
    }
    atomic_write(path, lambda f: np.savez(f, **arrays))
    return path


def read_corpus(path: str | os.PathLike) -> Corpus:
    """A corpus written by `save_corpus`; ValueError for another version or a damaged file."""
    try:
        with np.load(path) as z:
            text = json.loads(z["text"].tobytes().decode())
            arrays = {k: z[k] for k in ("images", "seeds", "qa_scene", "points")}
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"corpus {str(path)!r} is unreadable: {exc}") from exc
    if text.get("version") != CORPUS_VERSION:
        raise ValueError(
            f"corpus {str(path)!r} has version {text.get('version')!r}; this steerlab writes "
            f"{CORPUS_VERSION} (delete it to regenerate)"
        )
    return Corpus(
        images=torch.from_numpy(arrays["images"]),
        seeds=arrays["seeds"],
        qa_scene=arrays["qa_scene"],
        kinds=text["kinds"],
        questions=text["questions"],
        answers=text["answers"],
        subjects=text["subjects"],
        points=arrays["points"],
    )


def cached_corpus(
    folder: str | os.PathLike, split: str, count: int, image_size: int = 64, workers: int = 1
) -> Corpus:
    """The corpus of ``split``'s first ``count`` scenes, from ``folder``'s cache or rendered and
    cached there (``<split>-<count>-<image_size>px-v<CORPUS_VERSION>.npz``)."""
    path = Path(folder) / f"{split}-{count}-{image_size}px-v{CORPUS_VERSION}.npz"
    if path.is_file():
        return read_corpus(path)
    corpus = build_corpus(scene_seeds(split, count), image_size, workers)
    save_corpus(path, corpus)
    return corpus
