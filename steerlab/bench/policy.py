"""Policy speed: inference latency at batch 1, and training throughput against its raw ceiling
and with one core taken by another program.

`bench_train` times the real pipeline (episodes -> frames -> DataLoader with a
DistributedSampler -> augmentation -> forward/backward/AdamW step) and, in the same run
with the same network and optimiser (one step of each in turn), the same step on
synthetic tensors of identical shape already in memory: the raw ceiling. Their ratio
says whether the data pipeline slows training down. In the same rounds it times the pipeline
again while a busy loop takes one core, with the threads `steerlab.runtime.threads` picks and
with one thread per CPU (the count that ignores the busy core). Results are plain dicts (for
``steerlab bench``).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from steerlab import runtime
from steerlab.conventions import REST_ACTION
from steerlab.policy.checkpoint import load_policy
from steerlab.policy.inference import Policy
from steerlab.policy.model import ModelConfig, SteerablePolicyNet
from steerlab.policy.synthetic import synthetic_dataset
from steerlab.policy.tokens import ActionTokenizer, CommandTokenizer
from steerlab.policy.training import TrainConfig, prepare_training, training_step

BENCH_COMMAND = "move along [82, 78], [97, 97], [121, 134], [178, 118] toward the red block"
#: the least share of quiet training throughput to keep while another program takes one core
BUSY_AIM = 0.45
#: seconds the busy loop runs before the threads are picked (so the pick can see it)
BUSY_START_S = 0.5
#: inference budgets (DESIGN.md): ms per ``Policy.act``, and its most over the raw network
INFER_BUDGET_MS = 10.0
INFER_RATIO_BUDGET = 1.5


@contextmanager
def _busy_core():
    """Another program taking one core: a Python busy loop in a subprocess, killed afterwards."""
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(BUSY_START_S)
        yield proc
    finally:
        proc.kill()
        proc.wait()


def _stand_in_policy(seed: int) -> Policy:
    """An untrained default-size policy with a pool-sized vocabulary and length (speed does not
    depend on weights)."""
    torch.manual_seed(seed)
    tok = CommandTokenizer.from_texts(
        [BENCH_COMMAND, *(f"word{i}" for i in range(100))], max_len=48
    )
    actions = np.random.default_rng(seed).uniform(-0.05, 0.05, size=(256, 7))
    model = SteerablePolicyNet(ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len))
    return Policy(model, tok, ActionTokenizer.fit(actions), parse=lambda text: text)


def bench_infer(
    checkpoint: str | None = None,
    steps: int = 200,
    threads: int = 1,
    render_size: int = 128,
    seed: int = 0,
    busy: bool = True,
) -> dict:
    """Milliseconds per ``Policy.act`` at batch 1 (resize + cached tokens + network + decode),
    beside its raw ceiling: the network's own ``sample`` on input tensors already made.

    The two alternate call by call in one run, so a slow moment of the machine slows both;
    ``act_vs_raw`` is their ratio of medians (budget `INFER_RATIO_BUDGET`). ``busy``: time
    ``act`` again while another program takes one core (a learner's laptop).
    checkpoint: a trained policy (default: an untrained one of the default size).
    render_size: side of the camera image handed to ``act``.
    """
    policy = (
        load_policy(checkpoint, parse=lambda text: text) if checkpoint else _stand_in_policy(seed)
    )
    image = np.random.default_rng(seed).integers(
        0, 256, size=(render_size, render_size, 3), dtype=np.uint8
    )
    state = np.zeros(7, dtype=np.float32)
    command = BENCH_COMMAND if not checkpoint else "move left"
    inputs = policy.network_inputs(image[None], [command], state[None], REST_ACTION[None])

    @torch.inference_mode()
    def raw():
        x, tokens, s, last, pointed = inputs
        policy.model.sample(
            x, tokens, s, last, policy.temperature, policy.generator, policy.arm, pointed
        )

    def timed(fn) -> float:
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    act = lambda: policy.act(image, command, state)  # noqa: E731
    act_s, raw_s, busy_s = [], [], []
    with runtime.using_threads(threads):
        for k in range(steps + 10):
            a, r = timed(act), timed(raw)
            if k >= 10:
                act_s.append(a)
                raw_s.append(r)
        if busy:
            with _busy_core():
                busy_s = [timed(act) for _ in range(steps)]
    ms = lambda xs, q=50: round(float(np.percentile(np.array(xs) * 1000, q)), 3)  # noqa: E731
    out = {
        "infer_ms_median": ms(act_s),
        "infer_ms_p90": ms(act_s, 90),
        "raw_ms_median": ms(raw_s),
        "act_vs_raw": round(ms(act_s) / ms(raw_s), 3),
        "threads": threads,
        "render_size": render_size,
        "image_size": policy.image_size,
        "parameters": policy.model.num_parameters(),
        "checkpoint": checkpoint or "untrained default-size model",
        "budget_ms": INFER_BUDGET_MS,
        "ratio_budget": INFER_RATIO_BUDGET,
    }
    if busy:
        out["busy_infer_ms_median"] = ms(busy_s)
    return out


def bench_train(
    data: str | None = None,
    steps: int = 15,
    rounds: int = 3,
    threads: int | None = None,
    seed: int = 0,
    busy: bool = True,
    **config,
) -> dict:
    """Training samples/s through the real pipeline vs the raw forward+backward ceiling, and
    (``busy``) the pipeline's with a busy loop on one core, as a share of the quiet figure.

    data: a dataset folder (default: a synthetic 40-episode set at 128 x 128 in a temp dir).
    steps x rounds: timed steps of each kind; each round alternates one pipeline step with one
        raw step, then (``busy``) times ``steps`` pipeline steps beside the busy loop with the
        threads `steerlab.runtime.threads` picks then, and a third as many with one per CPU.
    threads: torch threads for every phase (default: `steerlab.runtime.threads`, each phase).
    config: `TrainConfig` overrides (e.g. ``batch_size=32``, ``baseline=True``).
    """
    label = data or "synthetic: 40 episodes x 30 steps, 128 x 128"
    torch_threads = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as tmp, runtime.using_threads(runtime.threads(threads)):
        if data is None:
            data = str(
                synthetic_dataset(
                    Path(tmp) / "data", num_episodes=40, steps=30, image_size=128, seed=seed
                )
            )
        cfg = TrainConfig(
            data=data,
            out=str(Path(tmp) / "unused.pt"),
            seed=seed,
            progress=False,
            device="cpu",
            **config,
        )
        setup = prepare_training(cfg)
        model, device = setup.model.train(), torch.device("cpu")
        optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        first = next(iter(setup.loader))
        raw = {
            "images": torch.rand_like(first["images"]),
            "tokens": first["tokens"].clone(),
            "states": torch.randn_like(first["states"]),
            "last_actions": torch.randn_like(first["last_actions"]),
            "bins": torch.randint(0, 256, first["bins"].shape),
            "points": torch.rand_like(first["points"]) * 2 - 1,
            "point_valid": torch.ones_like(first["point_valid"]),
            "grasp_axis": first["grasp_axis"].clone(),
        }

        def batches():
            epoch = 0
            while True:
                setup.sampler.set_epoch(epoch)
                yield from setup.loader
                epoch += 1

        stream = batches()

        def pipeline_steps(n: int, count: int) -> float:
            """Seconds of ``count`` pipeline steps on ``n`` threads, after one untimed step."""
            runtime.use_threads(n)
            training_step(model, optimizer, next(stream), cfg, device)
            t0 = time.perf_counter()
            for _ in range(count):
                training_step(model, optimizer, next(stream), cfg, device)
            return time.perf_counter() - t0

        for _ in range(3):  # warm-up of both paths
            training_step(model, optimizer, next(stream), cfg, device)
            training_step(model, optimizer, raw, cfg, device)
        pipe_s = raw_s = busy_s = every_cpu_s = 0.0
        every_cpu_steps = max(1, steps // 3)  # the slow way: a third as many steps
        picked: dict[str, list[int]] = {"quiet": [], "busy": []}
        idle: list[float] = []
        for _ in range(rounds):
            idle.append(runtime.idle_cpus())
            picked["quiet"].append(runtime.use_threads(runtime.threads(threads)))
            for _ in range(steps):  # alternate single steps, so CPU contention hits both alike
                t0 = time.perf_counter()
                training_step(model, optimizer, next(stream), cfg, device)
                t1 = time.perf_counter()
                training_step(model, optimizer, raw, cfg, device)
                pipe_s, raw_s = pipe_s + t1 - t0, raw_s + time.perf_counter() - t1
            if busy:
                with _busy_core():
                    picked["busy"].append(runtime.threads(threads))
                    busy_s += pipeline_steps(picked["busy"][-1], steps)
                    every_cpu_s += pipeline_steps(runtime.available_cpus(), every_cpu_steps)
    samples = rounds * steps * cfg.batch_size
    pipeline, ceiling = samples / pipe_s, samples / raw_s
    contention = {}
    if busy:
        contention = {
            "busy_samples_per_s": round(samples / busy_s, 1),
            "busy_vs_quiet": round(samples / busy_s / pipeline, 3),
            "busy_threads": sorted(set(picked["busy"])),
            "busy_one_thread_per_cpu_vs_quiet": round(
                rounds * every_cpu_steps * cfg.batch_size / every_cpu_s / pipeline, 3
            ),
            "busy_aim": BUSY_AIM,
        }
    return {
        "train_samples_per_s": round(pipeline, 1),
        "raw_samples_per_s": round(ceiling, 1),
        "pipeline_vs_raw": round(pipeline / ceiling, 3),
        **contention,
        "batch_size": cfg.batch_size,
        "image_size": cfg.image_size,
        "threads": sorted(set(picked["quiet"])),
        "idle_cpus_before_quiet_rounds": [round(v, 2) for v in idle],
        "cpus": runtime.available_cpus(),
        "torch_threads_outside": torch_threads,
        "train_frames": len(setup.train_set),
        "steps_per_run": cfg.steps,
        "run_minutes_estimate": round(cfg.steps * cfg.batch_size / pipeline / 60, 2),
        "data": label,
        "parameters": model.num_parameters(),
    }
