"""The oracle experiment (paper Fig. "command-type results"): what steering is worth, knowing all.

The same suite under the all-styles scripted oracle, under each single style and under the
task command alone. Taught in notebook 04_steering_by_hand.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from steerlab.control.runner import (
    FAILURE_PHASES,
    failure_counts,
    pin_checkpoint,
    read_results,
    run_jobs,
    select,
    summarize,
)
from steerlab.control.suites import SPLIT_NAMES, SUITE_FAMILIES, make_suite
from steerlab.conventions import SEEDS
from steerlab.io import file_digest, read_json, write_json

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
    seed: int = SEEDS["report"].start,
    query_every: int = 10,
    backend: str = "process",
    ray_address: str | None = None,
    progress: bool = True,
    out: str | os.PathLike | None = None,
    chooser: str | os.PathLike | None = None,
    ground_points: bool | None = None,
) -> dict:
    """Success per split of the scripted oracle with any style, with each style alone, and of the
    task command alone, all on the same seeded episodes (paper Fig. "command-type results").

    Episodes go to ``results_dir/episodes.jsonl`` (resumable); the returned dict is also
    written to ``out`` (default ``results_dir/oracle.json``). ``methods``: labels of
    `ORACLE_METHODS` to run.
    ``seed``: the suite's first seed (default the report range's; diagnoses use
    ``SEEDS["dev"].start``, `steerlab.conventions.SEEDS`). ``failures``: per method and split,
    where the failed episodes went wrong (`steerlab.control.runner.failure_counts`).
    ``chooser``: a saved `steerlab.affordance.StyleChooser`; adds the method "learned chooser",
    the any-style oracle asking it which style to use. ``ground_points``: the policy's (None:
    `steerlab.policy.GROUND_POINTS`).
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
    base = {"policy": str(policy_ckpt), "query_every": int(query_every)}
    if ground_points is not None:
        base["ground_points"] = bool(ground_points)
    base = pin_checkpoint(base)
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
    chosen = {m: select(rows, specs, controllers[m]) for m in methods}
    doc = {
        "experiment": "oracle",
        "code_version": base["code_version"],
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
            m: {"high_level": controllers[m]["high_level"], **summarize(chosen[m])} for m in methods
        },
        "failures": {m: failure_counts(chosen[m]) for m in methods},
    }
    write_json(out or results_dir / "oracle.json", doc)
    return doc


def format_failures(failures: dict) -> str:
    """``{method: {split: {phase: count}}}`` (an experiment's ``"failures"``) as a text table: one
    row per (method, split), one column per phase of `FAILURE_PHASES`, then the failed total."""
    rows = [(f"{m} / {s}", c) for m, per in failures.items() for s, c in per.items()]
    extra = sorted({p for _, c in rows for p in c} - set(FAILURE_PHASES))
    columns = [*FAILURE_PHASES, *extra, "failed"]
    width = max([len("failed episodes"), *(len(name) for name, _ in rows)]) + 2
    lines = [f"{'failed episodes':<{width}}" + "".join(f"{c:>9}" for c in columns)]
    for name, counts in rows:
        cells = [counts.get(c, 0) for c in columns[:-1]] + [sum(counts.values())]
        lines.append(f"{name:<{width}}" + "".join(f"{v:>9}" for v in cells))
    return "\n".join(lines)


def load_results(path: str | os.PathLike) -> dict:
    """An experiment's results JSON (``data_samples/results/oracle.json``, say); clear errors
    if it is not one."""
    doc = read_json(path, "results file")
    if not isinstance(doc, dict) or not isinstance(doc.get("methods"), dict):
        raise ValueError(
            f"{str(path)!r}: want an object with a 'methods' object (written by oracle_experiment)"
        )
    return doc


def bar_data(experiment: dict, metric: str = "success") -> dict:
    """``{method: {split: (mean, sem)}}`` of an experiment, for
    `steerlab.viz.bar_chart_with_errors`, in the paper's order (methods as in `ORACLE_METHODS`,
    splits as in `SPLIT_NAMES`)."""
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
