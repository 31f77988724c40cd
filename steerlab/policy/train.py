"""Command line of policy training: ``python -m steerlab.policy.train`` (also under ``torchrun``).

::

    python -m steerlab.policy.train --data DIR --out CKPT [--baseline] [--steps N] [--device cpu]
    torchrun --nproc_per_node 2 -m steerlab.policy.train --data DIR --out CKPT

The library side (`TrainConfig`, `train`) is `steerlab.policy.training`; this module is
kept apart so that ``python -m`` runs it without the package having imported it first.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from steerlab.policy.training import TrainConfig, train


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``python -m steerlab.policy.train`` (reusable by ``steerlab train``)."""
    p = argparse.ArgumentParser(
        description="Train the tiny steerable policy (or the task-only baseline)."
    )
    p.add_argument(
        "--data", required=True, help="dataset folder with episode_*.npz (+ labels.json)"
    )
    p.add_argument("--out", required=True, help="checkpoint path to write (.pt)")
    p.add_argument(
        "--baseline",
        action="store_true",
        default=None,
        help="task instruction only (standard policy)",
    )
    p.add_argument("--config", help="JSON file of TrainConfig fields; the flags below override it")
    p.add_argument("--steps", type=int, help=f"optimiser steps (default {TrainConfig.steps})")
    p.add_argument(
        "--batch-size",
        type=int,
        help=f"frames per step, all processes (default {TrainConfig.batch_size})",
    )
    p.add_argument("--lr", type=float, help=f"peak learning rate (default {TrainConfig.lr})")
    p.add_argument("--seed", type=int, help=f"default {TrainConfig.seed}")
    p.add_argument(
        "--image-size", type=int, help=f"network input side (default {TrainConfig.image_size})"
    )
    p.add_argument("--max-episodes", type=int, help="use at most this many episodes")
    p.add_argument("--device", help="cpu, cuda, cuda:N or auto (default auto: CUDA when available)")
    p.add_argument("--threads", type=int, dest="num_threads", help="torch CPU threads per process")
    p.add_argument("--no-progress", action="store_false", dest="progress", default=None)
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """`TrainConfig` from ``--config`` (if any) overridden by the flags that were given."""
    fields = {}
    if args.config:
        path = Path(args.config)
        try:
            fields = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--config {str(path)!r} is unreadable: {exc}") from exc
        if not isinstance(fields, dict):
            raise ValueError(
                f"--config {str(path)!r} must hold a JSON object of TrainConfig fields"
            )
        unknown = sorted(set(fields) - set(TrainConfig.__dataclass_fields__))
        if unknown:
            raise ValueError(f"--config {str(path)!r}: unknown TrainConfig fields {unknown}")
    flags = (
        "data",
        "out",
        "baseline",
        "steps",
        "batch_size",
        "lr",
        "seed",
        "image_size",
        "max_episodes",
        "device",
        "num_threads",
        "progress",
    )
    fields.update({k: getattr(args, k) for k in flags if getattr(args, k) is not None})
    return TrainConfig(**fields)


def main(argv: list[str] | None = None) -> Path:
    path = train(config_from_args(build_parser().parse_args(argv)))
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
