"""Evaluation: seeded suites over the four splits, a parallel episode runner, statistics, the oracle experiment.

A *suite* is a list of `EpisodeSpec` (family, split, seed); a *controller* is a
JSON-able dict naming the low-level checkpoint and the high level (see
`steerlab.control.make_high_level`). `run_suite` runs episodes in spawned worker
processes (or, with ``backend="ray"``, as Ray tasks on a local instance or a cluster),
appends each finished episode to a JSONL file at once (an interrupted run keeps what it
finished and resumes where it stopped), then summarises mean ± standard error per split.
Other suites (`steerlab.incontext.rubrics`) reuse the runner with their own episode function and
summary. `oracle_experiment` is the paper's first experiment on top of it: the same suite
under the all-styles scripted oracle, under each single style and under the task command
alone. Taught in notebook 04_steering_by_hand.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, astuple, dataclass, fields
from pathlib import Path

import numpy as np

from steerlab.io import code_version, file_digest, read_json, write_json
from steerlab.stats import mean_sem

#: split -> task families evaluated on it (SimplerEnv runs >= 24 episodes per task)
SUITE_FAMILIES = {
    "in_distribution": ("put", "move_near", "stack"),
    "motion": ("put",),
    "spatial": ("put",),
    "semantic": ("put",),
}
SPLIT_NAMES = tuple(SUITE_FAMILIES)
BACKENDS = ("process", "ray")


@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: which task family, which split, which seed."""

    family: str
    split: str
    seed: int


def make_suite(
    splits=SPLIT_NAMES, episodes_per_task: int = 24, seed: int = 10_000, families=None
) -> list[EpisodeSpec]:
    """Seeded episode specs, ``episodes_per_task`` per (split, family); seeds start far from
    the training seeds (0..) on purpose, and every split reuses the same seeds."""
    if isinstance(splits, str):
        splits = (splits,)
    if not isinstance(episodes_per_task, int) or episodes_per_task < 1:
        raise ValueError(
            f"make_suite: episodes_per_task must be a positive int, got {episodes_per_task!r}"
        )
    specs = []
    for split in splits:
        if split not in SUITE_FAMILIES:
            raise ValueError(f"make_suite: unknown split {split!r}; splits: {list(SUITE_FAMILIES)}")
        from steerlab.sim import SPLIT_FAMILIES

        for family in families or SUITE_FAMILIES[split]:
            if family not in SPLIT_FAMILIES[split]:
                raise ValueError(
                    f"make_suite: family {family!r} is not defined on split {split!r}; "
                    f"defined: {SPLIT_FAMILIES[split]}"
                )
            specs += [EpisodeSpec(family, split, seed + i) for i in range(episodes_per_task)]
    return specs


# --------------------------------------------------------------------- workers

_POLICIES: dict = {}


def cached_policy(path: str, temperature: float | None = None, arm: str | None = None):
    """One loaded policy per worker process, checkpoint, sampling temperature and arm decoding (None: the
    defaults, `steerlab.policy.TEMPERATURE` and `steerlab.policy.ARM_DECODING`)."""
    if (path, temperature, arm) not in _POLICIES:
        import torch

        from steerlab.policy import ARM_DECODING, TEMPERATURE, load_policy

        torch.set_num_threads(1)
        temperature_or_default = TEMPERATURE if temperature is None else temperature
        _POLICIES[path, temperature, arm] = load_policy(
            path, temperature=temperature_or_default, arm=ARM_DECODING if arm is None else arm
        )
    return _POLICIES[path, temperature, arm]


def styles_of(queries) -> dict[str, int]:
    """``{style: count}`` of the valid commands among a rollout's `steerlab.control.Query` list."""
    from steerlab.commands import parse, style_of

    return dict(Counter(style_of(parse(q.text)) for q in queries if q.text is not None and q.valid))


def run_episode(spec: EpisodeSpec, controller: dict) -> dict:
    """Run one evaluation episode; returns its JSON-able result row (timeline included)."""
    from steerlab.control import make_high_level, run_hierarchical
    from steerlab.sim import SteerEnv, sample_task

    t0 = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    task, layout = sample_task(spec.family, rng, split=spec.split)
    env = SteerEnv(task)
    try:
        high = make_high_level(controller.get("high_level", "task"), seed=spec.seed)
        policy = cached_policy(
            controller["policy"], controller.get("temperature"), controller.get("arm")
        )
        # the gate is the policy's own encoder: the grammar, then the tokenizer's length limit
        rollout = run_hierarchical(
            env,
            policy,
            high,
            seed=spec.seed,
            layout=layout,
            parse=policy.encode_command,
            query_every=int(controller.get("query_every", 10)),
        )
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
        "styles": styles_of(rollout.queries),
        "high_level_stats": dict(getattr(high, "stats", {})),  # e.g. the reasoner's fallbacks
        "timeline": rollout.timeline(),
        "seconds": round(time.perf_counter() - t0, 2),
    }


