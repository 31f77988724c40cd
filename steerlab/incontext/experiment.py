"""The in-context experiment (paper Table II): four planners steer the policy on the rubric suite.

``full`` (the paper's prompt, every style), ``saycan`` (subtasks only), ``no_reasoning``
(no rationale) and ``task`` (the task-only policy with the instruction), each over
`steerlab.incontext.make_rubric_suite`; a real VLM (``vlm``) can stand in for the offline
planner. The offline planners see through the tiny VLM by default (``perception="vlm"``) or
through the simulator's segmentation and true labels (``"privileged"``,
`steerlab.incontext.perception`); the results file records which, with the VLM's digest. A
VLM's summary says how often it failed and the run fell back (`format_vlm`); an episode the VLM
gave no usable command stops the run unless fallbacks are allowed. Taught in notebook
06_in_context_steering.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from steerlab.conventions import SEEDS
from steerlab.incontext.perception import PERCEPTIONS, default_vlm, load_answerer
from steerlab.incontext.rubrics import QUERY_EVERY, SUITE_TASKS, make_rubric_suite, run_rubric_suite
from steerlab.io import code_version, file_digest, write_json

#: the four controllers of Table II: name -> (checkpoint role, high level)
CONTROLLERS = {
    "full": ("steerable", "incontext:offline"),
    "no_reasoning": ("steerable", "incontext:no-reasoning"),
    "saycan": ("steerable", "incontext:saycan"),
    "task_only": ("baseline", "task"),
}


#: every controller `incontext_experiment` runs: Table II's and a real VLM's (see `VLMClient`)
ALL_CONTROLLERS = {**CONTROLLERS, "vlm": ("steerable", "incontext:vlm")}


#: planner names of ``steerlab eval --suite incontext --planner`` -> controller names
PLANNERS = {"offline": "full", "no-reasoning": "no_reasoning", "saycan": "saycan", "vlm": "vlm"}


#: the paper's Table II, task progress (%) per (task, prompt) and aggregate (mean, s.e.)
PAPER_TABLE2 = {
    "long_horizon_1/0": {"task_only": 35.0, "saycan": 70.0, "no_reasoning": 80.0, "full": 100.0},
    "long_horizon_1/1": {"task_only": 30.0, "saycan": 65.0, "no_reasoning": 90.0, "full": 80.0},
    "long_horizon_2/0": {"task_only": 50.0, "saycan": 36.7, "no_reasoning": 53.3, "full": 66.7},
    "long_horizon_2/1": {"task_only": 43.3, "saycan": 63.3, "no_reasoning": 80.0, "full": 76.7},
    "motion/0": {"task_only": 45.0, "saycan": 85.0, "no_reasoning": 55.0, "full": 95.0},
    "motion/1": {"task_only": 40.0, "saycan": 60.0, "no_reasoning": 90.0, "full": 65.0},
    "spatial/0": {"task_only": 60.0, "saycan": 80.0, "no_reasoning": 90.0, "full": 100.0},
    "spatial/1": {"task_only": 80.0, "saycan": 90.0, "no_reasoning": 100.0, "full": 100.0},
    "semantic/0": {"task_only": 40.0, "saycan": 60.0, "no_reasoning": 70.0, "full": 80.0},
    "semantic/1": {"task_only": 60.0, "saycan": 30.0, "no_reasoning": 70.0, "full": 80.0},
    "aggregate": {
        "task_only": (48.0, 5.1),
        "saycan": (64.0, 5.5),
        "no_reasoning": (78.0, 4.0),
        "full": (84.0, 3.7),
    },
}


def table2(summaries: dict[str, dict]) -> list[dict]:
    """Rows like the paper's Table II: per (task, prompt) and aggregate, ours (mean, s.e.) beside
    the paper's."""
    rows = []
    for key in PAPER_TABLE2:
        row = {"row": key}
        for name in CONTROLLERS:
            s = summaries.get(name)
            ours = None
            if s is not None:
                ours = (
                    s["progress"]
                    if key == "aggregate"
                    else s["prompts"].get(key, {}).get("progress")
                )
                if key != "aggregate" and key in s["prompts"]:
                    row["instruction"] = s["prompts"][key]["instruction"]
            row[name] = ours
            row[f"paper_{name}"] = PAPER_TABLE2[key][name]
        rows.append(row)
    return rows


def format_table2(rows: list[dict]) -> str:
    """`table2` rows as a fixed-width text table: ours / paper per controller."""

    def cell(v):
        if v is None:
            return "-"
        if isinstance(v, (tuple, list)):
            return f"{v[0]:.0f}±{v[1]:.0f}" if not np.isnan(v[0]) else "-"
        return f"{v:.0f}"

    head = f"{'row':<18}" + "".join(f"{n + ' ours/paper':>26}" for n in CONTROLLERS)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['row']:<18}"
            + "".join(f"{cell(r[n]) + ' / ' + cell(r['paper_' + n]):>26}" for n in CONTROLLERS)
        )
    return "\n".join(lines)


def is_vlm(high_level: str) -> bool:
    """Whether a high-level name is a VLM planner's (``incontext:vlm...``)."""
    return high_level.startswith("incontext:vlm")


