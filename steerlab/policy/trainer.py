"""The trainer core the policy and the reasoner share: config, split, loop, checkpoint files.

`steerlab.policy.training` and `steerlab.reasoner.training` build their data and network,
then hand `fit` a stream of batches, a loss and a validation pass, and write what it returns
with `write_checkpoint`; their loaders read it back with `read_checkpoint`. Their configs
(`TrainConfig`, `ReasonerConfig`) extend `RunConfig`.
"""

from __future__ import annotations

import codecs
import json
import math
import os
import platform
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from steerlab import runtime
from steerlab.io import atomic_write

#: offset of a run's training-draw seeds from its validation draws' (`train_seed`)
TRAIN_SEED_STRIDE = 7919
#: what rebuilding a config, tokenizer or vocabulary from a bad saved state raises
BAD_STATE = (TypeError, ValueError, KeyError)


@dataclass
class RunConfig:
    """What every training run depends on; stored in the checkpoint. Each trainer's config adds
    its own fields and sets the defaults of steps, batch_size, lr, warmup_steps, val_every,
    val_frames and augment.

    data: dataset folder (``episode_*.npz`` and ``labels.json``). out: checkpoint path to write.
    steps: optimiser steps. batch_size: frames per step, over all processes.
    lr, weight_decay: AdamW; the rate warms up linearly for ``warmup_steps``, then follows a
        cosine down to ``lr * final_lr_fraction`` (`lr_factor`). grad_clip: max grad norm.
    val_every: steps between validation passes (one always runs at the end);
        val_frames: at most this many validation frames per pass.
    augment: `steerlab.policy.Augment` overrides for the training frames; ``None`` turns
        augmentation off.
    seed: seeds the split, initialisation, command draws and augmentation.
    val_fraction: share of episodes held out (at least one when there are two or more).
    log_every: steps between training-loss records in the history.
    image_size: side of the square network input in pixels.
    only_successful: train on successful demonstrations only.
    max_episodes: use at most this many episodes (first by name), for quick runs.
    num_threads: torch CPU threads per process, 1..os.cpu_count() (None: `set_threads` picks).
    progress: show a tqdm progress bar (rank 0 only).
    """

    data: str
    out: str
    steps: int
    batch_size: int
    lr: float
    warmup_steps: int
    val_every: int
    val_frames: int
    augment: dict | None
    weight_decay: float = 0.01
    final_lr_fraction: float = 0.1
    grad_clip: float = 1.0
    seed: int = 0
    val_fraction: float = 0.1
    log_every: int = 10
    image_size: int = 64
    only_successful: bool = True
    max_episodes: int | None = None
    num_threads: int | None = None
    progress: bool = True

    def __post_init__(self):
        name = type(self).__name__
        for field in ("steps", "batch_size", "val_every", "val_frames", "log_every"):
            value = getattr(self, field)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}.{field} must be a positive int, got {value!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"{name}.val_fraction must lie in [0, 1), got {self.val_fraction}")


class CheckpointError(ValueError):
    """A checkpoint file is corrupt, of another format version, or does not fit the model."""


def config_from(cls: type, given: Mapping[str, Any], base: Mapping[str, Any] | None = None):
    """A ``cls`` config from ``base`` (a preset's fields, say), overridden by the JSON object of
    its fields in the file ``given["config"]`` (if any), overridden by the entries of ``given``
    that name a field and are not None (parsed command-line flags, ``vars(args)``). Raises
    ValueError for an unreadable file or unknown fields."""
    known, fields = cls.__dataclass_fields__, {}
    if given.get("config"):
        path = Path(given["config"])
        try:
            fields = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"config {str(path)!r} is unreadable: {exc}") from exc
        if not isinstance(fields, dict):
            raise ValueError(
                f"config {str(path)!r} must hold a JSON object of {cls.__name__} fields"
            )
        unknown = sorted(set(fields) - set(known))
        if unknown:
            raise ValueError(f"config {str(path)!r}: unknown {cls.__name__} fields {unknown}")
    fields = {**(base or {}), **fields}
    fields.update({k: v for k, v in given.items() if k in known and v is not None})
    return cls(**fields)


def check_batch(cfg: RunConfig, frames: int, world: int = 1) -> None:
    """Raise ValueError when ``frames`` training frames do not fill one batch of
    ``cfg.batch_size`` split over ``world`` processes."""
    if frames // world < cfg.batch_size // world:
        raise ValueError(
            f"dataset {cfg.data!r}: {frames} training frames is fewer than one batch of "
            f"{cfg.batch_size}"
        )