def _run_job(job):
    episode_fn, spec, controller = job
    return (episode_fn or run_episode)(spec, controller)  # looked up late: tests patch run_episode


def controller_key(controller: dict) -> str:
    """A stable name for a controller, used to resume and to group results."""
    return json.dumps(controller, sort_keys=True)


def pin_checkpoint(controller: dict) -> dict:
    """``controller`` with ``"checkpoint"``, the policy file's digest, and ``"arm"``, its arm decoding
    (the default unless given), so results of a retrained checkpoint at the same path, or of
    another decoding, are never mixed with older ones."""
    from steerlab.policy import ARM_DECODING

    path = controller.get("policy")
    if not path or not Path(path).is_file():
        raise FileNotFoundError(f"policy checkpoint {path!r} does not exist")
    return {"arm": ARM_DECODING, **controller, "checkpoint": file_digest(path)}


def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a results JSONL file; a torn last line (a crash mid-append) is ignored."""
    rows = []
    for line in Path(path).read_text().splitlines() if Path(path).exists() else []:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def _key(spec, controller: dict) -> tuple:
    return (controller_key(controller), type(spec).__name__, *astuple(spec))


def _row_key(row: dict, spec_type) -> tuple:
    """`_key` of a result row, read as an episode of the spec dataclass ``spec_type`` (its fields are in the row)."""
    return (
        row.get("controller"),
        spec_type.__name__,
        *(row.get(f.name) for f in fields(spec_type)),
    )


def run_jobs(
    jobs: list[tuple],
    results: str | os.PathLike,
    workers: int = 2,
    backend: str = "process",
    ray_address: str | None = None,
    progress: bool = True,
    episode_fn: Callable | None = None,
) -> int:
    """Run every ``(spec, controller)`` not yet in ``results`` (JSONL), appending rows as they finish.

    backend: ``"process"`` (spawned worker processes; ``workers=1`` runs in this process)
    or ``"ray"`` (Ray tasks, one CPU each, on a local instance with ``workers`` CPUs or on
    the cluster at ``ray_address``; needs ``pip install 'steerlab[ray]'``).
    episode_fn: ``(spec, controller) -> row`` (default `run_episode`), a top-level function
    so that spawned workers can import it; a row holds the spec's fields and ``"controller"``
    (`controller_key`), which name the episode when resuming. Returns the number run now.
    """
    from tqdm.auto import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"run_jobs: backend must be one of {BACKENDS}, got {backend!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"run_jobs: workers must be a positive int, got {workers!r}")
    results = Path(results)
    results.parent.mkdir(parents=True, exist_ok=True)
    done = {_row_key(r, t) for r in read_results(results) for t in {type(s) for s, _ in jobs}}
    todo = list(
        {_key(s, c): (episode_fn, s, c) for s, c in jobs if _key(s, c) not in done}.values()
    )  # each once
    bar = tqdm(total=len(todo), desc="evaluating", unit="ep", disable=not progress)
    with open(results, "a") as sink:
        if sink.tell() and results.read_bytes()[-1:] != b"\n":
            sink.write("\n")  # end a line torn by a crash, so the next row starts clean

        def keep(row):
            sink.write(json.dumps(row) + "\n")
            sink.flush()
            bar.update()

        if backend == "ray":
            _run_ray(todo, keep, workers, ray_address)
        elif workers == 1 or len(todo) <= 1:
            for job in todo:
                keep(_run_job(job))
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(
                max_workers=workers, mp_context=mp.get_context("spawn")
            ) as pool:
                futures = [pool.submit(_run_job, job) for job in todo]
                try:
                    for future in as_completed(futures):
                        keep(future.result())
                finally:  # interrupted: drop what has not started, keep what finished
                    pool.shutdown(cancel_futures=True)
    bar.close()
    return len(todo)


def _run_ray(todo, keep, workers: int, address: str | None) -> None:
    """Fan ``todo`` out as Ray tasks; rows are kept in the order they finish."""
    try:
        import ray
    except ImportError:
        raise ImportError("backend='ray' needs Ray: pip install 'steerlab[ray]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs = (
            {"address": address} if address else {"num_cpus": workers, "include_dashboard": False}
        )
        ray.init(
            log_to_driver=False,
            runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}},
            **kwargs,
        )
    try:
        task = ray.remote(num_cpus=1)(_run_job)
        pending = [task.remote(job) for job in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            keep(ray.get(ready[0]))
    finally:
        if started:
            ray.shutdown()


def run_suite(
    specs: list,
    controller: dict,
    results: str | os.PathLike,
    workers: int = 2,
    progress: bool = True,
    backend: str = "process",
    ray_address: str | None = None,
    episode_fn: Callable | None = None,
    summary_fn: Callable[[list[dict]], dict] | None = None,
) -> dict:
    """Run ``specs`` under one controller (see `run_jobs`); returns ``summary_fn`` (default
    `summarize`) of its rows for ``specs``, with the code version, the controller and the
    wall time of this call."""
    controller = pin_checkpoint(controller)
    t0 = time.perf_counter()
    run_jobs(
        [(s, controller) for s in specs],
        results,
        workers,
        backend,
        ray_address,
        progress,
        episode_fn,
    )
    summary = (summary_fn or summarize)(select(read_results(results), specs, controller))
    summary.update(
        seconds=round(time.perf_counter() - t0, 1),
        code_version=code_version(),
        controller=controller,
    )
    return summary


def select(rows: list[dict], specs: list, controller: dict) -> list[dict]:
    """The rows of ``controller`` for ``specs``, one per episode (the first if repeated), in ``specs`` order."""
    found: dict = {}
    for r in rows:
        for t in {type(s) for s in specs}:
            found.setdefault(_row_key(r, t), r)
    return [found[k] for k in dict.fromkeys(_key(s, controller) for s in specs) if k in found]


def summarize(rows: list[dict]) -> dict:
    """Success and partial success, mean ± s.e., per split (and per family in it) and overall."""
    out = {"episodes": len(rows), "splits": {}}
    for split in sorted({r["split"] for r in rows}):
        sel = [r for r in rows if r["split"] == split]
        out["splits"][split] = {
            "episodes": len(sel),
            "success": mean_sem([r["success"] for r in sel]),
            "partial": mean_sem([r["partial"] for r in sel]),
            "seeds": sorted({r["seed"] for r in sel}),
            "families": {
                f: {
                    "episodes": sum(r["family"] == f for r in sel),
                    "success": mean_sem([r["success"] for r in sel if r["family"] == f]),
                }
                for f in sorted({r["family"] for r in sel})
            },
        }
    out["success"] = mean_sem([r["success"] for r in rows])
    out["partial"] = mean_sem([r["partial"] for r in rows])
    out["styles"] = dict(
        sorted(sum((Counter(r.get("styles", {})) for r in rows), Counter()).items())
    )
    return out


# --------------------------------------------------------------------- the oracle experiment

#: bar label -> high level, in the order of the paper's figure (task-level language first)
ORACLE_METHODS = {
    "task": "task",
    "subtask": "oracle:subtask",
    "motion": "oracle:motion",
    "trace/point": "oracle:trace_point",
    "combination": "oracle:combination",
    "all styles": "oracle:any",
}
#: the method `oracle_experiment` adds when given a style chooser
LEARNED_METHOD = "learned chooser"


def oracle_experiment(
    policy_ckpt: str | os.PathLike,
    splits=SPLIT_NAMES,
    episodes_per_task: int = 24,
    workers: int = 2,
    results_dir: str | os.PathLike = "runs/oracle",
    methods=None,
    seed: int = 10_000,
    query_every: int = 10,
    backend: str = "process",
    ray_address: str | None = None,
    progress: bool = True,
    out: str | os.PathLike | None = None,
    chooser: str | os.PathLike | None = None,
) -> dict:
    """Success per split of the scripted oracle with any style, with each style alone, and of the
    task command alone, all on the same seeded episodes (paper Fig. "command-type results").

    Episodes go to ``results_dir/episodes.jsonl`` (resumable); the returned dict is also
    written to ``out`` (default ``results_dir/oracle.json``). ``methods``: labels of `ORACLE_METHODS` to run.
    ``chooser``: a saved `steerlab.affordance.StyleChooser`; adds the method "learned chooser",
    the any-style oracle asking it which style to use.
    """
    methods = (
        list(ORACLE_METHODS)
        if methods is None
        else [methods]
        if isinstance(methods, str)
        else list(methods)
    )
    unknown = [m for m in methods if m not in ORACLE_METHODS]
    if unknown:
        raise ValueError(
            f"oracle_experiment: unknown methods {unknown}; methods: {list(ORACLE_METHODS)}"
        )
    specs = make_suite(splits, episodes_per_task, seed)
    base = pin_checkpoint({"policy": str(policy_ckpt), "query_every": int(query_every)})
    controllers = {m: {**base, "high_level": ORACLE_METHODS[m]} for m in methods}
    if chooser is not None:
        controllers[LEARNED_METHOD] = {
            **base,
            "high_level": f"{ORACLE_METHODS['all styles']}:learned={chooser}",
            "chooser": file_digest(chooser),
        }
        methods.append(LEARNED_METHOD)
    results_dir = Path(results_dir)
    episodes = results_dir / "episodes.jsonl"
    t0 = time.perf_counter()
    # interleave methods so that every method has results early on, whatever stops the run
    jobs = [(s, controllers[m]) for s in specs for m in methods]
    ran = run_jobs(jobs, episodes, workers, backend, ray_address, progress)
    rows = read_results(episodes)
    doc = {
        "experiment": "oracle",
        "code_version": code_version(),
        "checkpoints": {"policy": {"path": str(policy_ckpt), "sha256_12": base["checkpoint"]}},
        "suite": {
            "splits": list(dict.fromkeys([splits] if isinstance(splits, str) else splits)),
            "episodes_per_task": episodes_per_task,
            "seed": seed,
            "families": {s: list(SUITE_FAMILIES[s]) for s in SUITE_FAMILIES},
            "query_every": int(query_every),
        },
        "run": {
            "workers": workers,
            "backend": backend,
            "episodes_run": ran,
            "cpu_count": os.cpu_count(),
            "seconds": round(time.perf_counter() - t0, 1),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
        "methods": {
            m: {
                "high_level": controllers[m]["high_level"],
                **summarize(select(rows, specs, controllers[m])),
            }
            for m in methods
        },
    }
    write_json(out or results_dir / "oracle.json", doc)
    return doc


def load_results(path: str | os.PathLike) -> dict:
    """An experiment's results JSON (e.g. ``data_samples/results/oracle.json``); clear errors if not one."""
    doc = read_json(path, "results file")
    if not isinstance(doc, dict) or not isinstance(doc.get("methods"), dict):
        raise ValueError(
            f"{str(path)!r}: want an object with a 'methods' object (written by oracle_experiment)"
        )
    return doc


