"""Pretraining the tiny VLM on the web corpus with next-token loss.

``pretrain_vlm(VLMConfig(...))`` renders (or reads from its cache) the corpus of the first
``scenes`` training seeds, holds out whole scenes for validation, trains `TinyVLM` on
``<bos> answer <eos>`` targets given the image and the question, and writes one checkpoint
(`steerlab.vlm.save_vlm`); the loop and schedule are `steerlab.policy.trainer`'s, the command
line is ``steerlab pretrain-vlm``. Each step draws questions with the weights of
``kind_weights`` (by question kind). Coordinate tokens are trained against a Gaussian over
neighbouring values (``coord_sigma``, `token_loss`), so a near miss costs less than a far one.
Besides the losses, the history records the validation questions' teacher-forced pointing
error (``val_point_px``, `point_errors`).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from steerlab.conventions import pixels_to_unit
from steerlab.policy import Augment, trainer
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.vlm.checkpoint import save_vlm
from steerlab.vlm.corpus import CORPUS_VERSION, EVAL_SEED, Corpus, cached_corpus
from steerlab.vlm.model import TinyVLM, TinyVLMConfig, cell_centres
from steerlab.vlm.questions import QUESTION_KINDS, question_words
from steerlab.vlm.scenes import RENDER_SIZE
from steerlab.vlm.vocab import VLMVocab

DEFAULT_WEIGHTS = {"point": 0.7, "on": 0.15, "count": 0.15}


@dataclass
class VLMConfig(trainer.RunConfig):
    """Everything a pretraining run depends on; stored in the checkpoint.

    The `steerlab.policy.trainer.RunConfig` fields (defaults below), and:

    data: the corpus cache folder (the corpus is rendered there when absent).
    scenes: training-seed scenes in the corpus (a share ``val_fraction`` held out).
    workers: processes that render the corpus.
    kind_weights: how often each question kind is drawn (normalised).
    coord_sigma: width (in coordinate values, of 256) of the soft target of a coordinate token.
    point_weight: weight of the grounding head's loss on pointing questions (`heat_loss`).
    point_forcing: chance that a pointing question's decoder reads the true point instead of
        the grounding head's (so it learns to read points before the head finds them).
    augment: as there, with no crop by default: a crop would move the objects off their points.
    net: `TinyVLMConfig` overrides.
    """

    data: str = "runs/vlm/corpus"
    out: str = "runs/vlm/vlm.pt"
    steps: int = 1800
    batch_size: int = 48
    lr: float = 2e-3
    warmup_steps: int = 100
    val_every: int = 500
    val_frames: int = 768
    augment: dict | None = field(default_factory=lambda: {"crop_scale": 1.0})
    scenes: int = 4000
    workers: int = 1
    kind_weights: dict = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    coord_sigma: float = 3.0
    point_weight: float = 1.0
    point_forcing: float = 0.5
    net: dict = field(default_factory=dict)

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.scenes, int) or not 2 <= self.scenes <= EVAL_SEED:
            raise ValueError(
                f"VLMConfig.scenes must be an int in 2..{EVAL_SEED}, got {self.scenes!r}"
            )
        unknown = sorted(set(self.kind_weights) - set(QUESTION_KINDS))
        if unknown or not any(v > 0 for v in self.kind_weights.values()):
            raise ValueError(
                f"VLMConfig.kind_weights: want positive weights of {QUESTION_KINDS}, got "
                f"{self.kind_weights}"
            )
        if self.coord_sigma < 0 or self.point_weight < 0 or not 0 <= self.point_forcing <= 1:
            raise ValueError(
                "VLMConfig: coord_sigma and point_weight must be >= 0 and point_forcing in [0, 1], "
                f"got {self.coord_sigma}, {self.point_weight}, {self.point_forcing}"
            )


def token_loss(logits: torch.Tensor, targets: torch.Tensor, coord_sigma: float) -> torch.Tensor:
    """Mean next-token loss of ``(B, T, V)`` logits (predicting ``targets[:, 1:]``) over non-pad
    targets.

    Word targets are one-hot; a coordinate target ``v`` is a Gaussian over values
    ``0..255`` centred on ``v`` with width ``coord_sigma`` (0: one-hot).
    """
    logp = F.log_softmax(logits[:, :-1].float(), -1)
    target = targets[:, 1:]
    keep = target != 0
    nll = -logp.gather(-1, target[..., None])[..., 0]
    is_coord = (target >= COORD_OFFSET) & (target < COORD_OFFSET + NUM_COORDS)
    if coord_sigma > 0 and is_coord.any():
        value = (target[is_coord] - COORD_OFFSET).float()
        grid = torch.arange(NUM_COORDS, dtype=torch.float32)
        soft = torch.softmax(-0.5 * ((grid - value[:, None]) / coord_sigma) ** 2, -1)
        nll[is_coord] = -(soft * logp[is_coord][:, COORD_OFFSET : COORD_OFFSET + NUM_COORDS]).sum(
            -1
        )
    return (nll * keep).sum() / keep.sum().clamp(min=1)


class QuestionDataset:
    """Tokenised corpus questions served in batches.

    ``batch(rows)`` returns ``images (B, 3, S, S)`` float in [0, 1], ``tasks (B, Lq)`` the
    question ids, ``targets (B, L)`` int64 ``<bos> answer <eos>`` (``L`` the longest of the
    batch), ``points (B, 2)`` a pointing answer in unit coordinates and ``has_point (B,)``.
    ``rows`` index ``corpus``'s questions; ``seed`` drives the colour jitter.
    """

    def __init__(
        self,
        corpus: Corpus,
        vocab: VLMVocab,
        task_len: int,
        seed: int,
        augment: Augment | None = None,
    ):
        self.corpus, self.augment = corpus, augment
        self.generator = torch.Generator().manual_seed(int(seed))
        self.tasks = torch.as_tensor(
            np.stack([vocab.encode_prompt(q, task_len) for q in corpus.questions])
        )
        self.targets = torch.as_tensor(np.stack([vocab.encode_answer(a) for a in corpus.answers]))
        self.scene = torch.as_tensor(corpus.qa_scene)
        self.points = pixels_to_unit(torch.as_tensor(corpus.points, dtype=torch.float32))
        self.has_point = torch.as_tensor(corpus.points[:, 0] >= 0)

    def batch(self, rows) -> dict[str, torch.Tensor]:
        rows = torch.as_tensor(rows, dtype=torch.long)
        images = self.corpus.images[self.scene[rows]]
        targets = self.targets[rows]
        length = int((targets != 0).sum(1).max())
        return {
            "images": self.augment(images, self.generator)
            if self.augment
            else images.float() / 255.0,
            "tasks": self.tasks[rows],
            "targets": targets[:, :length],
            "points": self.points[rows],
            "has_point": self.has_point[rows],
        }


def heat_loss(heat: torch.Tensor, points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of ``(B, G, G)`` heat logits against a Gaussian (one cell wide) round the
    ``(B, 2)`` unit-coordinate points, over the ``valid (B,)`` rows (0 when none is)."""
    if not valid.any():
        return heat.sum() * 0.0
    heat, points = heat[valid], points[valid]
    G = heat.shape[-1]
    c = cell_centres(G)
    d2 = (c[None, None, :] - points[:, 0, None, None]) ** 2 + (
        c[None, :, None] - points[:, 1, None, None]
    ) ** 2
    target = torch.softmax(-d2.flatten(1) / (2 * (2 / G) ** 2), 1)
    return -(target * F.log_softmax(heat.flatten(1), 1)).sum(1).mean()


