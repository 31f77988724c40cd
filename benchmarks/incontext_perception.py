"""Benchmark: the offline planner's VLM perception against the privileged parse, first scene.

Run: python benchmarks/incontext_perception.py [--episodes 4] [--seeds dev|report] [--vlm CKPT]
For each rubric-suite episode (`steerlab.incontext.make_rubric_suite`, ``--episodes`` per task,
from the first seed of the rubric range) it parses the first image both ways and counts the
objects the privileged parse sees that the VLM's inventory lacks (``missed``: the distractors a
put task does not name are never asked about), those the VLM keeps that are not there
(``phantom``), and the pixel distance of each VLM point to the privileged point of the same
label. Prints one JSON line per task, then a summary line.
"""

import argparse
import json
import math
import time

import numpy as np

from steerlab.conventions import SEEDS
from steerlab.incontext import SUITE_TASKS, make_perception, make_rubric_suite, suite_task
from steerlab.sim import SteerEnv, sample_layout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4, help="episodes per task")
    ap.add_argument("--seeds", choices=["dev", "report"], default="dev")
    ap.add_argument("--vlm", help="VLM checkpoint (default the shipped one)")
    args = ap.parse_args()
    seed = SEEDS[f"rubric_{args.seeds}"].start
    eyes = make_perception(f"vlm={args.vlm}" if args.vlm else "vlm")
    truth = make_perception("privileged")
    errors: list[float] = []
    total = {"scenes": 0, "objects": 0, "missed": 0, "phantom": 0}
    t0 = time.perf_counter()
    for task_name in SUITE_TASKS:
        row = {"task": task_name, "scenes": 0, "objects": 0, "missed": 0, "phantom": 0}
        for spec in make_rubric_suite(args.episodes, seed=seed, tasks=[task_name]):
            task, _ = suite_task(spec)
            env = SteerEnv(task)
            layout = sample_layout(task, np.random.default_rng([spec.seed, 1]))
            obs, _ = env.reset(seed=spec.seed, options={"layout": layout})
            eyes.reset(env)
            truth.reset(env)
            seen, real = eyes.scene(obs), truth.scene(obs)
            env.close()
            labels, said = [o.label for o in real.objects], [o.label for o in seen.objects]
            row["scenes"] += 1
            row["objects"] += len(labels)
            row["missed"] += sum(label not in said for label in labels)
            row["phantom"] += sum(label not in labels for label in said)
            for o in seen.objects:
                twins = [r.point for r in real.objects if r.label == o.label]
                if twins:
                    errors.append(min(math.dist(o.point, p) for p in twins))
        print(json.dumps(row))
        for k in total:
            total[k] += row[k]
    hits = np.asarray(errors) <= 10
    print(
        json.dumps(
            {
                **total,
                "seeds": args.seeds,
                "points": len(errors),
                "median_px": round(float(np.median(errors)), 1),
                "within_10px": round(float(hits.mean()), 3),
                "seconds": round(time.perf_counter() - t0, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