def format_vlm(summaries: dict[str, dict]) -> str:
    """One line per VLM-driven summary: its fallback rate and what went wrong, then its warning."""
    lines = []
    for name, s in summaries.items():
        v = s.get("vlm")
        if v is None:
            continue
        lines.append(
            f"{name}: fallback rate {v['fallback_rate']:.1f} % ({v['fallbacks']} of "
            f"{v['queries']} queries fell back); {v['requests']} requests, {v['http_errors']} "
            f"HTTP errors, {v['timeouts']} timeouts, {v['connection_errors']} connection "
            f"errors, {v['unusable_answers']} unusable answers"
        )
        if "warning" in v:
            lines.append(f"WARNING {name}: {v['warning']}")
    return "\n".join(lines)


def incontext_experiment(
    steerable_ckpt,
    baseline_ckpt,
    episodes: int = 10,
    workers: int = 2,
    results_dir="runs/incontext",
    controllers=tuple(CONTROLLERS),
    tasks=SUITE_TASKS,
    queries: int | None = None,
    progress: bool = True,
    out: str | os.PathLike | None = None,
    allow_fallback: bool = False,
    seed: int = SEEDS["rubric_report"].start,
    perception: str = "vlm",
    vlm: str | os.PathLike | None = None,
) -> dict:
    """Run the multi-step suite for the Table II controllers; writes ``results_dir/incontext.jsonl``
    and ``out`` (default ``results_dir/incontext.json``).

    ``controllers``: names of `ALL_CONTROLLERS`; ``episodes`` per task (split between its
    two prompts); ``tasks`` and ``queries`` (high-level steps per episode instead of the
    paper's 20/25) shrink quick runs. A VLM controller's episode that got no usable command
    from the VLM raises `VLMRunError` (the episodes before it are kept) unless
    ``allow_fallback``, which keys its rows apart and puts the summary's warning in
    ``warnings``. ``seed``: the suite's first seed (default the rubric report range's,
    `steerlab.conventions.SEEDS`). ``perception``: the offline planners' (`PERCEPTIONS`);
    ``vlm``: the VLM checkpoint of ``"vlm"`` perception (default the shipped one). Returns
    ``{"summaries", "table", "warnings", "seconds", "episodes_per_task", "seed", "perception",
    "code_version", "checkpoints"}`` (``checkpoints["vlm"]`` under VLM perception); an
    interrupted run resumes from the JSONL file.
    """
    if perception not in PERCEPTIONS:
        raise ValueError(
            f"incontext_experiment: unknown perception {perception!r}; known: "
            f"{', '.join(PERCEPTIONS)}"
        )
    if vlm is not None and perception != "vlm":
        raise ValueError("incontext_experiment: a VLM checkpoint is for perception 'vlm'")
    ckpt = {"steerable": str(steerable_ckpt), "baseline": str(baseline_ckpt)}
    spec = perception
    if perception == "vlm":
        ckpt["vlm"] = str(vlm or default_vlm())
        load_answerer(ckpt["vlm"])  # a missing, corrupt or foreign file fails here, once
        spec = "vlm" if vlm is None else f"vlm={ckpt['vlm']}"
    results_dir = Path(results_dir)
    specs = make_rubric_suite(episodes, seed=seed, tasks=tasks)
    for name in controllers:
        if name not in ALL_CONTROLLERS:
            raise ValueError(
                f"incontext_experiment: unknown controller {name!r}; "
                f"known: {', '.join(ALL_CONTROLLERS)}"
            )
    if allow_fallback and not any(is_vlm(ALL_CONTROLLERS[n][1]) for n in controllers):
        raise ValueError(
            f"incontext_experiment: allow_fallback is for a VLM controller (vlm); "
            f"none of {', '.join(controllers)} is one"
        )
    t0 = time.perf_counter()
    summaries = {}
    for name in controllers:
        role, high = ALL_CONTROLLERS[name]
        controller = {"policy": ckpt[role], "high_level": high, "query_every": QUERY_EVERY}
        if high.startswith("incontext:") and not is_vlm(high):  # an offline planner
            controller["high_level"] = f"{high}:{spec}"
            if perception == "vlm":
                controller["vlm"] = file_digest(ckpt["vlm"])
        if queries is not None:
            controller["queries"] = int(queries)
        if allow_fallback and is_vlm(high):
            controller["allow_fallback"] = True
        summaries[name] = run_rubric_suite(
            specs, controller, results_dir / "incontext.jsonl", workers, progress
        )
    doc = {
        "summaries": summaries,
        "table": table2(summaries),
        "warnings": [
            f"{name}: {s['vlm']['warning']}"
            for name, s in summaries.items()
            if "warning" in s.get("vlm", {})
        ]
        + [
            f"{name}: {s['perception']['vlm_unparsed']} of {s['perception']['vlm_questions']} "
            "answers of the tiny VLM did not parse (taken as not found)"
            for name, s in summaries.items()
            if s.get("perception", {}).get("vlm_unparsed")
        ],
        "seconds": round(time.perf_counter() - t0, 1),
        "episodes_per_task": int(episodes),
        "seed": int(seed),
        "perception": perception,
        "code_version": code_version(),
        "checkpoints": {
            role: {"path": p, "sha256": file_digest(p)}
            for role, p in ckpt.items()
            if Path(p).exists()
        },
    }
    write_json(out or results_dir / "incontext.json", doc)
    return doc
