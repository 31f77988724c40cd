"""Behavioural-cloning training of the steerable policy (or its task-only baseline), 1..N processes.

``train(TrainConfig(...))`` reads a dataset folder, holds out whole episodes for
validation, trains with cross-entropy over the 7 x 256 action bins and writes one
checkpoint; the loop, schedule and file are `steerlab.policy.trainer`'s. The same code runs
single-process or under ``torchrun`` (PyTorch DDP; gloo on CPU, NCCL on CUDA): each rank
reads ``batch_size / world_size`` frames per step from a ``DistributedSampler`` shard, so the
global batch and the schedule do not depend on the number of processes. The command line is
``steerlab train`` (``torchrun --nproc_per_node 2 -m steerlab.cli train ...`` for two).

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from steerlab.data import load_episodes
from steerlab.policy import trainer
from steerlab.policy.checkpoint import save_checkpoint
from steerlab.policy.frames import (
    LABELS_FILE,
    Augment,
    FrameDataset,
    collate_batch,
    collect_frames,
    load_labels,
)
from steerlab.policy.model import ModelConfig, SteerablePolicyNet, grasp_turn
from steerlab.policy.tokens import NUM_BINS, ActionTokenizer, CommandTokenizer, split_command


@dataclass
class TrainConfig(trainer.RunConfig):
    """Everything a policy training run depends on; stored in the checkpoint.

    The `trainer.RunConfig` fields (data, out, steps, batch_size, lr, ...; defaults below), and:

    data: as there; ``labels.json`` is needed unless ``baseline``, and when it exists both
        policies train on its episodes only (the labeller leaves out episodes naming
        held-out objects).
    baseline: train on the task instruction only (the standard, non-steerable policy).
    label_sigma: std (in bins) of the Gaussian targets of the arm dimensions (`bin_loss`);
        0 gives plain one-hot cross-entropy.
    point_weight: weight of the auxiliary keypoint loss (`point_loss`); 0 turns it off.
    axis_weight: weight of the auxiliary grasp-axis loss (`axis_loss`), for a network with
        ``use_grasp_axis``.
    forget_last: chance that a training frame's previous action is replaced by the rest action
        (`FrameDataset`).
    keypoint_forcing: chance that a training frame's head reads the true keypoints instead of
        its own (`FrameDataset`): trained on its own early, poor keypoints alone, the head
        learns to look past them.
    task_share: chance that a frame gets its task instruction rather than a uniform draw from
        its pool (`FrameDataset`); 0 is the paper's uniform draw, under which the task label,
        the least informative command, is one draw among a whole pool's and the policy follows
        it poorly. The baseline ignores it (its only command is the task).
    model: `ModelConfig` overrides (e.g. ``{"use_state": True}``).
    init: a VLM checkpoint (`steerlab pretrain-vlm`) whose image trunk and text encoder the
        network starts from, the VLA recipe (``steerlab train --init``); None: from scratch. This
        floor cannot read a VLM's file: `train` takes the copier, `steerlab.vlm.VLAStart`,
        which also sets ``model`` to the sizes the VLM fixes.
    drop_noops: leave out the steps that neither move the arm nor change the gripper, but
        the episode's final ones (`steerlab.policy.frames.dropped_steps`).
    device: "cpu", "cuda", "cuda:1" or "auto" (CUDA when available).
    num_threads: as there; None: `trainer.set_threads` shares the idle CPUs among the local
        processes.
    """

    steps: int = 3000
    batch_size: int = 64
    lr: float = 3e-3
    warmup_steps: int = 100
    val_every: int = 250
    val_frames: int = 2048
    augment: dict | None = field(default_factory=dict)
    baseline: bool = False
    label_sigma: float = 6.0
    point_weight: float = 10.0
    axis_weight: float = 1.0
    forget_last: float = 0.3
    keypoint_forcing: float = 0.5
    task_share: float = 0.5
    model: dict = field(default_factory=dict)
    init: str | None = None
    drop_noops: bool = True
    device: str = "auto"

    def __post_init__(self):
        super().__post_init__()
        for name in ("forget_last", "keypoint_forcing", "task_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"TrainConfig.{name} is a chance in [0, 1], got {getattr(self, name)!r}"
                )


#: named recipes (``steerlab train --preset``): `TrainConfig` fields beneath ``--config`` and the
#: flags. ``lesson``: `TrainConfig`'s defaults, the 10-minute run the course trains.
#: ``full``: the recipe of the shipped checkpoints, every field pinned (their stored
#: ``train_config``; a test holds them equal), so later changes to the defaults cannot change it;
#: today it is the same run as ``lesson`` on the CPU.
TRAIN_PRESETS: dict[str, dict] = {
    "lesson": {},
    "full": {
        "steps": 3000,
        "batch_size": 64,
        "lr": 3e-3,
        "weight_decay": 0.01,
        "warmup_steps": 100,
        "final_lr_fraction": 0.1,
        "grad_clip": 1.0,
        "label_sigma": 6.0,
        "point_weight": 10.0,
        "axis_weight": 1.0,
        "forget_last": 0.3,
        "keypoint_forcing": 0.5,
        "task_share": 0.5,
        "seed": 0,
        "val_fraction": 0.1,
        "val_every": 250,
        "val_frames": 2048,
        "log_every": 10,
        "image_size": 64,
        "model": {"use_grasp_axis": True},
        "augment": {},
        "only_successful": True,
        "drop_noops": True,
        "device": "cpu",
    },
}


def preset_fields(name: str) -> dict:
    """The `TrainConfig` fields of preset ``name`` (`TRAIN_PRESETS`); ValueError names the
    presets for an unknown one."""
    if name not in TRAIN_PRESETS:
        raise ValueError(f"--preset {name!r}: choose one of {', '.join(TRAIN_PRESETS)}")
    return {k: (dict(v) if isinstance(v, dict) else v) for k, v in TRAIN_PRESETS[name].items()}


def _success(ep) -> bool:
    result = ep.meta.get("success")
    return bool(result.get("success", False)) if isinstance(result, dict) else bool(result)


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


def axis_loss(axis: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared distance of ``(B, 2)`` predicted grasp axes to their unit targets."""
    return ((axis - target) ** 2).sum(-1).mean()