def split_episodes(names: list[str], val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Seeded split of episode indices into (train, validation); whole episodes are held out."""
    n = len(names)
    n_val = 0 if n < 2 or val_fraction == 0 else min(n - 1, max(1, round(n * val_fraction)))
    order = np.random.default_rng(seed).permutation(n)
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


def train_seed(seed: int, rank: int = 0) -> int:
    """Seed of process ``rank``'s training draws (commands, augmentation); validation draws use
    ``seed`` itself, so the two never share a stream."""
    return seed + TRAIN_SEED_STRIDE * (rank + 1)


def set_threads(num_threads: int | None, processes: int = 1) -> int:
    """Set torch's CPU threads for a run of ``processes`` local processes to
    `steerlab.runtime.threads` (``num_threads`` if given, else the user's choice or the idle
    CPUs shared among the processes); returns the count."""
    return runtime.use_threads(runtime.threads(num_threads, workers=processes))


def lr_factor(step: int, cfg: RunConfig) -> float:
    """Learning-rate multiplier at ``step`` (from 0): linear warm-up over ``warmup_steps``, then a
    cosine from 1 down to ``final_lr_fraction`` at ``steps``."""
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.final_lr_fraction + (1 - cfg.final_lr_fraction) * 0.5 * (
        1 + math.cos(math.pi * min(t, 1.0))
    )


def optimiser_step(
    model: nn.Module, optimizer: torch.optim.Optimizer, loss: torch.Tensor, grad_clip: float
) -> float:
    """Back-propagate ``loss``, clip the gradient norm to ``grad_clip``, step; returns the loss."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()
    return loss.item()


def fit(
    cfg: RunConfig,
    model: nn.Module,
    loss: Callable[[Any], torch.Tensor],
    batches: Iterator,
    validate: Callable[[int], float] | None = None,
    desc: str = "train",
    rank: int = 0,
    reduce: Callable[[float, int], Sequence[float]] | None = None,
) -> tuple[dict, float]:
    """Train ``model`` for ``cfg.steps`` AdamW steps under the `lr_factor` schedule.

    loss(batch) is the scalar objective of one batch from ``batches``. validate(step) returns the
    validation loss; it runs every ``val_every`` steps and at the end. reduce(loss sum, count)
    sums them over processes (DDP) before a training-loss record. A tqdm bar shows on rank 0
    when ``cfg.progress``. Returns ``({"train": [[step, mean loss since the last record]],
    "val": [[step, loss]]}, seconds in the loop)``.
    """
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, cfg))
    history: dict[str, list] = {"train": [], "val": []}
    bar = tqdm(total=cfg.steps, desc=desc, disable=not cfg.progress or rank)
    window, window_n = 0.0, 0
    started = time.perf_counter()
    model.train()
    for step in range(1, cfg.steps + 1):
        value = optimiser_step(model, optimizer, loss(next(batches)), cfg.grad_clip)
        scheduler.step()
        window, window_n = window + value, window_n + 1
        if step == 1 or step % cfg.log_every == 0 or step == cfg.steps:
            total, n = reduce(window, window_n) if reduce else (window, window_n)
            history["train"].append([step, total / n])
            bar.set_postfix(loss=f"{total / n:.3f}")
            window, window_n = 0.0, 0
        if validate is not None and (step % cfg.val_every == 0 or step == cfg.steps):
            history["val"].append([step, validate(step)])
        bar.update(1)
    bar.close()
    return history, time.perf_counter() - started


def validation_sums(
    model: nn.Module,
    dataset,
    cfg: RunConfig,
    measure: Callable[[list[int]], Sequence[float]],
    width: int,
    chunk: int,
    rank: int = 0,
    world: int = 1,
) -> np.ndarray:
    """``(width,)`` sums of ``measure(indices)`` over chunks of at most ``chunk`` frames of this
    rank's share of the first ``cfg.val_frames`` validation frames, in eval mode without grad.

    ``dataset.generator`` is re-seeded with ``cfg.seed`` first, so every pass draws the same
    commands.
    """
    dataset.generator.manual_seed(cfg.seed)
    model.eval()
    sums = np.zeros(width)
    indices = list(range(min(len(dataset), cfg.val_frames)))[rank::world]
    with torch.no_grad():
        for start in range(0, len(indices), chunk):
            sums += measure(indices[start : start + chunk])
    model.train()
    return sums


def run_info(model: nn.Module, started: float, train_seconds: float, **facts) -> dict:
    """A checkpoint's ``info``: ``facts`` (frame counts, episodes ...), timings in seconds since
    ``started`` (`time.perf_counter`), the parameter count and the versions."""
    return {
        **facts,
        "train_seconds": train_seconds,
        "total_seconds": time.perf_counter() - started,
        "num_parameters": sum(p.numel() for p in model.parameters()),
        "torch": str(torch.__version__),
        "python": platform.python_version(),
    }