def batch_loss(net: TinyVLM, b: dict, cfg: VLMConfig, generator: torch.Generator | None = None):
    """Token loss + ``point_weight`` x the grounding head's point loss on pointing questions;
    with a ``generator``, ``point_forcing`` of them read the true point."""
    where = None
    if net.cfg.ground and generator is not None:
        force = b["has_point"] & (
            torch.rand(len(b["has_point"]), generator=generator) < cfg.point_forcing
        )
        where = torch.where(force[:, None], b["points"], torch.nan)
    logits, heat = net.forward_grounded(b["images"], b["tasks"], b["targets"], where=where)
    loss = token_loss(logits, b["targets"], cfg.coord_sigma)
    if heat is not None and cfg.point_weight:
        loss = loss + cfg.point_weight * heat_loss(heat, b["points"], b["has_point"])
    return logits, loss


def _batches(data: QuestionDataset, rows: np.ndarray, cfg: VLMConfig) -> Iterator[dict]:
    """Endless batches of questions drawn from ``rows`` with the kind weights, seeded."""
    kinds = [data.corpus.kinds[r] for r in rows]
    count = Counter(kinds)
    total = sum(cfg.kind_weights.get(k, 0.0) for k in count)
    weights = torch.tensor([cfg.kind_weights.get(k, 0.0) / total / count[k] for k in kinds])
    generator = torch.Generator().manual_seed(trainer.train_seed(cfg.seed))
    rows = torch.as_tensor(rows)
    while True:
        pick = torch.multinomial(weights, cfg.batch_size, replacement=True, generator=generator)
        yield data.batch(rows[pick])