def bar_data(experiment: dict, metric: str = "success") -> dict:
    """``{method: {split: (mean, sem)}}`` of an experiment, for `steerlab.viz.bar_chart_with_errors`,
    in the paper's order (methods as in `ORACLE_METHODS`, splits as in `SPLIT_NAMES`)."""
    if metric not in ("success", "partial"):
        raise ValueError(f"bar_data: metric must be 'success' or 'partial', got {metric!r}")
    rank = lambda order: lambda k: (order.index(k) if k in order else len(order), k)  # noqa: E731  (JSON sorts keys)
    methods = sorted(experiment["methods"], key=rank(list(ORACLE_METHODS)))
    return {
        m: {
            s: tuple(experiment["methods"][m]["splits"][s][metric])
            for s in sorted(experiment["methods"][m]["splits"], key=rank(list(SPLIT_NAMES)))
        }
        for m in methods
    }


def plot_experiment(experiment: dict, metric: str = "success", title: str | None = None, ax=None):
    """The paper-style grouped bar chart (±1 s.e.) of an experiment; returns a `PlotFigure`."""
    from steerlab.viz import bar_chart_with_errors

    n = experiment.get("suite", {}).get("episodes_per_task", "?")
    title = title or f"oracle steering: {metric} ({n} episodes per task)"
    return bar_chart_with_errors(
        bar_data(experiment, metric), title=title, ax=ax, ylabel=f"{metric} rate"
    )


def oracle_trend(bars: dict) -> dict[str, bool]:
    """The paper's reported trend, claim by claim, checked on `bar_data` of an oracle experiment."""
    singles = [m for m in ("subtask", "motion", "trace/point", "combination") if m in bars]
    splits = sorted(set.intersection(*(set(v) for v in bars.values()))) if bars else []
    at = lambda method, split: bars[method][split][0]  # noqa: E731
    out = {}
    if "all styles" in bars:
        out["all styles nearly saturate (>= 0.8 on every split)"] = all(
            at("all styles", s) >= 0.8 for s in splits
        )
        out["all styles >= every single style, on every split"] = all(
            at("all styles", s) >= at(m, s) for m in singles for s in splits
        )
    if "task" in bars and singles:
        out["every single style beats the task command alone"] = all(
            at(m, s) > at("task", s) for m in singles for s in splits
        )
    for style, split in (("trace/point", "semantic"), ("motion", "spatial")):
        if style in bars and split in splits:
            others = [at(m, split) for m in singles if m != style]
            out[f"{style} leads the single styles on {split}"] = at(style, split) > max(
                others, default=-1.0
            )
    return out