def cpu_state(model: nn.Module) -> dict[str, torch.Tensor]:
    """``model``'s state dict, detached, on the CPU (what a checkpoint stores)."""
    return {k: v.detach().cpu() for k, v in model.state_dict().items()}


def write_checkpoint(path: str | os.PathLike, kind: str, version: int, payload: dict) -> Path:
    """Write ``{"format_version", "kind", **payload}`` atomically (temp file beside ``path``, then
    ``os.replace``); ``payload`` must hold only what ``torch.load(weights_only=True)`` reads."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {"format_version": version, "kind": kind, **payload}
    atomic_write(path, lambda f: torch.save(ckpt, f))
    return path


def read_checkpoint(
    path: str | os.PathLike, kind: str, version: int, keys: Sequence[str], what: str, command: str
) -> dict:
    """The checkpoint dict at ``path``, checked for ``kind``, ``version`` and ``keys``.

    what: its name in messages ("policy"); command: the one that trains a new one. Raises
    FileNotFoundError or `CheckpointError`, naming the path and the problem.
    """
    path, label = Path(path), f"{what} checkpoint {str(path)!r}"
    if not path.is_file():
        raise FileNotFoundError(f"{label} does not exist (train one with `{command}`)")
    expected = f"expected a torch .pt file (a zip archive) written by `{command}`"
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, wrong file type, unpickling refusals
        found = _describe_file(path)
        whole_zip = found.startswith("a zip")  # then torch's own reason is the news
        why = f" ({type(exc).__name__}: {str(exc).splitlines()[0][:160]})" if whole_zip else ""
        raise CheckpointError(
            f"{label} is corrupt or not a checkpoint: it is {found}; {expected}{why}"
        ) from exc
    found = ckpt.get("kind") if isinstance(ckpt, dict) else None
    if found != kind:
        holds = f"kind {found!r}" if isinstance(ckpt, dict) else f"a {type(ckpt).__name__}"
        if isinstance(ckpt, dict) and found is None:
            holds = "a dict without a 'kind'"
        if isinstance(found, str) and found.startswith("steerlab."):
            holds = f"a steerlab {found.removeprefix('steerlab.')} checkpoint ({holds})"
        raise CheckpointError(
            f"{label} is not a steerlab {what} checkpoint: it holds {holds}; expected kind "
            f"{kind!r}, written by `{command}`"
        )
    if ckpt.get("format_version") != version:
        raise CheckpointError(
            f"{label} has format_version {ckpt.get('format_version')!r}; "
            f"this steerlab reads {version} (retrain it with `{command}`)"
        )
    missing = [k for k in keys if k not in ckpt]
    if missing:
        raise CheckpointError(f"{label} lacks {missing}")
    return ckpt


def _describe_file(path: str | os.PathLike) -> str:
    """What the file at ``path`` looks like, for an error message: "an empty file", "a text file
    (starts 'abc')", "a truncated or damaged zip archive (N bytes)", "a zip archive (N bytes)" or
    "a binary file (N bytes, starts 00 01 ...)"."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(64)
    if not head:
        return "an empty file"
    if zipfile.is_zipfile(path):
        return f"a zip archive ({size} bytes)"
    if head.startswith(b"PK\x03\x04"):
        return f"a truncated or damaged zip archive ({size} bytes)"
    try:  # an incremental decoder keeps a character cut at byte 64 back instead of failing
        text = codecs.getincrementaldecoder("utf-8")().decode(head)
    except UnicodeDecodeError:
        text = ""
    if text and all(c.isprintable() or c in "\n\r\t" for c in text):
        return f"a text file ({size} bytes, starts {text[:40]!r})"
    return f"a binary file ({size} bytes, starts {head[:8].hex(' ')})"


def load_weights(net: nn.Module, ckpt: dict, what: str, path: str | os.PathLike, config: str):
    """``net`` with ``ckpt["state_dict"]`` loaded strictly; a misfit raises `CheckpointError`
    "... does not fit its <config>"."""
    with checkpoint_part(what, path, f"does not fit its {config}", (RuntimeError,)):
        net.load_state_dict(ckpt["state_dict"], strict=True)
    return net


@contextmanager
def checkpoint_part(what: str, path: str | os.PathLike, problem: str, errors=BAD_STATE):
    """Turn the ``errors`` raised inside into a `CheckpointError` "<what> checkpoint <path>
    <problem>: <error>", e.g. ``problem="has a bad config or tokenizer"``."""
    try:
        yield
    except errors as exc:
        raise CheckpointError(f"{what} checkpoint {str(path)!r} {problem}: {exc}") from exc
