"""The experiment: collect affordance data, learn a style chooser, and compare it with the
hand-written rules.

`affordance_experiment` runs every stage, each resumable, into one folder: the
affordance data (`collect_affordances`), the offline chooser and its online improvement
(`improve_online`), the learning curve on held-out states, then closed-loop episodes
on the oracle splits (the scripted oracle and the offline in-context planner, each with
its own rules and with the learned chooser, on the same seeded episodes) and on the
multi-step rubric suite (the planner, with and without the chooser). The result names
what was measured: success (or task progress) per split, mean ± s.e., the paired
difference learned - rules, the chooser's posterior per situation (the heat map) and,
context by context, whether its favourite style is the paper's.

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from steerlab.affordance.chooser import ARMS, StyleChooser
from steerlab.affordance.learning import improve_online, learning_curve, split_rows
from steerlab.affordance.rollouts import (
    STATE_SEED,
    collect_affordances,
    make_states,
    trial_settings,
    trials,
)
from steerlab.affordance.situation import context_label
from steerlab.control.runner import cached_policy, read_results, run_suite, select
from steerlab.control.suites import SPLIT_NAMES, make_suite
from steerlab.io import code_version, file_digest
from steerlab.stats import mean_sem

ONLINE_SEED = STATE_SEED + 10_000  # the online trials' states: none of them is an offline state
#: context -> (the style the paper reports winning there, its finding)
PAPER_PATTERN = {
    "novel": ("point", "points for unfamiliar objects"),
    "relation": ("motion", "motions for spatial relations"),
    "raised": ("trace", "traces for unusual heights"),
    "familiar": ("subtask", "subtasks for familiar parts"),
}
#: compared high levels: label -> (suite, high-level name; "{learned}" is the chooser suffix)
CONTROLLERS = {
    "oracle rules": ("oracle", "oracle:any"),
    "oracle + learned": ("oracle", "oracle{learned}"),
    "planner rules": ("both", "incontext:offline:privileged"),
    "planner + learned": ("both", "incontext:offline:privileged{learned}"),
}
PAIRS = (("oracle + learned", "oracle rules"), ("planner + learned", "planner rules"))


def paper_pattern(chooser: StyleChooser) -> list[dict]:
    """Per context of `PAPER_PATTERN` the chooser has data for: its favourite style beside the
    paper's."""
    rows, means, counts = chooser.table("context")
    out = []
    for context, (style, finding) in PAPER_PATTERN.items():
        if context in rows:
            k = rows.index(context)
            best = chooser.best(context)
            out.append(
                {
                    "context": context,
                    "finding": finding,
                    "paper": style,
                    "learned": best,
                    "agrees": best == style,
                    "trials": int(counts[k].sum()),
                    "means": dict(zip(chooser.arms, np.round(means[k], 3).tolist())),
                }
            )
    return out


def heatmap_data(chooser: StyleChooser) -> dict:
    """The chooser's posterior means per context (rows) and arm (columns), with trial counts and
    labels."""
    rows, means, counts = chooser.table("context")
    return {
        "rows": rows,
        "labels": [context_label(r) for r in rows],
        "arms": list(chooser.arms),
        "means": np.round(means, 4).tolist(),
        "counts": counts.astype(int).tolist(),
    }


def _paired(rows_a: list[dict], rows_b: list[dict], metric: str) -> tuple[float, float]:
    """Mean ± s.e. of the per-episode difference a - b (episodes matched by their spec fields)."""
    key = lambda r: (r.get("family"), r.get("split"), r.get("task"), r.get("prompt"), r["seed"])  # noqa: E731
    b = {key(r): float(r[metric]) for r in rows_b}
    return mean_sem([float(r[metric]) - b[key(r)] for r in rows_a if key(r) in b])