def axis_error_deg(axis: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``(B,)`` angle (degrees, 0..90) between the grasp axes ``(B, 2)`` predicted and true: the
    turn (`grasp_turn`) from the true axis's yaw onto the predicted one."""
    yaw = torch.atan2(target[:, 1], target[:, 0]) / 2
    return grasp_turn(axis, yaw)[:, 0].abs().rad2deg()


def batch_loss(net, batch: dict[str, torch.Tensor], cfg: TrainConfig) -> torch.Tensor:
    """The training objective on one batch: action-bin loss + ``point_weight`` x keypoint loss
    (+ ``axis_weight`` x grasp-axis loss)."""
    logits, points, axis = net(
        batch["images"],
        batch["tokens"],
        batch["states"],
        bins=batch["bins"],
        last_actions=batch["last_actions"],
        head_points=batch.get("head_points"),
        head_axis=batch.get("head_axis"),
        return_axis=True,
    )
    loss = bin_loss(logits, batch["bins"], cfg.label_sigma)
    if cfg.point_weight:
        loss = loss + cfg.point_weight * point_loss(points, batch["points"], batch["point_valid"])
    if axis is not None:
        loss = loss + cfg.axis_weight * axis_loss(axis, batch["grasp_axis"])
    return loss


def training_step(
    net, optimizer, batch: dict[str, torch.Tensor], cfg: TrainConfig, device
) -> float:
    """One optimiser step on a `FrameDataset` batch; returns the loss."""
    return trainer.optimiser_step(
        net, optimizer, batch_loss(net, _on(batch, device), cfg), cfg.grad_clip
    )


def _on(batch: dict[str, torch.Tensor], device) -> dict[str, torch.Tensor]:
    """``batch`` with every tensor on ``device``."""
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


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
                f"TrainConfig.batch_size {cfg.batch_size} is not divisible by {self.world} "
                "processes"
            )
        trainer.set_threads(
            cfg.num_threads, int(os.environ.get("LOCAL_WORLD_SIZE", str(self.world)))
        )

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
    """Hard-target bin loss (teacher-forced), arm error (mm, greedy action), gripper accuracy and
    keypoint error (in 0..255 pixel units) on the validation frames.

    Each rank takes a share of the first ``val_frames`` frames; sums go over ranks.
    """

    def measure(indices: list[int]) -> list[float]:
        """loss * n, xyz abs error (m) summed over dims, gripper hits, n, point error, points,
        grasp-axis error (degrees, summed; 0 without the axis)."""
        batch = _on(setup.val_set.__getitems__(indices), run.device)
        feats, points, axis = model.features(
            batch["images"], batch["tokens"], batch["states"], batch["last_actions"]
        )
        logits = model.head(feats, batch["bins"])  # one encoder pass for both
        greedy = model.head.decode(feats)[1]
        n = len(batch["bins"])
        pred = setup.action_tokenizer.decode(greedy.cpu().numpy())
        true = setup.action_tokenizer.decode(batch["bins"].cpu().numpy())
        dist = torch.linalg.norm(points - batch["points"], dim=-1) * 128.0  # 0..255 pixel units
        valid = batch["point_valid"]
        return [
            bin_loss(logits, batch["bins"]).item() * n,
            np.abs(pred[:, :3] - true[:, :3]).mean(1).sum(),
            (pred[:, 6] == true[:, 6]).sum(),
            n,
            (dist * valid).sum().item(),
            valid.sum().item(),
            0.0 if axis is None else axis_error_deg(axis, batch["grasp_axis"]).sum().item(),
        ]

    sums = trainer.validation_sums(model, setup.val_set, cfg, measure, 7, 256, run.rank, run.world)
    loss, err, hits, n, point_err, n_points, axis_err = run.sum(*sums)
    n = max(n, 1)
    metrics = {
        "loss": loss / n,
        "xyz_error_mm": 1000 * err / n,
        "gripper_accuracy": hits / n,
        "point_error_px": point_err / max(n_points, 1),
    }
    if model.cfg.use_grasp_axis:
        metrics["grasp_axis_error_deg"] = axis_err / n
    return metrics


