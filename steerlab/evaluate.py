"""Evaluation: seeded suites over the four splits, a parallel runner, and statistics.

A *suite* is a list of `EpisodeSpec` (family, split, seed); a *controller* is a
JSON-able dict naming the low-level checkpoint and the high level (see
`steerlab.control.make_high_level`). `run_suite` runs episodes in spawned worker
processes, appends each finished episode to a JSONL file at once (an interrupted run
keeps what it finished and resumes where it stopped), then summarises mean ± standard
error per split. Taught in notebook 04_steering_by_hand.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

#: split -> task families evaluated on it (SimplerEnv runs >= 24 episodes per task)
SUITE_FAMILIES = {
    "in_distribution": ("put", "move_near", "stack"),
    "motion": ("put",),
    "spatial": ("put",),
    "semantic": ("put",),
}
SPLIT_NAMES = tuple(SUITE_FAMILIES)


@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: which task family, which split, which seed."""

    family: str
    split: str
    seed: int


def make_suite(splits=SPLIT_NAMES, episodes_per_task: int = 24, seed: int = 10_000, families=None) -> list[EpisodeSpec]:
    """Seeded episode specs; seeds start far from the training seeds (0..) on purpose."""
    specs = []
    for split in splits:
        if split not in SUITE_FAMILIES:
            raise ValueError(f"unknown split {split!r}; splits: {list(SUITE_FAMILIES)}")
        for family in families or SUITE_FAMILIES[split]:
            specs += [EpisodeSpec(family, split, seed + i) for i in range(episodes_per_task)]
    return specs


def mean_sem(values) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for fewer than two values)."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return float("nan"), float("nan")
    sem = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else 0.0
    return float(x.mean()), sem


def code_version() -> str:
    """The git commit of the steerlab checkout, or the package version outside git."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            return out.stdout.strip()
    except OSError:
        pass
    from steerlab import __version__
    return __version__


# --------------------------------------------------------------------- workers

_POLICIES: dict = {}


def _policy(path: str):
    """One loaded policy per worker process and checkpoint."""
    if path not in _POLICIES:
        import torch
        from steerlab.policy import load_policy

        torch.set_num_threads(1)
        _POLICIES[path] = load_policy(path)
    return _POLICIES[path]


def run_episode(spec: EpisodeSpec, controller: dict) -> dict:
    """Run one evaluation episode; returns its JSON-able result row."""
    from steerlab.control import make_high_level, run_hierarchical
    from steerlab.sim import SteerEnv, sample_task

    rng = np.random.default_rng(spec.seed)
    task, layout = sample_task(spec.family, rng, split=spec.split)
    env = SteerEnv(task)
    try:
        high = make_high_level(controller.get("high_level", "task"), seed=spec.seed)
        rollout = run_hierarchical(env, _policy(controller["policy"]), high, seed=spec.seed, layout=layout,
                                   query_every=int(controller.get("query_every", 10)))
    finally:
        env.close()
    return {
        **asdict(spec),
        "controller": controller_key(controller),
        "instruction": task.instruction,
        "success": bool(rollout.success["success"]),
        "partial": bool(rollout.success["partial"]),
        "moved_correct": bool(rollout.success.get("moved_correct", False)),
        "steps": rollout.steps,
        "refused": rollout.refused,
        "unstable": rollout.unstable,
        "timeline": rollout.timeline(),
    }


def _run_job(job):
    spec, controller = job
    return run_episode(spec, controller)


def controller_key(controller: dict) -> str:
    """A stable name for a controller, used to resume and to group results."""
    return json.dumps(controller, sort_keys=True)


def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a results JSONL file; a torn last line (a crash mid-append) is ignored."""
    path = Path(path)
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def run_suite(specs: list[EpisodeSpec], controller: dict, results: str | os.PathLike, workers: int = 2,
              progress: bool = True) -> dict:
    """Run every spec not yet in ``results`` (JSONL), appending rows as episodes finish.

    Returns `summarize` of all rows for this controller. Workers are spawned processes.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm.auto import tqdm

    if not Path(controller["policy"]).exists():
        raise FileNotFoundError(f"policy checkpoint {controller['policy']!r} does not exist")
    results = Path(results)
    results.parent.mkdir(parents=True, exist_ok=True)
    key = controller_key(controller)
    done = {(r["family"], r["split"], r["seed"]) for r in read_results(results) if r["controller"] == key}
    todo = [s for s in specs if (s.family, s.split, s.seed) not in done]
    t0 = time.perf_counter()
    bar = tqdm(total=len(todo), desc="evaluating", unit="ep", disable=not progress)
    with open(results, "a") as sink:
        def keep(row):
            sink.write(json.dumps(row) + "\n")
            sink.flush()
            bar.update()

        if workers == 1:
            for spec in todo:
                keep(run_episode(spec, controller))
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
                futures = [pool.submit(_run_job, (spec, controller)) for spec in todo]
                for future in as_completed(futures):
                    keep(future.result())
    bar.close()
    wanted = {(s.family, s.split, s.seed) for s in specs}
    rows = [r for r in read_results(results) if r["controller"] == key and (r["family"], r["split"], r["seed"]) in wanted]
    summary = summarize(rows)
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    summary["code_version"] = code_version()
    summary["controller"] = controller
    return summary


def summarize(rows: list[dict]) -> dict:
    """Success and partial success, mean ± s.e., per split and overall."""
    out = {"episodes": len(rows), "splits": {}}
    for split in sorted({r["split"] for r in rows}):
        sel = [r for r in rows if r["split"] == split]
        out["splits"][split] = {
            "episodes": len(sel),
            "success": mean_sem([r["success"] for r in sel]),
            "partial": mean_sem([r["partial"] for r in sel]),
            "seeds": sorted(r["seed"] for r in sel),
        }
    out["success"] = mean_sem([r["success"] for r in rows])
    return out
