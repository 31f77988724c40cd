"""Policy speed benchmarks: inference ms at batch 1 on one core; training samples/s vs raw ceiling.

    python benchmarks/bench_policy.py infer [--checkpoint CKPT] [--json]
    python benchmarks/bench_policy.py train [--data DIR] [--threads N] [--json]

Budgets (shared/DESIGN.md): inference <= 10 ms and <= 1.5x the raw network's own decoding,
timed alternately in the same run (and timed again with one core busy); the training
pipeline >= 80 % of the raw forward+backward throughput measured in the same run; the default
run <= 10 min.
"""

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from steerlab.bench.policy import bench_infer, bench_train  # noqa: E402
from steerlab.cli import thread_count  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=["infer", "train"])
    p.add_argument(
        "--checkpoint", help="infer: a trained checkpoint (default: untrained default-size model)"
    )
    p.add_argument("--data", help="train: dataset folder (default: synthetic)")
    p.add_argument(
        "--threads",
        type=thread_count,
        help="torch threads (default: 1 for infer; for train, steerlab.runtime.threads' choice)",
    )
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    if args.what == "infer":
        result = bench_infer(args.checkpoint, threads=args.threads or 1)
    else:
        result = bench_train(args.data, threads=args.threads)
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key:>28}: {value}")


if __name__ == "__main__":
    main()
