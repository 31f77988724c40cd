"""Collection throughput: expert episodes per minute with 1 and 2 spawned workers, in one run.

MUJOCO_GL=egl python benchmarks/bench_collect.py [--episodes 24]
"""

import argparse
import json
import tempfile

from steerlab.data import collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=24)
    args = parser.parse_args()
    row = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            summary = collect(
                out, episodes=args.episodes, workers=workers, seed=500, progress=False
            )
        row[f"episodes_per_min_{workers}_workers"] = summary["episodes_per_min"]
    row["speedup"] = round(row["episodes_per_min_2_workers"] / row["episodes_per_min_1_workers"], 2)
    print(json.dumps(row))


if __name__ == "__main__":
    main()