class Start(Protocol):
    """Pretrained weights to start from (`steerlab.vlm.VLAStart`): ``words`` join the data's in
    the command tokenizer; calling it on the fresh network and that tokenizer copies the weights
    in place and returns the facts kept in the checkpoint's ``info["init"]``."""

    words: Sequence[str]

    def __call__(self, net: SteerablePolicyNet, tokenizer: CommandTokenizer) -> dict: ...


def train(config: TrainConfig, start: Start | None = None) -> Path:
    """Train per ``config`` and return the checkpoint path (written by rank 0); ``start``: the
    copier of ``config.init`` (ValueError if one is given without the other)."""
    cfg = config
    if (cfg.init is None) != (start is None):
        raise ValueError(
            "TrainConfig.init names the VLM to start from and train's start copies it: give "
            "both or neither (steerlab train --init does both)"
        )
    run = _Run(cfg)
    try:
        return _train(cfg, run, start)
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
    init: dict | None
    train_set: FrameDataset
    val_set: FrameDataset | None
    sampler: DistributedSampler
    loader: DataLoader


def prepare_training(
    cfg: TrainConfig, rank: int = 0, world: int = 1, start: Start | None = None
) -> TrainingSetup:
    """Load and split the data, fit the tokenizers (with ``start``'s words), build the seeded
    network (copying into it with ``start``, whose facts become ``init``) and this rank's
    loader."""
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
    if labels is not None:  # the labeller skips episodes naming held-out objects: so do both
        episodes = [ep for ep in episodes if ep.name in labels]
    if not episodes:
        raise ValueError(f"dataset {cfg.data!r}: no episode is both usable and labelled")
    labels = None if cfg.baseline else labels
    train_idx, val_idx = trainer.split_episodes(
        [ep.name for ep in episodes], cfg.val_fraction, cfg.seed
    )

    def frames(indices):
        return collect_frames(
            [episodes[i] for i in indices], labels, cfg.image_size, cfg.drop_noops
        )

    train_table = frames(train_idx)
    val_table = frames(val_idx) if val_idx else None
    texts = train_table.texts() + (val_table.texts() if val_table else [])
    longest = max(len(split_command(t)) for t in texts)
    command_tokenizer = CommandTokenizer.from_texts(train_table.texts(), max_len=longest + 8)
    if start is not None:  # the pretrained words too: a name no demonstration says keeps its row
        command_tokenizer = CommandTokenizer([*command_tokenizer.words, *start.words], longest + 8)
    action_tokenizer = ActionTokenizer.fit(train_table.actions)

    torch.manual_seed(cfg.seed)
    model_cfg = ModelConfig(
        vocab_size=command_tokenizer.vocab_size,
        max_len=command_tokenizer.max_len,
        image_size=cfg.image_size,
        **cfg.model,
    )
    model = SteerablePolicyNet(model_cfg)
    init = None if start is None else start(model, command_tokenizer)
    model.set_input_stats(train_table.states, train_table.actions)

    augment = None if cfg.augment is None else Augment(**cfg.augment)
    train_set = FrameDataset(
        train_table,
        command_tokenizer,
        action_tokenizer,
        trainer.train_seed(cfg.seed, rank),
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
    trainer.check_batch(cfg, len(train_set), world)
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
        init=init,
        train_set=train_set,
        val_set=val_set,
        sampler=sampler,
        loader=loader,
    )


