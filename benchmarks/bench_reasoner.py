"""Reasoner speed: training steps/s of the default network, and answer latency (rationale +
command).

    python benchmarks/bench_reasoner.py [--checkpoint CKPT] [--threads N] [--steps 20] [--json]

Budget (issue 6): the default training run (`ReasonerConfig.steps` steps) in <= 10 min on
two cores; the printout projects it from the measured step time. Training runs on the threads
`steerlab.runtime.threads` picks (the idle CPUs) unless ``--threads`` says; answers on one
thread. The machine's load average is reported beside every number, because a shared machine
changes them a lot.
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from steerlab import runtime  # noqa: E402
from steerlab.cli import thread_count  # noqa: E402
from steerlab.reasoner import Reasoner, ReasonerConfig, ReasonerNet, ReasonerNetConfig, token_loss  # noqa: E402


def bench_train(threads: int | None, steps: int, seed: int = 0) -> dict:
    """Seconds per optimiser step of the default network on random batches of the default shape,
    on ``threads`` torch threads (None: `steerlab.runtime.threads` picks)."""
    threads = runtime.use_threads(runtime.threads(threads))
    cfg = ReasonerConfig(data="-", out="-")
    torch.manual_seed(seed)
    net = ReasonerNet(
        ReasonerNetConfig(vocab_size=430, max_len=112, task_len=14, image_size=cfg.image_size)
    )
    states = torch.rand(cfg.batch_size, 7, generator=torch.Generator().manual_seed(seed))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr)
    g = torch.Generator().manual_seed(seed)
    B = cfg.batch_size
    images = torch.rand(B, 3, cfg.image_size, cfg.image_size, generator=g)
    tasks = torch.randint(258, 430, (B, 14), generator=g)
    targets = torch.randint(1, 430, (B, 112), generator=g)
    times = []
    for _ in range(steps + 2):
        t0 = time.perf_counter()
        loss = token_loss(net(images, tasks, targets, states), targets, cfg.coord_sigma)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    per_step = float(np.median(times[2:]))
    return {
        "threads": threads,
        "batch_size": B,
        "seconds_per_step": round(per_step, 3),
        "projected_default_run_min": round(per_step * cfg.steps / 60, 1),
        "default_steps": cfg.steps,
    }


def bench_answer(checkpoint: str, threads: int, repeats: int = 5) -> dict:
    """Milliseconds per greedy answer (one camera frame) of a trained reasoner."""
    runtime.use_threads(threads)
    thinker = Reasoner.load(checkpoint)
    image = np.random.default_rng(0).integers(0, 255, (128, 128, 3), dtype=np.uint8)
    state = np.array([0.3, 0.0, 0.15, 0, 0, 0, 1.0], np.float32)
    thinker.answer(image, "put the carrot on the plate", state)
    t0 = time.perf_counter()
    for _ in range(repeats):
        answer = thinker.answer(image, "put the carrot on the plate", state)
    return {
        "ms_per_answer": round(1000 * (time.perf_counter() - t0) / repeats, 1),
        "tokens": len(answer.tokens),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", help="a trained reasoner, to time answers")
    p.add_argument(
        "--threads", type=thread_count, help="training's torch threads (default: the idle CPUs)"
    )
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    result = {
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cores": os.cpu_count(),
        **bench_train(args.threads, args.steps),
    }
    if args.checkpoint:
        result.update(bench_answer(args.checkpoint, threads=1))
    print(
        json.dumps(result) if args.json else "\n".join(f"{k:>28}: {v}" for k, v in result.items())
    )


if __name__ == "__main__":
    main()
