"""Wall time of the full oracle-steering experiment (budget: <= 15 min on two cores).

    python benchmarks/bench_oracle.py [--policy CKPT] [--episodes 24] [--workers 2] [--out DIR]
    [--json]

Runs `steerlab.control.oracle_experiment` at its default configuration (all four splits,
24 episodes per task, six methods: task, subtask, motion, trace/point, combination, all
styles) into a fresh results folder, and prints the wall time, the episode count and the
per-episode CPU cost. The results JSON it writes is the one shipped as
``data_samples/results/oracle.json`` (copy ``DIR/oracle.json`` there).
"""

import argparse
import json
import os
import shutil
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from steerlab.control import oracle_experiment  # noqa: E402

BUDGET_S = 15 * 60


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="data_samples/checkpoints/steerable.pt")
    p.add_argument(
        "--episodes", type=int, default=24, help="episodes per task (default 24, as SimplerEnv)"
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="runs/bench_oracle", help="results folder (emptied first)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    t0, cpu0 = time.perf_counter(), os.times()
    out = oracle_experiment(
        args.policy, episodes_per_task=args.episodes, workers=args.workers, results_dir=args.out
    )
    wall = time.perf_counter() - t0
    cpu1 = os.times()
    episodes = sum(m["episodes"] for m in out["methods"].values())
    cpu = (cpu1.children_user + cpu1.children_system) - (cpu0.children_user + cpu0.children_system)
    result = {
        "wall_s": round(wall, 1),
        "episodes": episodes,
        "workers": args.workers,
        "budget_s": BUDGET_S,
        "within_budget": wall <= BUDGET_S,
        "worker_cpu_s_per_episode": round(cpu / max(episodes, 1), 2),
        "load_avg_1min_at_end": os.getloadavg()[0],
        "results": os.path.join(args.out, "oracle.json"),
    }
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key:>26}: {value}")


if __name__ == "__main__":
    main()
