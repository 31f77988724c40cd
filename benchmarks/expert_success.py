"""Benchmark: scripted-expert success rate per task family over seeded episodes.

Run: MUJOCO_GL=egl python benchmarks/expert_success.py [--episodes 50] [--split in_distribution]
     [--families put stack ...] [--render]
Episode k of a family uses seed k for both the task/layout and the expert. Prints one
JSON line per family (on the challenge split also the success rate per kind of
look-alike scene), then a summary line {family: success_rate}.
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from steerlab.expert import ScriptedExpert  # noqa: E402
from steerlab.sim import SPLIT_FAMILIES, SteerEnv, sample_task  # noqa: E402


def run(family: str, seed: int, split: str, render: bool) -> dict:
    """One expert episode; returns the final success dict plus steps and the unstable flag."""
    rng = np.random.default_rng(seed)
    task, layout = sample_task(family, rng, split)
    env = SteerEnv(task, render=render)
    env.reset(seed=seed, options={"layout": layout})
    expert = ScriptedExpert(rng)
    expert.reset(env)
    info, steps = {"unstable": False, "success": {}}, 0
    for steps in range(1, env.max_steps + 1):  # noqa: B007  (the count is read after the loop)
        _, _, terminated, truncated, info = env.step(expert.act(env))
        if terminated or truncated or expert.done:
            break
    env.close()
    return {
        **info["success"],
        "steps": steps,
        "unstable": info["unstable"],
        "instruction": task.instruction,
        "challenge": task.challenge,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--split", default="in_distribution", choices=list(SPLIT_FAMILIES))
    parser.add_argument("--families", nargs="*", default=None)
    parser.add_argument(
        "--render", action="store_true", help="render images too (slower, same physics)"
    )
    args = parser.parse_args()
    summary = {}
    for family in args.families or SPLIT_FAMILIES[args.split]:
        t0 = time.perf_counter()
        results = [run(family, seed, args.split, args.render) for seed in range(args.episodes)]
        rate = float(np.mean([r["success"] for r in results]))
        summary[family] = rate
        kinds = sorted({r["challenge"] for r in results if r["challenge"]})
        by_kind = {
            k: float(np.mean([r["success"] for r in results if r["challenge"] == k])) for k in kinds
        }
        print(
            json.dumps(
                {
                    "family": family,
                    "split": args.split,
                    "episodes": args.episodes,
                    "success_rate": rate,
                    "partial_rate": float(np.mean([r["partial"] for r in results])),
                    "mean_steps": float(np.mean([r["steps"] for r in results])),
                    "unstable": int(sum(r["unstable"] for r in results)),
                    "moved_correct_rate": float(np.mean([r["moved_correct"] for r in results])),
                    "failed_seeds": [k for k, r in enumerate(results) if not r["success"]],
                    **({"by_challenge": by_kind} if by_kind else {}),
                    "seconds": round(time.perf_counter() - t0, 1),
                }
            ),
            flush=True,
        )
    print(json.dumps({"split": args.split, "episodes": args.episodes, "success_rate": summary}))


if __name__ == "__main__":
    main()