def compare(
    policy_ckpt,
    chooser_path,
    results_dir,
    splits=SPLIT_NAMES,
    episodes_per_task: int = 6,
    rubric_tasks=None,
    rubric_episodes: int = 2,
    queries: int | None = None,
    workers: int = 2,
    backend: str = "process",
    progress: bool = True,
) -> dict:
    """Closed-loop comparison of `CONTROLLERS` on the oracle splits (success) and, for the planner,
    on the rubric suite (task progress, %); rows go to ``results_dir/{episodes,rubrics}.jsonl``
    (resumable)."""
    from steerlab.incontext.rubrics import (
        QUERY_EVERY,
        SUITE_TASKS,
        make_rubric_suite,
        run_rubric_suite,
    )

    results_dir = Path(results_dir)
    learned, sha = f":learned={chooser_path}", file_digest(chooser_path)
    suite = make_suite(splits, episodes_per_task)
    rubric = (
        make_rubric_suite(rubric_episodes, tasks=rubric_tasks or SUITE_TASKS)
        if rubric_episodes
        else []
    )
    table, rows = [], {}
    for label, (where, name) in CONTROLLERS.items():
        ctrl = {
            "policy": str(policy_ckpt),
            "high_level": name.format(learned=learned),
            "query_every": 10,
        }
        if "{learned}" in name:
            ctrl["chooser"] = sha
        summary = run_suite(suite, ctrl, results_dir / "episodes.jsonl", workers, progress, backend)
        rows[("oracle splits", label)] = select(
            read_results(results_dir / "episodes.jsonl"), suite, summary["controller"]
        )
        for split, s in summary["splits"].items():
            table.append(
                {
                    "suite": "oracle splits",
                    "split": split,
                    "controller": label,
                    "metric": "success",
                    "value": s["success"],
                    "episodes": s["episodes"],
                }
            )
        if where == "both" and rubric:
            ctrl = {
                **ctrl,
                "query_every": QUERY_EVERY,
                **({"queries": int(queries)} if queries else {}),
            }
            summary = run_rubric_suite(
                rubric, ctrl, results_dir / "rubrics.jsonl", workers, progress
            )
            rows[("multi-step", label)] = select(
                read_results(results_dir / "rubrics.jsonl"), rubric, summary["controller"]
            )
            for task, s in summary["tasks"].items():
                table.append(
                    {
                        "suite": "multi-step",
                        "split": task,
                        "controller": label,
                        "metric": "progress %",
                        "value": s["progress"],
                        "episodes": s["episodes"],
                    }
                )
    deltas = []
    for a, b in PAIRS:
        for suite_name, metric in (("oracle splits", "success"), ("multi-step", "progress")):
            if (suite_name, a) not in rows:
                continue
            for split in sorted({r.get("split") or r.get("task") for r in rows[(suite_name, a)]}):
                pick = lambda rs, s=split: [r for r in rs if (r.get("split") or r.get("task")) == s]
                d = _paired(pick(rows[(suite_name, a)]), pick(rows[(suite_name, b)]), metric)
                scale = 100.0 if metric == "progress" else 1.0
                deltas.append(
                    {
                        "suite": suite_name,
                        "split": split,
                        "learned": a,
                        "rules": b,
                        "difference": (d[0] * scale, d[1] * scale),
                        "matches_or_beats": bool(d[0] + d[1] >= 0),
                    }
                )
    return {"table": table, "differences": deltas}


