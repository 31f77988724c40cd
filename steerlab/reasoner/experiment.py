"""The Table-I experiment: the steerable policy steered by the reasoner, against its ablation and
task-only baselines.

Four controllers on an ECoT-Lite-like suite, the families of each split chosen after
paper Table I (`TABLE_FAMILIES`: pick-and-place everywhere, plus reaching for a held-out
object; a split runs when the sim offers it):

* ``reasoner``: steerable policy + embodied reasoner, re-queried every N = 5 steps;
* ``no_reasoning``: steerable policy + the non-reasoning ablation, every 5 steps;
* ``standard``: the task-only policy given the task instruction (the paper's OpenVLA);
* ``standard_vlm``, given its checkpoint: the task-only policy whose image trunk and text encoder
  started from the tiny VLM (``steerlab train --init``, the VLA recipe: OpenVLA is a pretrained
  VLM fine-tuned to actions), given the task instruction;
* ``steerable_task``: the steerable policy given the task instruction alone;

and, given the pair fine-tuned from the tiny VLM (``steerlab train-reasoner --init``, as the
paper's reasoner is a pretrained VLM fine-tuned), ``reasoner_vlm`` and ``no_reasoning_vlm``
the same way (the pair above then trained from scratch: the ablation of pretraining).

Each controller's episodes go to ``results_dir/<name>.jsonl`` (resumable, see
`steerlab.control.run_suite`); the summary, the per-split table and the paper's
aggregate numbers beside ours go to one JSON file. Results are keyed by code version too, so
after a commit a rerun starts afresh; ``only`` runs some controllers and keeps the others' rows
from the JSON file already there (`kept_controllers`: same suite, seeds and checkpoints), each
row with the code version it was run at. Run it as ``steerlab eval --suite reasoner``.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

from steerlab.conventions import SEEDS
from steerlab.io import write_json

#: split -> task families, after paper Table I (its in-distribution challenge: look-alike objects)
TABLE_FAMILIES = {
    "in_distribution": ("put",),
    "challenge": ("put",),
    "motion": ("put",),
    "spatial": ("put",),
    "semantic": ("put", "reach"),
}
#: paper Table I aggregate success, % ± s.e. (OpenVLA-based; the task-only steerable run is ours
#: alone)
PAPER_AGGREGATE = {
    "reasoner_vlm": (84.6, 3.4),
    "no_reasoning_vlm": (66.7, 4.5),
    "reasoner": (84.6, 3.4),
    "no_reasoning": (66.7, 4.5),
    "standard": (50.5, 4.7),
    "standard_vlm": (50.5, 4.7),
    "steerable_task": None,
}
CONTROLLER_LABELS = {
    "reasoner_vlm": "steerable + reasoner (from the VLM)",
    "no_reasoning_vlm": "steerable + non-reasoning (from the VLM)",
    "reasoner": "steerable + reasoner",
    "no_reasoning": "steerable + non-reasoning",
    "standard": "standard (task-only policy)",
    "standard_vlm": "task-only policy from the VLM",
    "steerable_task": "steerable + task text",
}
QUERY_EVERY = 5


def available_splits() -> tuple[list[str], list[str]]:
    """``(splits we can run, Table-I splits missing)``: a split runs when the sim has it for its
    families."""
    from steerlab.sim import SPLIT_FAMILIES

    have = [s for s, fams in TABLE_FAMILIES.items() if set(fams) <= set(SPLIT_FAMILIES.get(s, ()))]
    return have, [s for s in TABLE_FAMILIES if s not in have]


def make_table_suite(splits: list[str], episodes_per_task: int, seed: int = 10_000) -> list:
    """`steerlab.control.EpisodeSpec` list: ``episodes_per_task`` seeds per (split, family) of
    `TABLE_FAMILIES`."""
    from steerlab.control.suites import EpisodeSpec

    return [
        EpisodeSpec(family, split, seed + i)
        for split in splits
        for family in TABLE_FAMILIES[split]
        for i in range(episodes_per_task)
    ]


def controllers(
    steerable_ckpt,
    baseline_ckpt,
    reasoner_ckpt,
    noreason_ckpt,
    pretrained=None,
    baseline_vlm=None,
    ground_points=None,
) -> dict[str, dict]:
    """The four JSON-able controllers of the experiment, by name, the two of the
    ``pretrained`` pair ``(reasoner, non-reasoning)`` checkpoints when given, and
    ``standard_vlm``, the task-only policy ``baseline_vlm``, when given. ``ground_points``: the
    steered policy's (None: `steerlab.policy.GROUND_POINTS`).

    A reasoner controller carries its checkpoint's digest (``reasoner_checkpoint``), so
    results of a retrained reasoner at the same path are never mixed with older ones
    (`steerlab.control.run_suite` pins the policy's the same way).
    """
    from steerlab.io import file_digest

    s, b = str(steerable_ckpt), str(baseline_ckpt)

    def steered(path):
        digest = file_digest(path) if Path(path).is_file() else None
        return {
            "policy": s,
            "high_level": f"reasoner:{path}",
            "query_every": QUERY_EVERY,
            "reasoner_checkpoint": digest,
            **({} if ground_points is None else {"ground_points": bool(ground_points)}),
        }

    vlm = {} if pretrained is None else dict(zip(("reasoner_vlm", "no_reasoning_vlm"), pretrained))
    return {
        **{name: steered(path) for name, path in vlm.items()},
        "reasoner": steered(reasoner_ckpt),
        "no_reasoning": steered(noreason_ckpt),
        "standard": {"policy": b, "high_level": "task"},
        **(
            {}
            if baseline_vlm is None
            else {"standard_vlm": {"policy": str(baseline_vlm), "high_level": "task"}}
        ),
        "steerable_task": {"policy": s, "high_level": "task"},
    }


#: what a kept row's results file must share with this run (`kept_controllers`)
SAME_SUITE = ("splits", "episodes_per_task", "query_every", "seed")


def kept_controllers(path: str | os.PathLike, header: dict, wanted: dict[str, dict]) -> dict:
    """The summaries of the ``wanted`` controllers (name -> controller, as `controllers`) in the
    results file ``path``, to keep beside a run of the others.

    ValueError, naming what differs, unless the file's `SAME_SUITE` fields equal ``header``'s and
    each kept row's controller is the wanted one pinned to the same checkpoint digests and arm
    decoding (`steerlab.control.runner.pin_checkpoint`; the code version may differ: each row
    keeps its own).
    """
    from steerlab.control.runner import pin_checkpoint
    from steerlab.io import read_json

    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"--only keeps the other controllers' rows from {str(path)!r}, which does not exist: "
            "run every controller once first"
        )
    old = read_json(path, "results file")
    for key in SAME_SUITE:
        if old.get(key) != header[key]:
            raise ValueError(
                f"{str(path)!r} has {key} {old.get(key)!r}, this run {header[key]!r}: its rows "
                "cannot stand beside this run's; run every controller"
            )
    kept = {}
    for name, controller in wanted.items():
        summary = old.get("controllers", {}).get(name)
        if summary is None:
            raise ValueError(f"{str(path)!r} has no {name} row to keep: run it too")
        want = {k: v for k, v in pin_checkpoint(controller).items() if k != "code_version"}
        found = {k: v for k, v in summary["controller"].items() if k != "code_version"}
        if found != want:
            differ = sorted(k for k in want.keys() | found.keys() if want.get(k) != found.get(k))
            was = ", ".join(f"{found.get(k)!r} for {want.get(k)!r}" for k in differ)
            raise ValueError(
                f"{str(path)!r}: its {name} row was run with other {', '.join(differ)} "
                f"({was}): run it too"
            )
        kept[name] = summary
    return kept


def reasoner_experiment(
    steerable_ckpt,
    baseline_ckpt,
    reasoner_ckpt,
    noreason_ckpt,
    episodes_per_task: int = 24,
    workers: int = 2,
    results_dir: str | os.PathLike = "runs/reasoner",
    out: str | os.PathLike | None = None,
    seed: int = SEEDS["report"].start,
    splits: list[str] | None = None,
    progress: bool = True,
    pretrained: tuple[str | os.PathLike, str | os.PathLike] | None = None,
    baseline_vlm: str | os.PathLike | None = None,
    only: list[str] | None = None,
    ground_points: bool | None = None,
) -> dict:
    """Run (or resume) all four controllers (six with the ``pretrained`` pair of reasoner and
    non-reasoning checkpoints, one more with the task-only policy from the VLM,
    ``baseline_vlm``) on the suite; returns and writes the result dict. ``only``: run just
    these controllers and keep the others' summaries from the file at ``out``
    (`kept_controllers`). ``ground_points``: whether the reasoners' point commands reach the
    policy's head as keypoints (`controllers`).

    The result holds ``splits`` run, ``missing_splits``, ``episodes_per_task``, ``seed``, per
    controller the `steerlab.control.run_suite` summary (``styles``: command styles that
    reached the policy) plus ``refused`` (commands the loop's gate refused) and
    ``high_level_stats`` (reasoner fallbacks, when the rows carry them),
    ``table`` (rows for `format_table`), ``paper`` (Table I aggregates) and
    ``checkpoints`` (path and SHA-256 prefix of each checkpoint used).
    ``out`` defaults to ``results_dir/reasoner.json``; ``splits`` picks a subset of
    `available_splits` (for quick runs). The reasoner high levels are built in the
    worker processes by name (``"reasoner:<ckpt>"``; `steerlab.control.make_high_level`
    imports ``steerlab.reasoner`` there). Also ``steerlab eval --suite reasoner``.
    """
    from steerlab.control.runner import read_results, run_suite, select
    from steerlab.policy import load_checkpoint
    from steerlab.reasoner.checkpoint import load_reasoner_checkpoint

    checkpoints = {
        "steerable": steerable_ckpt,
        "baseline": baseline_ckpt,
        "reasoner": reasoner_ckpt,
        "noreason": noreason_ckpt,
    }
    if pretrained is not None:
        checkpoints.update(zip(("reasoner_vlm", "noreason_vlm"), pretrained))
    if baseline_vlm is not None:
        checkpoints["baseline_vlm"] = baseline_vlm
    for name, path in checkpoints.items():
        if not Path(path).is_file():
            raise FileNotFoundError(
                f"reasoner_experiment: {name} checkpoint {str(path)!r} does not exist"
            )
    if episodes_per_task < 1:
        raise ValueError(
            f"reasoner_experiment: episodes_per_task must be >= 1, got {episodes_per_task}"
        )
    have, missing = available_splits()
    unknown = sorted(set(splits or []) - set(have))
    if unknown:
        raise ValueError(
            f"reasoner_experiment: splits {unknown} are not available; available: {have}"
        )
    for name, path in checkpoints.items():  # a corrupt or foreign file fails before any results
        policy = name in ("steerable", "baseline", "baseline_vlm")
        (load_checkpoint if policy else load_reasoner_checkpoint)(path)
    table = controllers(
        steerable_ckpt,
        baseline_ckpt,
        reasoner_ckpt,
        noreason_ckpt,
        pretrained,
        baseline_vlm,
        ground_points,
    )
    unknown = sorted(set(only or []) - set(table))
    if unknown:
        raise ValueError(
            f"reasoner_experiment: no controllers {unknown} to run; this run has {list(table)}"
        )
    splits = [s for s in have if s in splits] if splits else have
    specs = make_table_suite(splits, episodes_per_task, seed)
    results_dir = Path(results_dir)
    from steerlab.io import file_digest

    result = {
        "splits": splits,
        "missing_splits": missing,
        "episodes_per_task": episodes_per_task,
        "query_every": QUERY_EVERY,
        "seed": seed,
        "controllers": {},
        "paper": PAPER_AGGREGATE,
        "checkpoints": {
            k: {"path": str(v), "digest": file_digest(v)} for k, v in checkpoints.items()
        },
    }
    out = Path(out or results_dir / "reasoner.json")
    kept = {}
    if only:
        kept = kept_controllers(out, result, {n: c for n, c in table.items() if n not in only})
    for name, controller in table.items():
        if name in kept:
            result["controllers"][name] = kept[name]
            continue
        path = results_dir / f"{name}.jsonl"
        summary = run_suite(specs, controller, path, workers=workers, progress=progress)
        rows = select(read_results(path), specs, summary["controller"])
        summary["refused"] = sum(r["refused"] for r in rows)
        stats = Counter()
        for r in rows:
            stats.update(r.get("high_level_stats") or {})
        summary["high_level_stats"] = dict(stats)
        summary["results"] = str(path)
        result["controllers"][name] = summary
    result["table"] = table_rows(result)
    write_json(out, result)
    return result


def table_rows(result: dict) -> list[dict]:
    """One row per split plus ``aggregate``: success % and s.e. % per controller, paper aggregates
    beside."""
    rows = []
    for split in [*result["splits"], "aggregate"]:
        row = {"split": split}
        for name in [n for n in CONTROLLER_LABELS if n in result["controllers"]]:
            summary = result["controllers"][name]
            mean, sem = (
                summary["success"] if split == "aggregate" else summary["splits"][split]["success"]
            )
            row[name] = [round(100 * mean, 1), round(100 * sem, 1)]
            if split == "aggregate":
                row[f"paper_{name}"] = (
                    list(PAPER_AGGREGATE[name]) if PAPER_AGGREGATE.get(name) else None
                )
        rows.append(row)
    return rows


def format_table(result: dict) -> str:
    """A Markdown table like paper Table I: success % ± s.e. per split, the paper's aggregates in
    brackets."""
    names = [n for n in CONTROLLER_LABELS if n in result["controllers"]]
    lines = [
        "| split | " + " | ".join(CONTROLLER_LABELS[n] for n in names) + " |",
        "|---" * (len(names) + 1) + "|",
    ]
    for row in result["table"]:
        cells = []
        for n in names:
            cell = f"{row[n][0]:.1f} ± {row[n][1]:.1f}"
            paper = row.get(f"paper_{n}")
            cells.append(cell + (f" (paper {paper[0]:.1f} ± {paper[1]:.1f})" if paper else ""))
        lines.append(f"| {row['split']} | " + " | ".join(cells) + " |")
    if result["missing_splits"]:
        lines.append(
            "\nnot run (the sim lacks the split or its families): "
            f"{', '.join(result['missing_splits'])}"
        )
    return "\n".join(lines)
