"""``steerlab learn-affordances``: the whole experiment from a shell (`cli_main`).

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import argparse

from steerlab import runtime  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from steerlab.io import data_samples


def build_parser() -> argparse.ArgumentParser:
    from steerlab.control.suites import SPLIT_NAMES
    from steerlab.incontext.rubrics import SUITE_TASKS

    p = argparse.ArgumentParser(
        prog="steerlab learn-affordances",
        description="Learn which steering style to use from rollouts, and compare with the rules.",
    )
    p.add_argument(
        "--policy",
        default=str(data_samples() / "checkpoints" / "steerable.pt"),
        help="steerable policy checkpoint",
    )
    p.add_argument(
        "--out",
        default="runs/affordance",
        help="folder for the data, choosers, episodes and affordance.json",
    )
    p.add_argument(
        "--states", type=int, default=96, help="offline states, each tried in every style"
    )
    p.add_argument(
        "--online", type=int, default=48, help="online trials, one Thompson-picked style each"
    )
    p.add_argument("--batch", type=int, default=12, help="online trials between chooser updates")
    p.add_argument(
        "--steps", type=int, default=20, help="control steps a trial may take to finish its subtask"
    )
    p.add_argument("--warm-steps", type=int, default=10, help="control steps of a warm-up command")
    p.add_argument(
        "--warm-fraction", type=float, default=0.3, help="share of states with a warm-up (history)"
    )
    p.add_argument(
        "--episodes", type=int, default=6, help="closed-loop episodes per (split, family)"
    )
    p.add_argument(
        "--splits", nargs="+", default=list(SPLIT_NAMES), choices=list(SPLIT_NAMES), metavar="S"
    )
    p.add_argument(
        "--rubric-episodes", type=int, default=2, help="multi-step episodes per task (0: skip)"
    )
    p.add_argument(
        "--rubric-tasks", nargs="+", choices=list(SUITE_TASKS), metavar="T", help="default all"
    )
    p.add_argument(
        "--queries", type=int, help="high-level steps per multi-step episode (default the paper's)"
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--backend", choices=["process", "ray"], default="process")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--json",
        action="store_true",
        help="no report, no progress bars: the caller prints the returned summary",
    )
    return p


def cli_main(argv: list[str] | None = None) -> dict:
    """Run `affordance_experiment` with the command line's settings; prints the report unless
    ``--json``.

    Returns a short summary (paths, sizes, seconds, the paired differences, the learned pattern).
    """
    from steerlab.affordance.experiment import affordance_experiment, format_report

    args = build_parser().parse_args(argv)
    result = affordance_experiment(
        args.policy,
        args.out,
        states=args.states,
        online=args.online,
        batch=args.batch,
        steps=args.steps,
        warm_steps=args.warm_steps,
        warm_fraction=args.warm_fraction,
        episodes_per_task=args.episodes,
        splits=args.splits,
        rubric_episodes=args.rubric_episodes,
        rubric_tasks=args.rubric_tasks,
        queries=args.queries,
        workers=args.workers,
        backend=args.backend,
        seed=args.seed,
        progress=not args.json,
    )
    if not args.json:
        print(format_report(result))
    return {
        "results": f"{args.out}/affordance.json",
        "chooser": result["chooser"]["final"],
        "trials": result["data"]["trials"],
        "online_trials": result["data"]["online_trials"],
        "seconds": result["seconds"]["total"],
        "differences": {
            f"{d['learned']} - rules, {d['suite']}/{d['split']}": [
                round(v, 3) for v in d["difference"]
            ]
            for d in result["differences"]
        },
        "pattern": {p["finding"]: p["learned"] for p in result["pattern"]},
    }
