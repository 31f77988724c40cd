"""Reasoner speed: training steps/s of the default network, and answer latency (rationale +
command).

    python benchmarks/bench_reasoner.py [--checkpoint CKPT ...] [--answers-only] [--threads N]
        [--steps 20] [--repeats 5] [--json]

Budgets: the default training run (`ReasonerConfig.steps` steps) in <= 10 min on two cores
(issue 6; the printout projects it from the measured step time); one query, a greedy answer
with its rationale, in <= 50 ms (issue 19). Training runs on the threads
`steerlab.runtime.threads` picks (the idle CPUs) unless ``--threads`` says; answers on one
thread, each on the policy camera's first frame of four seeded tasks (put, move_near, stack,
reach), ``--repeats`` times. The machine's load average is reported beside every number,
because a shared machine changes them a lot.
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from steerlab import runtime, sim  # noqa: E402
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


def scenes() -> list[tuple[np.ndarray, str, np.ndarray]]:
    """``(image, task, state)`` at the start of four seeded in-distribution tasks."""
    out = []
    for family in ("put", "move_near", "stack", "reach"):
        task, layout = sim.sample_task(family, np.random.default_rng(0))
        env = sim.SteerEnv(task)
        obs, _ = env.reset(seed=0, options={"layout": layout})
        env.close()
        out.append((obs["image"], task.instruction, obs["state"]))
    return out


def bench_answer(checkpoint: str, queries: list, threads: int, repeats: int) -> dict:
    """Milliseconds per greedy answer (one camera frame) of a trained reasoner: median and
    90th percentile over ``repeats`` rounds of ``queries``, after one unmeasured round."""
    runtime.use_threads(threads)
    thinker = Reasoner.load(checkpoint)
    times, tokens = [], []
    for round_ in range(repeats + 1):
        for image, task, state in queries:
            t0 = time.perf_counter()
            answer = thinker.answer(image, task, state)
            if round_:
                times.append(time.perf_counter() - t0)
                tokens.append(len(answer.tokens))
    return {
        "checkpoint": checkpoint,
        "ms_per_answer": round(1000 * float(np.median(times)), 1),
        "ms_per_answer_p90": round(1000 * float(np.percentile(times, 90)), 1),
        "tokens_per_answer": round(float(np.mean(tokens)), 1),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", default=[], help="a trained reasoner")
    p.add_argument("--answers-only", action="store_true", help="time answers, not training")
    p.add_argument(
        "--threads", type=thread_count, help="training's torch threads (default: the idle CPUs)"
    )
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--repeats", type=int, default=5, help="rounds of the four answers")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    if args.answers_only and not args.checkpoint:
        p.error("--answers-only needs a --checkpoint")
    result = {"load_average_1min": round(os.getloadavg()[0], 2), "cores": os.cpu_count()}
    if not args.answers_only:
        result.update(bench_train(args.threads, args.steps))
    if args.checkpoint:
        queries = scenes()
        result["answers"] = [
            bench_answer(c, queries, threads=1, repeats=args.repeats) for c in args.checkpoint
        ]
    print(
        json.dumps(result) if args.json else "\n".join(f"{k:>28}: {v}" for k, v in result.items())
    )


if __name__ == "__main__":
    main()
