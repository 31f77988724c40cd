"""Behavioural-cloning training of the steerable policy (or its task-only baseline), 1..N processes.

``train(TrainConfig(...))`` reads a dataset folder, holds out whole episodes for
validation, trains with cross-entropy over the 7 x 256 action bins and writes one
checkpoint. The same code runs single-process or under ``torchrun`` (PyTorch DDP; gloo
on CPU, NCCL on CUDA): each rank reads ``batch_size / world_size`` frames per step from a
``DistributedSampler`` shard, so the global batch and the schedule do not depend on the
number of processes. The command line lives in `steerlab.policy.train`.

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler
from tqdm.auto import tqdm

from steerlab.data import load_episodes
from steerlab.policy.checkpoint import save_checkpoint
from steerlab.policy.frames import (
    LABELS_FILE,
    Augment,
    FrameDataset,
    collate_batch,
    collect_frames,
    load_labels,
)
from steerlab.policy.model import ModelConfig, SteerablePolicyNet
from steerlab.policy.tokens import NUM_BINS, ActionTokenizer, CommandTokenizer, split_command


@dataclass
class TrainConfig:
    """Everything a training run depends on; stored in the checkpoint.

    data: dataset folder (``episode_*.npz`` and, unless ``baseline``, ``labels.json``);
        when ``labels.json`` exists both policies train on its episodes only (the
        labeller leaves out episodes naming held-out objects).
    out: checkpoint path to write.
    baseline: train on the task instruction only (the standard, non-steerable policy).
    steps: optimiser steps. batch_size: frames per step over all processes.
    lr, weight_decay: AdamW; the rate warms up linearly for ``warmup_steps``, then
        follows a cosine down to ``lr * final_lr_fraction``. grad_clip: max grad norm.
    label_sigma: std (in bins) of the Gaussian targets of the arm dimensions (`bin_loss`);
        0 gives plain one-hot cross-entropy.
    point_weight: weight of the auxiliary keypoint loss (`point_loss`); 0 turns it off.
    forget_last: chance that a training frame's previous action is replaced by the rest action
        (`FrameDataset`).
    keypoint_forcing: chance that a training frame's head reads the true keypoints instead of
        its own (`FrameDataset`): without it the head learned to all but ignore them (moving
        the object keypoint by 1 cm moved the action by under 1 mm).
    task_share: chance that a frame gets its task instruction rather than a uniform draw from
        its pool (`FrameDataset`); 0 is the paper's uniform draw. Under it the task label, the
        least informative command, got one frame in ~13 and the steerable policy finished 34 /
        72 task-command episodes; with 0.25, 45; with 0.5, 51 (the baseline, 57). The baseline
        ignores it (its only command is the task).
    seed: seeds the split, initialisation, command draws and augmentation.
    val_fraction: share of episodes held out (at least one when there are two or more).
    val_every: steps between validation passes (one always runs at the end);
        val_frames: at most this many validation frames per pass.
    log_every: steps between training-loss records in the history.
    image_size: side of the square network input in pixels.
    model: `ModelConfig` overrides (e.g. ``{"use_state": True}``).
    augment: `Augment` overrides; ``None`` turns augmentation off.
    only_successful: train on successful demonstrations only.
    drop_noops: leave out the steps that neither move the arm nor change the gripper, but
        the episode's final ones (`steerlab.policy.frames.dropped_steps`).
    max_episodes: use at most this many episodes (first by name), for quick runs.
    device: "cpu", "cuda", "cuda:1" or "auto" (CUDA when available).
    num_threads: torch CPU threads per process (default: cores / local processes).
    progress: show a tqdm progress bar (rank 0 only).
    """

    data: str
    out: str
    baseline: bool = False
    steps: int = 3000
    batch_size: int = 64
    lr: float = 3e-3
    weight_decay: float = 0.01
    warmup_steps: int = 100
    final_lr_fraction: float = 0.1
    grad_clip: float = 1.0
    label_sigma: float = 6.0
    point_weight: float = 10.0
    forget_last: float = 0.3
    keypoint_forcing: float = 0.5
    task_share: float = 0.5
    seed: int = 0
    val_fraction: float = 0.1
    val_every: int = 250
    val_frames: int = 2048
    log_every: int = 10
    image_size: int = 64
    model: dict = field(default_factory=dict)
    augment: dict | None = field(default_factory=dict)
    only_successful: bool = True
    drop_noops: bool = True
    max_episodes: int | None = None
    device: str = "auto"
    num_threads: int | None = None
    progress: bool = True

    def __post_init__(self):
        for name in ("steps", "batch_size", "val_every", "log_every", "val_frames"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(
                    f"TrainConfig.{name} must be a positive int, got {getattr(self, name)!r}"
                )
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(
                f"TrainConfig.val_fraction must lie in [0, 1), got {self.val_fraction}"
            )
        for name in ("forget_last", "keypoint_forcing", "task_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"TrainConfig.{name} is a chance in [0, 1], got {getattr(self, name)!r}"
                )


def _success(ep) -> bool:
    result = ep.meta.get("success")
    return bool(result.get("success", False)) if isinstance(result, dict) else bool(result)


def split_episodes(names: list[str], val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Seeded split of episode indices into (train, validation); whole episodes are held out."""
    n = len(names)
    n_val = 0 if n < 2 or val_fraction == 0 else min(n - 1, max(1, round(n * val_fraction)))
    order = np.random.default_rng(seed).permutation(n)
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