def affordance_experiment(
    policy_ckpt: str | os.PathLike,
    out: str | os.PathLike = "runs/affordance",
    states: int = 96,
    online: int = 48,
    batch: int = 12,
    steps: int = 20,
    warm_steps: int = 10,
    warm_fraction: float = 0.3,
    episodes_per_task: int = 6,
    splits=SPLIT_NAMES,
    rubric_episodes: int = 2,
    rubric_tasks=None,
    queries: int | None = None,
    workers: int = 2,
    backend: str = "process",
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Every stage (see the module docstring), resumable, into ``out``; the result is also
    ``out/affordance.json``.

    states / online: offline states (each tried with every arm) and online trials (one arm each, in
    batches of ``batch``); steps: control steps a trial may take; episodes_per_task: closed-loop
    episodes per (split, family); rubric_episodes: per rubric task (0 skips the multi-step suite),
    ``queries`` high-level steps each (None: the paper's); seed: another seed draws other states
    (the closed-loop suites keep theirs). The defaults take about 15 minutes on two cores.
    """
    from steerlab.io import write_json

    out, clock, t0 = Path(out), {}, time.perf_counter()
    settings = trial_settings(policy_ckpt, ARMS, steps, warm_steps)
    vocabulary = cached_policy(str(policy_ckpt)).command_tokenizer.words
    specs = make_states(states, STATE_SEED + 100_000 * seed, splits, warm_fraction)
    data = trials(
        collect_affordances(specs, settings, out / "affordances.jsonl", workers, backend, progress)
    )
    clock["collect"] = round(time.perf_counter() - t0, 1)
    offline = StyleChooser(vocabulary=vocabulary).fit(data)
    offline.save(out / "chooser_offline.json")
    online_specs = (
        make_states(online, ONLINE_SEED + 100_000 * seed, splits, warm_fraction) if online else []
    )
    chooser, batches = improve_online(
        offline, online_specs, settings, out / "online", batch, workers, backend, progress
    )
    chooser_path = chooser.save(out / "chooser.json")
    clock["online"] = round(time.perf_counter() - t0 - sum(clock.values()), 1)
    train, held = split_rows(data)
    curve = learning_curve(train, held, batches, vocabulary=vocabulary)
    comparison = compare(
        policy_ckpt,
        chooser_path,
        out,
        splits,
        episodes_per_task,
        rubric_tasks,
        rubric_episodes,
        queries,
        workers,
        backend,
        progress,
    )
    clock["compare"] = round(time.perf_counter() - t0 - sum(clock.values()), 1)
    doc = {
        "experiment": "affordance",
        "code_version": code_version(),
        "checkpoints": {"policy": {"path": str(policy_ckpt), "sha256_12": settings["checkpoint"]}},
        "settings": {
            "states": states,
            "online": online,
            "batch": batch,
            "steps": steps,
            "warm_steps": warm_steps,
            "warm_fraction": warm_fraction,
            "episodes_per_task": episodes_per_task,
            "splits": list(splits),
            "rubric_episodes": rubric_episodes,
            "queries": queries,
            "workers": workers,
            "seed": seed,
            "arms": list(ARMS),
        },
        "data": {
            "states": len(specs),
            "trials": len(data),
            "online_trials": sum(map(len, batches)),
            "success_by_style": {
                a: mean_sem([r["success"] for r in data if r["style"] == a]) for a in ARMS
            },
        },
        "chooser": {
            "offline": str(out / "chooser_offline.json"),
            "final": str(chooser_path),
            "trials": chooser.trials,
        },
        "heatmap": heatmap_data(chooser),
        "pattern": paper_pattern(chooser),
        "curve": curve,
        **comparison,
        "seconds": {**clock, "total": round(time.perf_counter() - t0, 1)},
        "cpu_count": os.cpu_count(),
    }
    write_json(out / "affordance.json", doc)
    return doc


def bar_data(result: dict, suite: str = "oracle splits") -> dict:
    """``{controller: {split: (mean, sem)}}`` of one suite of a result, for
    `steerlab.viz.bar_chart_with_errors`."""
    out: dict = {}
    for row in result["table"]:
        if row["suite"] == suite:
            out.setdefault(row["controller"], {})[row["split"]] = tuple(row["value"])
    return out


def format_report(result: dict) -> str:
    """The comparison table, the paired differences and the learned pattern, as fixed-width text."""
    lines = [f"{'suite':<14}{'split':<17}" + "".join(f"{c:>20}" for c in CONTROLLERS)]
    cells: dict = {}
    for row in result["table"]:
        cells[(row["suite"], row["split"], row["controller"])] = row["value"]
    for suite, split in dict.fromkeys((r["suite"], r["split"]) for r in result["table"]):
        vals = [cells.get((suite, split, c)) for c in CONTROLLERS]
        lines.append(
            f"{suite:<14}{split:<17}"
            + "".join(f"{'-' if v is None else f'{v[0]:.2f}±{v[1]:.2f}':>20}" for v in vals)
        )
    lines.append("")
    for d in result["differences"]:
        m, s = d["difference"]
        lines.append(
            f"{d['learned']} - {d['rules']} on {d['suite']}/{d['split']}: {m:+.2f}±{s:.2f}"
            + ("" if d["matches_or_beats"] else "  (worse)")
        )
    lines.append("")
    for p in result["pattern"]:
        lines.append(
            f"{p['finding']:<32} paper {p['paper']:<12} learned {p['learned']:<12}"
            f"{'agrees' if p['agrees'] else 'differs'} ({p['trials']} trials)"
        )
    return "\n".join(lines)