def point_errors(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Pixel errors ``(P,)`` of the teacher-forced point answers among ``targets (B, T)``: for
    each row holding one ``[x, y]``, the distance between it and the argmax coordinates of the
    ``(B, T, V)`` logits that predict them."""
    is_coord = (targets >= COORD_OFFSET) & (targets < COORD_OFFSET + NUM_COORDS)
    rows = torch.nonzero(is_coord.sum(1) == 2).flatten()
    if not len(rows):
        return torch.zeros(0)
    at = is_coord[rows].nonzero()[:, 1].view(-1, 2)  # (P, 2) target positions of x and y
    truth = targets[rows[:, None], at] - COORD_OFFSET
    coords = logits[rows[:, None], at - 1, COORD_OFFSET : COORD_OFFSET + NUM_COORDS]
    return (coords.argmax(-1) - truth).float().norm(dim=1)


def _validate(
    net: TinyVLM, data: QuestionDataset, rows: np.ndarray, cfg: VLMConfig, points: list
) -> float:
    """Validation loss of the first ``val_frames`` of ``rows``; appends the teacher-forced
    pointing errors' mean (px) to ``points``."""
    net.eval()
    total, count, errors = 0.0, 0, []
    with torch.no_grad():
        for start in range(0, min(len(rows), cfg.val_frames), 128):
            b = data.batch(rows[start : min(start + 128, cfg.val_frames)])
            logits, _ = batch_loss(net, b, cfg)
            total += token_loss(logits, b["targets"], cfg.coord_sigma).item() * len(logits)
            count += len(logits)
            errors.append(point_errors(logits, b["targets"]))
    net.train()
    points.append(float(torch.cat(errors).mean()) if errors else float("nan"))
    return total / max(count, 1)


def pretrain_vlm(config: VLMConfig) -> Path:
    """Pretrain per ``config``; returns the checkpoint path."""
    cfg = config
    started = time.perf_counter()
    trainer.set_threads(cfg.num_threads)
    corpus = cached_corpus(cfg.data, "train", cfg.scenes, cfg.image_size, cfg.workers)
    corpus_seconds = time.perf_counter() - started
    train_scenes, val_scenes = trainer.split_episodes(
        [str(s) for s in corpus.seeds], cfg.val_fraction, cfg.seed
    )
    is_val = np.isin(corpus.qa_scene, val_scenes)
    train_rows, val_rows = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    vocab = VLMVocab.from_texts(corpus.texts(), question_words())
    task_len = max(len(vocab.ids(q)) for q in corpus.questions) + 4
    torch.manual_seed(cfg.seed)
    net = TinyVLM(
        TinyVLMConfig(
            vocab_size=vocab.size,
            max_len=vocab.max_len,
            task_len=task_len,
            image_size=cfg.image_size,
            **cfg.net,
        )
    )
    augment = None if cfg.augment is None else Augment(**cfg.augment)
    data = QuestionDataset(corpus, vocab, task_len, trainer.train_seed(cfg.seed), augment)
    val_data = QuestionDataset(corpus, vocab, task_len, cfg.seed)
    trainer.check_batch(cfg, len(train_rows))
    points: list[float] = []
    forcing = torch.Generator().manual_seed(trainer.train_seed(cfg.seed) + 1)
    history, train_seconds = trainer.fit(
        cfg,
        net,
        lambda b: batch_loss(net, b, cfg, forcing)[1],
        _batches(data, train_rows, cfg),
        (lambda step: _validate(net, val_data, val_rows, cfg, points)) if len(val_rows) else None,
        desc="vlm",
    )
    history["val_point_px"] = [[step, px] for (step, _), px in zip(history["val"], points)]
    info = trainer.run_info(
        net,
        started,
        train_seconds,
        corpus_seconds=corpus_seconds,
        train_questions=len(train_rows),
        val_questions=len(val_rows),
        train_scenes=len(train_scenes),
        val_scenes=len(val_scenes),
        threads=torch.get_num_threads(),
    )
    corpus_info = {
        "version": CORPUS_VERSION,
        "scenes": cfg.scenes,
        "seeds": [int(corpus.seeds[0]), int(corpus.seeds[-1])],
        "render_size": RENDER_SIZE,
        "image_size": cfg.image_size,
    }
    return save_vlm(cfg.out, net, vocab, corpus_info, asdict(cfg), history, info)