def _lr_factor(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.final_lr_fraction + (1 - cfg.final_lr_fraction) * 0.5 * (
        1 + math.cos(math.pi * min(t, 1.0))
    )


def _resolve_device(name: str, local_rank: int) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"--device {name!r}: CUDA is not available on this machine (use --device cpu)"
            )
        if device.index is None:
            device = torch.device("cuda", local_rank)
    elif device.type != "cpu":
        raise ValueError(f"--device {name!r}: want cpu, cuda, cuda:N or auto")
    return device


def bin_loss(logits: torch.Tensor, bins: torch.Tensor, sigma: float = 0.0) -> torch.Tensor:
    """Mean cross-entropy of ``(B, 7, 256)`` logits against ``(B, 7)`` target bins.

    With ``sigma > 0`` the six arm dimensions' targets are Gaussians of std ``sigma`` bins
    around the target bin (a histogram loss: neighbouring bins share the credit, so
    noisy demonstrations teach a smooth, unimodal distribution); the gripper stays one-hot.
    """
    logp = logits.float().log_softmax(-1)
    if sigma <= 0:
        return F.nll_loss(logp.flatten(0, 1), bins.flatten())
    k = torch.arange(NUM_BINS, device=logits.device, dtype=torch.float32)
    soft = torch.exp(-((k - bins[:, :6, None].float()) ** 2) / (2 * sigma**2))
    arm = -(soft / soft.sum(-1, keepdim=True) * logp[:, :6]).sum(-1)
    grip = F.nll_loss(logp[:, 6], bins[:, 6], reduction="none")
    return torch.cat([arm, grip[:, None]], dim=1).mean()


