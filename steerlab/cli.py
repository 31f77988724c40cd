"""The ``steerlab`` command: the tour, data collection, labelling, training and benchmarks.

Every subcommand takes ``--json`` and then prints a one-line JSON summary as its last line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from steerlab import runtime  # noqa: F401  (sets MUJOCO_GL before mujoco loads)


def _emit(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, sort_keys=True))
    else:
        for key, value in summary.items():
            print(f"{key:>28}: {value}")


def cmd_collect(args) -> dict:
    from steerlab.data import collect

    return collect(args.out, episodes=args.episodes, workers=args.workers, families=args.families, seed=args.seed)


def cmd_label(args) -> dict:
    from steerlab.commands import format_stats, label_dataset

    stats = label_dataset(args.data, seed=args.seed)
    if args.json:
        return stats.to_dict()
    print(format_stats(stats))
    return {}


def cmd_export_lerobot(args) -> dict:
    from steerlab.commands import export_lerobot

    out = export_lerobot(args.data, args.out, seed=args.seed)
    info = json.loads((out / "meta" / "info.json").read_text())
    return {"out": str(out), "episodes": info["total_episodes"], "frames": info["total_frames"], "tasks": info["total_tasks"]}


def cmd_train(args) -> dict:
    import torch

    from steerlab.policy.train import main as train_main

    argv = ["--data", args.data, "--out", args.out, "--steps", str(args.steps), "--device", args.device, "--seed", str(args.seed)]
    argv += ["--baseline"] if args.baseline else []
    t0 = time.perf_counter()
    path = train_main(argv)
    history = torch.load(path, map_location="cpu", weights_only=True).get("history", {})
    val = history.get("val") or [[None, None]]
    return {"checkpoint": str(path), "baseline": args.baseline, "steps": args.steps, "val_loss": val[-1][1],
            "minutes": round((time.perf_counter() - t0) / 60, 2)}


def cmd_eval_policy(args) -> dict:
    """Task success of a policy given the task command, and its steerability."""
    from steerlab.evaluate import make_suite, run_suite
    from steerlab.policy import load_policy
    from steerlab.policy.closed_loop import motion_agreement, point_reaching

    specs = make_suite(["in_distribution"], episodes_per_task=args.episodes, families=args.families)
    out = {"checkpoint": args.policy}
    suite = run_suite(specs, {"policy": args.policy, "high_level": "task"}, Path(args.results), workers=args.workers)
    out["task_success"] = suite["success"]
    if args.steerability:
        policy = load_policy(args.policy)
        seeds = range(10_000, 10_000 + args.steer_seeds)
        motion = motion_agreement(policy, seeds)
        point = point_reaching(policy, seeds)
        out["motion_agreement"] = [motion["agreement"], motion["agreement_se"]]
        out["point_reaching"] = [point["reached"], point["reached_se"]]
    return out


def cmd_bench(args) -> dict:
    if args.what == "env":
        from steerlab.sim import bench_env

        return bench_env(seconds=args.seconds)
    from steerlab.policy import bench

    if args.what == "infer":
        return bench.bench_infer(checkpoint=args.checkpoint)
    return bench.bench_train(data=args.data)


def cmd_tour(args) -> dict:
    """Run every stage once, small: scene, demonstrations, and what later stages add."""
    from steerlab.commands import format_stats, label_dataset
    from steerlab.data import collect

    out = Path(args.out)
    summary: dict = {}
    t0 = time.perf_counter()
    stages = 2

    def stage(i, text):
        print(f"== {i}/{stages} {text}  [{time.perf_counter() - t0:.0f} s]", flush=True)

    stage(1, "collecting scripted demonstrations")
    summary["collect"] = collect(out / "data", episodes=args.episodes, workers=args.workers, seed=args.seed)
    print(f"   {summary['collect']['episodes']} episodes, success by family {summary['collect']['success_rate']}")
    stage(2, "labelling: subtasks, steering-command pools, rationales")
    stats = label_dataset(out / "data", seed=args.seed)
    print("   " + format_stats(stats).replace("\n", "\n   "))
    summary["label"] = stats.to_dict()
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    return summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="steerlab", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, func, help):
        p = sub.add_parser(name, help=help)
        p.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
        p.set_defaults(func=func)
        return p

    p = add("tour", cmd_tour, "run every stage once, small (the main job)")
    p.add_argument("--out", default="runs/tour", help="folder for everything the tour writes")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)

    p = add("collect", cmd_collect, "collect scripted demonstrations")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", required=True)
    p.add_argument("--families", nargs="+", default=None, help="task families (default: the in-distribution ones)")
    p.add_argument("--seed", type=int, default=0)

    p = add("label", cmd_label, "write steering-command pools and rationales beside the episodes (labels.json)")
    p.add_argument("data", help="a dataset folder from `steerlab collect`")
    p.add_argument("--seed", type=int, default=0)

    p = add("export-lerobot", cmd_export_lerobot, "export a labelled dataset in the LeRobot v3.0 layout")
    p.add_argument("data")
    p.add_argument("out")
    p.add_argument("--seed", type=int, default=0)

    p = add("train", cmd_train, "train the steerable policy (or the task-only baseline)")
    p.add_argument("--data", required=True, help="a labelled dataset folder")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument("--baseline", action="store_true", help="train on the task instruction only")
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--device", default="auto", help="cpu, cuda or auto")
    p.add_argument("--seed", type=int, default=0)

    p = add("eval-policy", cmd_eval_policy, "closed-loop task success and steerability of a policy")
    p.add_argument("--policy", required=True, help="checkpoint")
    p.add_argument("--episodes", type=int, default=24, help="episodes per task family")
    p.add_argument("--families", nargs="+", default=None)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--results", default="runs/eval_policy.jsonl", help="JSONL file results are appended to")
    p.add_argument("--no-steerability", dest="steerability", action="store_false")
    p.add_argument("--steer-seeds", type=int, default=12)

    p = add("bench", cmd_bench, "speed measurements (ours vs the raw ceiling, side by side)")
    p.add_argument("what", choices=["env", "infer", "train"])
    p.add_argument("--seconds", type=float, default=3.0, help="env: seconds per measurement")
    p.add_argument("--checkpoint", default=None, help="infer: a checkpoint (default: a fresh model)")
    p.add_argument("--data", default=None, help="train: a labelled dataset (default: synthetic)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"steerlab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    _emit(summary, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