def _batches(setup: TrainingSetup) -> Iterator[dict[str, torch.Tensor]]:
    """This rank's training batches, epoch after epoch (the sampler reshuffles each)."""
    epoch = 0
    while True:
        setup.sampler.set_epoch(epoch)
        yield from setup.loader
        epoch += 1


def _train(cfg: TrainConfig, run: _Run, start: Start | None) -> Path:
    started = time.perf_counter()
    setup = prepare_training(cfg, run.rank, run.world, start)
    model = setup.model.to(run.device)
    net = DistributedDataParallel(model) if run.world > 1 else model
    val_metrics = []

    def validate(step: int) -> float:
        metrics = _validate(model, setup, run, cfg)
        val_metrics.append([step, metrics])
        return metrics["loss"]

    history, train_seconds = trainer.fit(
        cfg,
        model,
        lambda batch: batch_loss(net, _on(batch, run.device), cfg),
        _batches(setup),
        validate if setup.val_set is not None else None,
        desc="baseline" if cfg.baseline else "steerable",
        rank=run.rank,
        reduce=run.sum,
    )
    out = Path(cfg.out)
    if run.rank == 0:
        info = trainer.run_info(
            model,
            started,
            train_seconds,
            train_frames=len(setup.train_set),
            val_frames=len(setup.val_set) if setup.val_set else 0,
            train_episodes=setup.train_names,
            val_episodes=setup.val_names,
            world_size=run.world,
            device=str(run.device),
            samples_per_second=cfg.steps * cfg.batch_size / train_seconds,
            init=setup.init,
        )
        history = {**history, "val_metrics": val_metrics}
        save_checkpoint(
            out, model, setup.command_tokenizer, setup.action_tokenizer, asdict(cfg), history, info
        )
    return out