def point_loss(points: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean distance (normalised image units) of ``(B, K, 2)`` keypoints to their valid targets.

    The distance, not its square: a squared loss all but stops pulling once keypoints are a
    few pixels off, and those pixels are centimetres on the table.
    """
    dist = (((points - target) ** 2).sum(-1) + 1e-6).sqrt()
    return (dist * valid).sum() / valid.sum().clamp(min=1)


def batch_loss(net, batch: dict[str, torch.Tensor], cfg: TrainConfig) -> torch.Tensor:
    """The training objective on one batch: action-bin loss + ``point_weight`` x keypoint loss."""
    logits, points = net(
        batch["images"],
        batch["tokens"],
        batch["states"],
        bins=batch["bins"],
        return_points=True,
        last_actions=batch["last_actions"],
        head_points=batch.get("head_points"),
    )
    loss = bin_loss(logits, batch["bins"], cfg.label_sigma)
    if cfg.point_weight:
        loss = loss + cfg.point_weight * point_loss(points, batch["points"], batch["point_valid"])
    return loss


def training_step(
    net, optimizer, batch: dict[str, torch.Tensor], cfg: TrainConfig, device
) -> float:
    """One optimiser step on a `FrameDataset` batch; returns the loss."""
    batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    loss = batch_loss(net, batch, cfg)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
    optimizer.step()
    return loss.item()


class _Run:
    """Process-group context: rank, world size, device; initialises DDP under torchrun."""

    def __init__(self, cfg: TrainConfig):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = _resolve_device(cfg.device, local_rank)
        self.owns_group = self.world > 1 and not dist.is_initialized()
        if self.owns_group:
            if self.device.type == "cuda":
                torch.cuda.set_device(self.device)
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")
        if cfg.batch_size % self.world:
            raise ValueError(
                f"TrainConfig.batch_size {cfg.batch_size} is not divisible by {self.world} processes"
            )
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(self.world)))
        torch.set_num_threads(cfg.num_threads or max(1, (os.cpu_count() or 1) // local_world))

    def sum(self, *values: float) -> list[float]:
        """Sum of each value over all processes."""
        t = torch.tensor(values, dtype=torch.float64, device=self.device)
        if self.world > 1:
            dist.all_reduce(t)
        return t.tolist()

    def close(self) -> None:
        if self.owns_group:
            dist.barrier()
            dist.destroy_process_group()


def _validate(model, setup: TrainingSetup, run: _Run, cfg: TrainConfig) -> dict:
    """Hard-target bin loss (teacher-forced), arm error (mm, greedy action), gripper accuracy and keypoint error
    (in 0..255 pixel units) on the validation frames.

    Each rank takes a share of the first ``val_frames`` frames; sums go over ranks.
    """
    val_set = setup.val_set
    val_set.generator.manual_seed(cfg.seed)  # same command draws at every pass
    model.eval()
    sums = np.zeros(
        6
    )  # loss * n, xyz abs error (m) summed over dims, gripper hits, n, point error, points
    indices = list(range(min(len(val_set), cfg.val_frames)))[run.rank :: run.world]
    with torch.no_grad():
        for start in range(0, len(indices), 256):
            batch = val_set.__getitems__(indices[start : start + 256])
            batch = {k: v.to(run.device) for k, v in batch.items()}
            feats, points = model.features(
                batch["images"], batch["tokens"], batch["states"], batch["last_actions"]
            )
            logits, greedy = (
                model.head(feats, batch["bins"]),
                model.head.decode(feats)[1],
            )  # one encoder pass for both
            n = len(batch["bins"])
            pred = setup.action_tokenizer.decode(greedy.cpu().numpy())
            true = setup.action_tokenizer.decode(batch["bins"].cpu().numpy())
            dist = torch.linalg.norm(points - batch["points"], dim=-1) * 128.0  # 0..255 pixel units
            valid = batch["point_valid"]
            sums += [
                bin_loss(logits, batch["bins"]).item() * n,
                np.abs(pred[:, :3] - true[:, :3]).mean(1).sum(),
                (pred[:, 6] == true[:, 6]).sum(),
                n,
                (dist * valid).sum().item(),
                valid.sum().item(),
            ]
    model.train()
    loss, err, hits, n, point_err, n_points = run.sum(*sums)
    n = max(n, 1)
    return {
        "loss": loss / n,
        "xyz_error_mm": 1000 * err / n,
        "gripper_accuracy": hits / n,
        "point_error_px": point_err / max(n_points, 1),
    }


def train(config: TrainConfig) -> Path:
    """Train per ``config`` and return the checkpoint path (written by rank 0)."""
    cfg = config
    run = _Run(cfg)
    try:
        return _train(cfg, run)
    finally:
        run.close()


@dataclass
class TrainingSetup:
    """What a run trains on: the split, tokenizers, fresh network, datasets and loader."""

    train_names: list[str]
    val_names: list[str]
    command_tokenizer: CommandTokenizer
    action_tokenizer: ActionTokenizer
    model: SteerablePolicyNet
    train_set: FrameDataset
    val_set: FrameDataset | None
    sampler: DistributedSampler
    loader: DataLoader


def prepare_training(cfg: TrainConfig, rank: int = 0, world: int = 1) -> TrainingSetup:
    """Load and split the data, fit the tokenizers, build the seeded network and this rank's loader."""
    episodes = load_episodes(cfg.data)
    if cfg.only_successful:
        episodes = [ep for ep in episodes if _success(ep)]
    episodes = episodes[: cfg.max_episodes]
    if not episodes:
        raise ValueError(
            f"dataset {cfg.data!r} has no usable episodes (only_successful={cfg.only_successful})"
        )
    has_labels = not cfg.baseline or (Path(cfg.data) / LABELS_FILE).exists()
    labels = load_labels(cfg.data) if has_labels else None
    if (
        labels is not None
    ):  # the labeller skips episodes that name held-out objects: so do both policies
        episodes = [ep for ep in episodes if ep.name in labels]
    if not episodes:
        raise ValueError(f"dataset {cfg.data!r}: no episode is both usable and labelled")
    labels = None if cfg.baseline else labels
    train_idx, val_idx = split_episodes([ep.name for ep in episodes], cfg.val_fraction, cfg.seed)

    def frames(indices):
        return collect_frames(
            [episodes[i] for i in indices], labels, cfg.image_size, cfg.drop_noops
        )

    train_table = frames(train_idx)
    val_table = frames(val_idx) if val_idx else None
    texts = train_table.texts() + (val_table.texts() if val_table else [])
    longest = max(len(split_command(t)) for t in texts)
    command_tokenizer = CommandTokenizer.from_texts(train_table.texts(), max_len=longest + 8)
    action_tokenizer = ActionTokenizer.fit(train_table.actions)

    torch.manual_seed(cfg.seed)
    model_cfg = ModelConfig(
        vocab_size=command_tokenizer.vocab_size,
        max_len=command_tokenizer.max_len,
        image_size=cfg.image_size,
        **cfg.model,
    )
    model = SteerablePolicyNet(model_cfg)
    model.set_input_stats(train_table.states, train_table.actions)

    augment = None if cfg.augment is None else Augment(**cfg.augment)
    train_set = FrameDataset(
        train_table,
        command_tokenizer,
        action_tokenizer,
        cfg.seed + 7919 * (rank + 1),
        augment,
        forget_last=cfg.forget_last,
        keypoint_forcing=cfg.keypoint_forcing,
        task_share=0.0 if cfg.baseline else cfg.task_share,
    )  # the baseline: task only
    val_set = (
        FrameDataset(val_table, command_tokenizer, action_tokenizer, cfg.seed)
        if val_table
        else None
    )
    per_rank = cfg.batch_size // world
    if len(train_set) // world < per_rank:
        raise ValueError(
            f"dataset {cfg.data!r}: {len(train_set)} training frames is fewer than one batch of {cfg.batch_size}"
        )
    sampler = DistributedSampler(
        train_set, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed, drop_last=True
    )
    loader = DataLoader(
        train_set, batch_size=per_rank, sampler=sampler, collate_fn=collate_batch, drop_last=True
    )
    return TrainingSetup(
        train_names=[episodes[i].name for i in train_idx],
        val_names=[episodes[i].name for i in val_idx],
        command_tokenizer=command_tokenizer,
        action_tokenizer=action_tokenizer,
        model=model,
        train_set=train_set,
        val_set=val_set,
        sampler=sampler,
        loader=loader,
    )


def _train(cfg: TrainConfig, run: _Run) -> Path:
    started = time.perf_counter()
    setup = prepare_training(cfg, run.rank, run.world)
    model = setup.model.to(run.device)
    net = DistributedDataParallel(model) if run.world > 1 else model
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: _lr_factor(s, cfg))
    history: dict[str, list] = {"train": [], "val": [], "val_metrics": []}
    bar = tqdm(
        total=cfg.steps,
        desc="baseline" if cfg.baseline else "steerable",
        disable=not cfg.progress or run.rank,
    )
    step, epoch, window, window_n = 0, 0, 0.0, 0
    train_started = time.perf_counter()
    while step < cfg.steps:
        setup.sampler.set_epoch(epoch)
        for batch in setup.loader:
            loss = training_step(net, optimizer, batch, cfg, run.device)
            scheduler.step()
            window, window_n = window + loss, window_n + 1
            step += 1
            if step == 1 or step % cfg.log_every == 0 or step == cfg.steps:
                total, n = run.sum(window, window_n)
                history["train"].append([step, total / n])
                bar.set_postfix(loss=f"{total / n:.3f}")
                window, window_n = 0.0, 0
            if setup.val_set is not None and (step % cfg.val_every == 0 or step == cfg.steps):
                metrics = _validate(model, setup, run, cfg)
                history["val"].append([step, metrics["loss"]])
                history["val_metrics"].append([step, metrics])
            bar.update(1)
            if step >= cfg.steps:
                break
        epoch += 1
    bar.close()
    train_seconds = time.perf_counter() - train_started
    out = Path(cfg.out)
    if run.rank == 0:
        info = {
            "train_frames": len(setup.train_set),
            "val_frames": len(setup.val_set) if setup.val_set else 0,
            "train_episodes": setup.train_names,
            "val_episodes": setup.val_names,
            "world_size": run.world,
            "device": str(run.device),
            "train_seconds": train_seconds,
            "total_seconds": time.perf_counter() - started,
            "samples_per_second": cfg.steps * cfg.batch_size / train_seconds,
            "num_parameters": model.num_parameters(),
            "torch": str(torch.__version__),
            "python": platform.python_version(),
        }
        save_checkpoint(
            out, model, setup.command_tokenizer, setup.action_tokenizer, asdict(cfg), history, info
        )
    return out
