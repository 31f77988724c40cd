"""Check: would storing the shipped policies in float16 change what they do?

Each shipped policy acts twice on the same closed-loop observations: with its float32 weights
and with the weights rounded to float16 and back. Prints one JSON line per policy: the share
of steps whose 7-D action is identical (1e-4) and the largest difference. Checkpoints are
stored in float16 only where that share is 1.0 (it is not today: they stay float32).

Run: MUJOCO_GL=egl python benchmarks/checkpoint_precision.py [--episodes 6] [--steps 20]
"""

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from steerlab import sim  # noqa: E402
from steerlab.conventions import SEEDS  # noqa: E402
from steerlab.io import data_samples  # noqa: E402
from steerlab.policy import load_policy  # noqa: E402


def rounded(policy):
    """``policy`` with every floating weight and buffer rounded to float16 and back (in place)."""
    with torch.no_grad():
        for t in [*policy.model.parameters(), *policy.model.buffers()]:
            if t.is_floating_point():
                t.copy_(t.half().float())
    return policy


def compare(path, episodes: int, steps: int) -> dict:
    full, half = load_policy(path), rounded(load_policy(path))
    diffs = []
    for i in range(episodes):
        seed = SEEDS["dev"].start + i
        task, _ = sim.sample_task("put", np.random.default_rng(seed))
        env = sim.SteerEnv(task)
        obs, _ = env.reset(seed=seed)
        full.reset(), half.reset()
        for _ in range(steps):
            a = full.act(obs["image"], task.instruction, obs["state"])
            b = half.act(obs["image"], task.instruction, obs["state"])
            diffs.append(float(np.abs(a - b).max()))
            obs = env.step(a)[0]
        env.close()
    diffs = np.asarray(diffs)
    return {
        "checkpoint": str(path),
        "steps": int(diffs.size),
        "identical_share": round(float((diffs <= 1e-4).mean()), 3),
        "max_abs_diff": round(float(diffs.max()), 4),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for name in ("steerable", "baseline"):
        path = data_samples() / "checkpoints" / f"{name}.pt"
        print(json.dumps(compare(path, args.episodes, args.steps)))
