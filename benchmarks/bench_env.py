"""Benchmark: SteerEnv control steps/s (one 128x128 render each) vs the raw MuJoCo ceiling.

Run: MUJOCO_GL=egl python benchmarks/bench_env.py [--seconds 20]
Prints one JSON line {env_steps_per_s, ceiling_steps_per_s, ratio, ...}.
"""

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from steerlab.bench import bench_env  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--image-size", type=int, default=128)
    args = parser.parse_args()
    print(json.dumps(bench_env(seconds=args.seconds, image_size=args.image_size)))
