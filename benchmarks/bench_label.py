"""Benchmark: labelling 1,000 episodes (features, pools, rationales, stats) on one core; budget 60
s.

Times the pure labelling (`steerlab.commands.label_episodes`) on episodes already in
memory: real ones from ``--data DIR`` replicated up to ``--episodes`` (each copy under its
own name, so its draws differ), or synthetic ones from ``tests/commands_synthetic.py``.

    python benchmarks/bench_label.py                     # 1,000 synthetic episodes
    python benchmarks/bench_label.py --data runs/demo_data
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from steerlab.commands import TemplateParaphraser, format_stats, label_episodes  # noqa: E402
from steerlab.data import Episode, load_episodes  # noqa: E402

BUDGET_S = 60.0


def episodes_in_memory(data: str | None, n: int) -> list[Episode]:
    if data is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from commands_synthetic import make_episode

        return [make_episode(i) for i in range(n)]
    source = load_episodes(data)
    for ep in source:
        ep.arrays = dict(ep.arrays.items())  # decompress now, outside the timed part
    return [
        Episode(
            arrays=source[i % len(source)].arrays,
            meta=source[i % len(source)].meta,
            name=f"{source[i % len(source)].name}_copy{i // len(source)}",
        )
        for i in range(n)
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--data", help="dataset folder to replicate (default: synthetic episodes)")
    parser.add_argument(
        "--paraphrase", action="store_true", help="also run the template paraphraser"
    )
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    episodes = episodes_in_memory(args.data, args.episodes)
    start = time.perf_counter()
    _, stats = label_episodes(
        episodes, seed=0, paraphraser=TemplateParaphraser() if args.paraphrase else None
    )
    seconds = time.perf_counter() - start
    print(format_stats(stats))
    verdict = "within" if seconds <= BUDGET_S else "OVER"
    print(
        f"labelled {len(episodes)} episodes in {seconds:.2f} s on one core "
        f"({1000 * seconds / len(episodes):.2f} ms/episode), {verdict} the {BUDGET_S:.0f} s budget"
    )


if __name__ == "__main__":
    main()
