"""Command line of reasoner training: ``python -m steerlab.reasoner.train``.

::

    python -m steerlab.reasoner.train --data DIR --out CKPT [--no-reasoning] [--steps N] [--threads 2]

The library side (`ReasonerConfig`, `train_reasoner`) is `steerlab.reasoner.training`;
this module is kept apart so that ``python -m`` runs it without the package having
imported it first.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from steerlab.reasoner.training import ReasonerConfig, train_reasoner


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``python -m steerlab.reasoner.train`` (reusable by ``steerlab train-reasoner``)."""
    p = argparse.ArgumentParser(
        description="Train the tiny embodied reasoner (or its non-reasoning ablation)."
    )
    p.add_argument(
        "--data", required=True, help="dataset folder with episode_*.npz and labels.json"
    )
    p.add_argument("--out", required=True, help="checkpoint path to write (.pt)")
    p.add_argument(
        "--no-reasoning",
        "--no-rationale",
        action="store_false",
        dest="with_rationale",
        default=None,
        help="the non-reasoning ablation: emit the command alone",
    )
    p.add_argument("--steps", type=int, help=f"optimiser steps (default {ReasonerConfig.steps})")
    p.add_argument(
        "--batch-size", type=int, help=f"frames per step (default {ReasonerConfig.batch_size})"
    )
    p.add_argument("--lr", type=float, help=f"peak learning rate (default {ReasonerConfig.lr})")
    p.add_argument("--seed", type=int, help=f"default {ReasonerConfig.seed}")
    p.add_argument("--max-episodes", type=int, help="use at most this many episodes")
    p.add_argument("--threads", type=int, dest="num_threads", help="torch CPU threads")
    p.add_argument("--no-progress", action="store_false", dest="progress", default=None)
    return p


def config_from_args(args: argparse.Namespace) -> ReasonerConfig:
    """`ReasonerConfig` from the flags that were given."""
    flags = (
        "data",
        "out",
        "with_rationale",
        "steps",
        "batch_size",
        "lr",
        "seed",
        "max_episodes",
        "num_threads",
        "progress",
    )
    return ReasonerConfig(**{k: getattr(args, k) for k in flags if getattr(args, k) is not None})


def main(argv: list[str] | None = None) -> Path:
    path = train_reasoner(config_from_args(build_parser().parse_args(argv)))
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
