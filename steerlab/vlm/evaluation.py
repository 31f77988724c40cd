"""How well the tiny VLM points and answers, on evaluation scenes no pretraining run saw.

`evaluate_vlm` asks a `PretrainedVLM` every question of an evaluation corpus (scene seeds from
`steerlab.vlm.corpus.EVAL_SEED` up) and reports, per group of `steerlab.vlm.lexicon.GROUPS`
(the robot's training kinds, the held-out kinds, the web-only kinds):

* **pointing**: "point at the <name>." for every object its kind names alone in the scene
  (``by_name``) and the corpus's own referring expressions (``by_expression``), decoded along
  the point grammar: the error in pixels of the 0..255 frame (mean, median) and the share
  within 10 px (mean ± s.e.);
* **answers**: the exact-match accuracy of every other question kind, free greedy decoding, and
  beside it (``answer_baselines``) the accuracy of always giving the kind's most frequent true
  answer ("no", "zero"), the figure an answer must beat to show it read the image.

Run it as ``steerlab eval-vlm``; it writes ``data_samples/results/vlm.json``.
"""

from __future__ import annotations

import math
import os
from collections import Counter

import numpy as np

from steerlab.io import code_version, file_digest
from steerlab.stats import mean_sem
from steerlab.vlm.answerer import PretrainedVLM
from steerlab.vlm.corpus import Corpus
from steerlab.vlm.lexicon import GROUPS, KINDS, group_of
from steerlab.vlm.questions import point_question

#: a point within this many pixels of the truth counts as a hit (the issue's aim)
HIT_PX = 10.0


def _group(subject: str) -> str:
    return group_of(subject) if subject else "any"


def _point_stats(errors: list[float]) -> dict:
    hits = mean_sem([e <= HIT_PX for e in errors])
    return {
        "n": len(errors),
        "mean_px": float(np.mean(errors)) if errors else math.nan,
        "median_px": float(np.median(errors)) if errors else math.nan,
        "within_10px": list(hits),
    }


def _in_batches(n: int, size: int):
    return [list(range(i, min(i + size, n))) for i in range(0, n, size)]


def evaluate_vlm(vlm: PretrainedVLM, corpus: Corpus, batch: int = 64) -> dict:
    """Pointing error and answer accuracy of ``vlm`` on ``corpus``, by group (see module doc)."""
    images = corpus.images.permute(0, 2, 3, 1).numpy()  # the network's input side, HWC
    rows = np.arange(len(corpus))
    point_rows = [int(r) for r in rows if corpus.kinds[r] == "point"]
    other_rows = [int(r) for r in rows if corpus.kinds[r] != "point"]
    pointing = {}
    for mode in ("by_name", "by_expression"):
        errors: dict[str, list[float]] = {g: [] for g in GROUPS}
        for chunk in _in_batches(len(point_rows), batch):
            rs = [point_rows[i] for i in chunk]
            questions = [
                point_question(KINDS[corpus.subjects[r]].name)
                if mode == "by_name"
                else corpus.questions[r]
                for r in rs
            ]
            found = vlm.point_batch([images[corpus.qa_scene[r]] for r in rs], questions)
            for r, p in zip(rs, found):
                errors[group_of(corpus.subjects[r])].append(math.dist(p, corpus.points[r]))
        pointing[mode] = {g: _point_stats(e) for g, e in errors.items()}
    correct: dict[str, dict[str, list[bool]]] = {}
    guess: dict[str, dict[str, list[bool]]] = {}
    answers_of: dict[str, Counter] = {}
    for r in other_rows:
        answers_of.setdefault(corpus.kinds[r], Counter())[corpus.answers[r]] += 1
    common = {kind: c.most_common(1)[0][0] for kind, c in answers_of.items()}
    for chunk in _in_batches(len(other_rows), batch):
        rs = [other_rows[i] for i in chunk]
        said = vlm.ask_batch(
            [images[corpus.qa_scene[r]] for r in rs], [corpus.questions[r] for r in rs]
        )
        for r, a in zip(rs, said):
            kind, group = corpus.kinds[r], _group(corpus.subjects[r])
            truth = corpus.answers[r]
            correct.setdefault(kind, {}).setdefault(group, []).append(a == truth)
            guess.setdefault(kind, {}).setdefault(group, []).append(common[kind] == truth)

    def table(hits: dict[str, dict[str, list[bool]]]) -> dict:
        return {
            kind: {g: [*mean_sem(v), len(v)] for g, v in sorted(by.items())}
            for kind, by in sorted(hits.items())
        }

    return {
        "pointing": pointing,
        "answers": table(correct),
        "answer_baselines": {
            kind: {"answer": common[kind], **table(guess)[kind]} for kind in sorted(common)
        },
        "scenes": len(corpus.seeds),
        "seeds": [int(corpus.seeds[0]), int(corpus.seeds[-1])],
        "hit_px": HIT_PX,
    }


def vlm_results(path: str | os.PathLike, corpus: Corpus, batch: int = 64) -> dict:
    """`evaluate_vlm` of the checkpoint at ``path``, with the checkpoint's name and digest, its
    pretraining facts and the code version (what ``data_samples/results/vlm.json`` holds)."""
    from steerlab.vlm.checkpoint import load_vlm_checkpoint

    ckpt, net, vocab = load_vlm_checkpoint(path)
    vlm = PretrainedVLM(net, vocab, int(ckpt["corpus"]["render_size"]), str(path))
    info = ckpt["info"]
    return {
        **evaluate_vlm(vlm, corpus, batch),
        "checkpoints": {"vlm": {"path": str(path), "digest": file_digest(path)}},
        "pretraining": {
            "corpus": ckpt["corpus"],
            "steps": ckpt["train_config"]["steps"],
            "train_seconds": info["train_seconds"],
            "total_seconds": info["total_seconds"],
            "num_parameters": info["num_parameters"],
            "val_loss": (ckpt["history"].get("val") or [[None, None]])[-1][1],
        },
        "code_version": code_version(),
    }
