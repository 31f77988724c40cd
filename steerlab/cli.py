"""The ``steerlab`` command: the tour, data collection, labelling, training, evaluation and
benchmarks.

Every subcommand takes ``--json`` and then prints a one-line JSON summary as its last line.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
import time
from pathlib import Path

from steerlab import runtime  # first: sets MUJOCO_GL before mujoco loads
from steerlab.data import DEFAULT_DETOUR, DEFAULT_HOLD, DEFAULT_PERTURB
from steerlab.io import data_samples


def positive_int(text: str) -> int:
    """An argparse type: an int >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def thread_count(text: str) -> int:
    """An argparse type: torch CPU threads, 1..os.cpu_count() (`steerlab.runtime.check_threads`)."""
    try:
        return runtime.check_threads(int(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _emit(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, sort_keys=True))
    else:
        for key, value in summary.items():
            print(f"{key:>28}: {value}")


def cmd_collect(args) -> dict:
    from steerlab.data import collect

    return collect(
        args.out,
        episodes=args.episodes,
        workers=args.workers,
        families=args.families,
        seed=args.seed,
        perturb=args.perturb,
        detour=args.detour,
        hold=args.hold,
        held_detour=args.held_detour,
        visit=args.visit,
        detour_stop=args.detour_stop,
        resume=args.resume,
        overwrite=args.overwrite,
    )


def cmd_label(args) -> dict:
    from steerlab.commands import format_stats, label_dataset

    stats = label_dataset(args.data, seed=args.seed)
    if args.json:
        return stats.to_dict()
    print(format_stats(stats))
    return {}


def cmd_export_lerobot(args) -> dict:
    from steerlab.commands import export_lerobot

    out = export_lerobot(args.data, args.out, seed=args.seed, language=not args.no_language)
    info = json.loads((out / "meta" / "info.json").read_text())
    return {
        "out": str(out),
        "episodes": info["total_episodes"],
        "frames": info["total_frames"],
        "tasks": info["total_tasks"],
    }


def cmd_train(args) -> dict:
    """`steerlab.policy.train` on the `TrainConfig` of ``--preset``, then ``--config``, then the
    flags given (under ``torchrun -m steerlab.cli train`` too: each process runs it)."""
    import torch

    from steerlab.policy.trainer import config_from
    from steerlab.policy.training import TrainConfig, preset_fields, train

    t0 = time.perf_counter()
    cfg = config_from(TrainConfig, vars(args), preset_fields(args.preset))
    start = None
    if cfg.init is not None:  # the VLA recipe: the VLM's trunk and text encoder, then actions
        from steerlab.vlm.vla import VLAStart

        start = VLAStart(cfg.init)
        cfg = start.config(cfg)
    path = train(cfg, start)
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    val = ckpt["history"].get("val_metrics") or [[None, {}]]
    return {
        "checkpoint": str(path),
        "baseline": ckpt["train_config"]["baseline"],
        "init": ckpt["train_config"].get("init"),
        "steps": ckpt["train_config"]["steps"],
        "val": {k: round(v, 3) for k, v in val[-1][1].items()},
        "minutes": round((time.perf_counter() - t0) / 60, 2),
    }


def start_seed(seed: int | None = None, seeds: str | None = None, rubric: bool = False) -> int:
    """An evaluation's first episode seed: ``--seed`` as given, else the start of the ``--seeds``
    range of `steerlab.conventions.SEEDS` (``dev`` or ``report``, the default; the rubric suite
    has ranges of its own)."""
    from steerlab.conventions import SEED_PURPOSES, SEEDS

    if seed is not None:
        return int(seed)
    purpose = seeds or "report"
    if purpose not in SEED_PURPOSES:
        raise ValueError(f"--seeds {purpose!r}: choose one of {', '.join(SEED_PURPOSES)}")
    return SEEDS[f"rubric_{purpose}" if rubric else purpose].start


def add_seed_flags(parser: argparse.ArgumentParser) -> None:
    """``--seed N`` or ``--seeds dev|report`` (see `start_seed`), one or the other."""
    from steerlab.conventions import SEED_PURPOSES

    group = parser.add_mutually_exclusive_group()
    group.add_argument("--seed", type=int, help="first episode seed (default: --seeds' start)")
    group.add_argument(
        "--seeds",
        choices=SEED_PURPOSES,
        help="dev: the development range, for every diagnosis and every choice between variants; "
        "report (default): the range reported figures come from (steerlab.conventions.SEEDS)",
    )


def cmd_eval_policy(args) -> dict:
    """Task success of a policy given the task command, and its steerability: from the start pose
    (motion agreement, point reaching) and, per style, from phases across the task."""
    from steerlab.control.runner import run_suite
    from steerlab.control.steerability import (
        format_style_table,
        motion_agreement,
        point_reaching,
        style_steerability,
    )
    from steerlab.control.suites import make_suite
    from steerlab.policy import ARM_DECODING, GROUND_POINTS, TEMPERATURE, load_policy

    seed = start_seed(getattr(args, "seed", None), getattr(args, "seeds", None))
    specs = make_suite(
        ["in_distribution"], episodes_per_task=args.episodes, seed=seed, families=args.families
    )
    temperature = TEMPERATURE if args.temperature is None else args.temperature
    arm = args.arm or ARM_DECODING
    ground = GROUND_POINTS if ground_points(args) is None else False
    out = {"checkpoint": args.policy, "temperature": temperature, "arm": arm, "seed": seed}
    out["ground_points"] = ground
    controller = {
        "policy": args.policy,
        "high_level": "task",
        "temperature": temperature,
        "arm": arm,
        "ground_points": ground,
    }
    suite = run_suite(specs, controller, Path(args.results), workers=args.workers)
    out["task_success"] = suite["success"]
    if args.steerability:
        policy = load_policy(args.policy, temperature=temperature, arm=arm, ground_points=ground)
        seeds = range(seed, seed + args.steer_seeds)
        motion = motion_agreement(policy, seeds)
        point = point_reaching(policy, seeds)
        out["motion_agreement"] = [motion["agreement"], motion["agreement_se"]]
        out["point_reaching"] = [point["reached"], point["reached_se"]]
        if getattr(args, "per_style", False):  # the tour's quick check leaves it out
            report = style_steerability(policy, seeds)
            if getattr(args, "json", False):
                out["steerability_by_style"] = {k: v for k, v in report.items() if k != "rows"}
            else:
                print(format_style_table(report))
    return out


def cmd_report(args) -> dict:
    """Regenerate docs/results.md from the results files."""
    from steerlab.report import write_results_doc

    return {"out": str(write_results_doc(args.results, args.out))}


def cmd_bench(args) -> dict:
    if args.what == "env":
        from steerlab.bench import bench_env

        return bench_env(seconds=args.seconds)
    from steerlab import bench

    if args.what == "infer":
        return bench.bench_infer(checkpoint=args.checkpoint)
    return bench.bench_train(data=args.data)


def cmd_learn_affordances(args) -> dict:
    """`steerlab.affordance.cli_main` with the arguments after the subcommand (see ``--help``
    there)."""
    from steerlab.affordance import cli_main

    return cli_main(args.rest + (["--json"] if args.json else []))


def cmd_train_reasoner(args) -> dict:
    """The embodied reasoner (or its non-reasoning ablation): `steerlab.reasoner.train_reasoner`
    on the `ReasonerConfig` of the flags given."""
    import torch

    from steerlab.policy.trainer import config_from
    from steerlab.reasoner.training import ReasonerConfig, train_reasoner

    t0 = time.perf_counter()
    path = train_reasoner(config_from(ReasonerConfig, vars(args)))
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    val = ckpt["history"].get("val") or [[None, None]]
    return {
        "checkpoint": str(path),
        "with_rationale": ckpt["with_rationale"],
        "steps": ckpt["train_config"]["steps"],
        "val_loss": val[-1][1],
        "minutes": round((time.perf_counter() - t0) / 60, 2),
    }


def cmd_pretrain_vlm(args) -> dict:
    """The tiny VLM: `steerlab.vlm.pretrain_vlm` on the `VLMConfig` of the flags given."""
    import torch

    from steerlab.policy.trainer import config_from
    from steerlab.vlm.training import VLMConfig, pretrain_vlm

    t0 = time.perf_counter()
    path = pretrain_vlm(config_from(VLMConfig, vars(args)))
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    val = ckpt["history"].get("val") or [[None, None]]
    return {
        "checkpoint": str(path),
        "steps": ckpt["train_config"]["steps"],
        "scenes": ckpt["corpus"]["scenes"],
        "val_loss": val[-1][1],
        "corpus_minutes": round(ckpt["info"]["corpus_seconds"] / 60, 2),
        "minutes": round((time.perf_counter() - t0) / 60, 2),
    }


def cmd_eval_vlm(args) -> dict:
    """`steerlab.vlm.vlm_results` on the first ``--scenes`` evaluation scenes, written to
    ``--out``; the summary: the share of points within 10 px and each question kind's accuracy,
    per group."""
    from steerlab.io import write_json
    from steerlab.vlm import cached_corpus, load_vlm_checkpoint, vlm_results

    ckpt, _, _ = load_vlm_checkpoint(args.vlm)  # a bad checkpoint fails before any rendering
    size = int(ckpt["corpus"]["image_size"])
    corpus = cached_corpus(args.corpus, "eval", args.scenes, size, args.workers)
    result = vlm_results(args.vlm, corpus)
    write_json(args.out, result)
    summary = {"results": str(args.out), "scenes": result["scenes"]}
    for group, stats in result["pointing"]["by_name"].items():
        summary[f"point_within_10px_{group}"] = _pct(stats["within_10px"])
        summary[f"point_median_px_{group}"] = round(stats["median_px"], 1)
    for kind, by_group in result["answers"].items():
        for group, (mean, sem, _) in by_group.items():
            summary[f"{kind}_accuracy_{group}"] = _pct((mean, sem))
            guess = result["answer_baselines"][kind][group]
            summary[f"{kind}_always_{result['answer_baselines'][kind]['answer']}_{group}"] = _pct(
                guess[:2]
            )
    return summary


# ------------------------------------------------------------------ eval: the three experiments'
# suites

#: the shipped checkpoints (`data_samples/checkpoints/` of the checkout)
CHECKPOINTS = data_samples() / "checkpoints"
#: flag -> the suites it applies to (others refuse it)
SUITE_FLAGS = {
    "style": ("oracle",),
    "own_keypoints": ("oracle", "reasoner"),
    "split": ("oracle", "reasoner"),
    "planner": ("incontext",),
    "task": ("incontext",),
    "queries": ("incontext",),
    "allow_fallback": ("incontext",),
    "perception": ("incontext",),
    "vlm": ("incontext",),
    "baseline": ("reasoner", "incontext"),
    "reasoner": ("reasoner",),
    "noreason": ("reasoner",),
    "reasoner_vlm": ("reasoner",),
    "noreason_vlm": ("reasoner",),
    "baseline_vlm": ("reasoner",),
    "only": ("reasoner",),
    "chooser": ("oracle",),
}


def _pct(mean_sem, scale: float = 100.0) -> list[float]:
    return [round(scale * float(v), 1) for v in mean_sem]


def own_keypoints(parser: argparse.ArgumentParser, which: str = "") -> None:
    """``--own-keypoints``: True, else None (`ground_points` reads it)."""
    parser.add_argument(
        "--own-keypoints",
        action="store_const",
        const=True,
        help=f"{which}the policy's head reads its own keypoints even for a point command, "
        "instead of the command's pixel (steerlab.policy.Policy's ground_points)",
    )


def ground_points(args) -> bool | None:
    """False with ``--own-keypoints``, else None (`steerlab.policy.GROUND_POINTS` stands)."""
    return False if getattr(args, "own_keypoints", None) else None


def _given(**kwargs) -> dict:
    """The keyword arguments that are not None: the runner's own defaults stand for the rest."""
    return {k: v for k, v in kwargs.items() if v is not None}


def eval_oracle(
    policy,
    out: Path,
    workers: int,
    episodes=None,
    styles=None,
    splits=None,
    chooser=None,
    seed=None,
    ground_points=None,
) -> dict:
    """`steerlab.control.oracle_experiment`; ``scores``: success % ± s.e. per (method, split);
    ``failures``: per method and split, the failed episodes per phase where they went wrong."""
    from steerlab.control.experiment import bar_data, oracle_experiment

    methods = [oracle_style_names()[s] for s in styles] if styles else None
    if chooser is not None and not Path(chooser).is_file():
        raise FileNotFoundError(
            f"--chooser {chooser!r}: no such file (make one with `steerlab learn-affordances`)"
        )
    doc = oracle_experiment(
        policy,
        workers=workers,
        results_dir=out.parent,
        out=out,
        **_given(
            episodes_per_task=episodes,
            methods=methods,
            splits=splits,
            chooser=chooser,
            seed=seed,
            ground_points=ground_points,
        ),
    )
    return {
        "metric": "success %",
        "episodes": sum(m["episodes"] for m in doc["methods"].values()),
        "scores": {m: {s: _pct(v) for s, v in row.items()} for m, row in bar_data(doc).items()},
        "failures": doc["failures"],
        "doc": doc,
    }


def eval_reasoner(
    policy,
    baseline,
    reasoner,
    noreason,
    out: Path,
    workers: int,
    episodes=None,
    splits=None,
    seed=None,
    pretrained=None,
    baseline_vlm=None,
    only=None,
    ground_points=None,
) -> dict:
    """`steerlab.reasoner.experiment.reasoner_experiment`; ``scores``: success % ± s.e. per
    (controller, split); ``pretrained``: the (reasoner, non-reasoning) pair fine-tuned from the
    VLM, or None; ``baseline_vlm``: the task-only policy from the VLM, or None; ``only``: the
    controllers to run, the others' rows kept from ``out``."""
    from steerlab.reasoner.experiment import reasoner_experiment

    doc = reasoner_experiment(
        policy,
        baseline,
        reasoner,
        noreason,
        workers=workers,
        results_dir=out.parent,
        out=out,
        **_given(
            episodes_per_task=episodes,
            splits=splits,
            seed=seed,
            pretrained=pretrained,
            baseline_vlm=baseline_vlm,
            only=only,
            ground_points=ground_points,
        ),
    )
    scores = {
        name: {row["split"]: row[name] for row in doc["table"]} for name in doc["controllers"]
    }
    return {
        "metric": "success %",
        "episodes": sum(c["episodes"] for c in doc["controllers"].values()),
        "scores": scores,
        "doc": doc,
    }


def eval_incontext(
    policy,
    baseline,
    out: Path,
    workers: int,
    episodes=None,
    planner=None,
    tasks=None,
    queries=None,
    allow_fallback=False,
    seed=None,
    perception=None,
    vlm=None,
) -> dict:
    """`steerlab.incontext.incontext_experiment` (one planner, or Table II's four controllers);
    ``scores``: task progress % ± s.e. per (controller, task); ``perception``: the offline
    planners' (``vlm``, the default, or ``privileged``; ``vlm``: its checkpoint); for the VLM
    ``vlm`` (its fallback rate and counts) and ``warnings``. An episode the VLM gave no usable
    command is an error unless ``allow_fallback``."""
    from steerlab.incontext.experiment import PLANNERS, incontext_experiment

    if allow_fallback and planner != "vlm":
        raise ValueError("--allow-fallback is for --planner vlm")
    if planner == "vlm" and (perception is not None or vlm is not None):
        raise ValueError(
            "--perception and --vlm are for the offline planners: --planner vlm reads the image"
        )
    if vlm is not None and perception == "privileged":
        raise ValueError("--vlm is for --perception vlm")
    if planner == "vlm":
        from steerlab.incontext import VLMClient

        VLMClient()  # a missing endpoint or model fails here, not in every worker
    from steerlab.incontext import VLMRunError

    try:
        doc = incontext_experiment(
            policy,
            baseline,
            workers=workers,
            results_dir=out.parent,
            queries=queries,
            out=out,
            allow_fallback=bool(allow_fallback),
            **_given(
                episodes=episodes,
                tasks=tasks,
                controllers=planner and [PLANNERS[planner]],
                seed=seed,
                perception=perception,
                vlm=vlm,
            ),
        )
    except VLMRunError as exc:  # the endpoint gave nothing usable: a bad setting, exit code 2
        raise ValueError(str(exc)) from None
    vlm = {name: s["vlm"] for name, s in doc["summaries"].items() if "vlm" in s}
    scores = {
        name: {
            **{t: _pct(v["progress"], 1) for t, v in s["tasks"].items()},
            "aggregate": _pct(s["progress"], 1),
        }
        for name, s in doc["summaries"].items()
    }
    return {
        "metric": "progress %",
        "episodes": sum(s["episodes"] for s in doc["summaries"].values()),
        "perception": doc["perception"],
        "scores": scores,
        **({"vlm": vlm} if vlm else {}),
        **({"warnings": doc["warnings"]} if doc["warnings"] else {}),
        "doc": doc,
    }


def oracle_style_names() -> dict[str, str]:
    """``--style`` name -> `steerlab.control.ORACLE_METHODS` label: each label, or its oracle style
    (``any``...)."""
    from steerlab.control.experiment import ORACLE_METHODS

    return {
        **{m: m for m in ORACLE_METHODS},
        **{hl.partition(":")[2] or hl: m for m, hl in ORACLE_METHODS.items()},
    }


def format_scores(scores: dict, metric: str) -> str:
    """``{row: {column: [mean, se]}}`` as a fixed-width text table."""
    columns = list(dict.fromkeys(c for row in scores.values() for c in row))
    cell = lambda v: "-" if v is None else f"{v[0]:.0f} ± {v[1]:.0f}"  # noqa: E731
    width = max([len(metric), *map(len, scores)]) + 2
    lines = [f"{metric:<{width}}" + "".join(f"{c:>18}" for c in columns)]
    lines += [
        f"{name:<{width}}" + "".join(f"{cell(row.get(c)):>18}" for c in columns)
        for name, row in scores.items()
    ]
    return "\n".join(lines)


def cmd_eval(args) -> dict:
    """One experiment's suite: the oracle (paper Fig. "command-type results"), the reasoner (paper
    Table I) or in-context steering (paper Table II), each run by its library runner on the seeds
    of ``--seed`` or ``--seeds`` (default the report range); see ``steerlab eval --help``."""
    for flag, suites in SUITE_FLAGS.items():
        if getattr(args, flag) is not None and args.suite not in suites:
            raise ValueError(
                f"--{flag.replace('_', '-')} is for --suite {' or '.join(suites)}, "
                f"not --suite {args.suite}"
            )
    out = Path(args.out or f"runs/{args.suite}/{args.suite}.json")
    baseline = args.baseline or str(CHECKPOINTS / "baseline.pt")
    seed = start_seed(args.seed, args.seeds, rubric=args.suite == "incontext")
    t0 = time.perf_counter()
    if args.suite == "oracle":
        result = eval_oracle(
            args.policy,
            out,
            args.workers,
            args.episodes,
            args.style,
            args.split,
            args.chooser,
            seed=seed,
            ground_points=ground_points(args),
        )
    elif args.suite == "reasoner":
        pair = (args.reasoner_vlm, args.noreason_vlm)
        if (pair[0] is None) != (pair[1] is None):
            raise ValueError("--reasoner-vlm and --noreason-vlm go together: give both or neither")
        result = eval_reasoner(
            args.policy,
            baseline,
            args.reasoner or str(CHECKPOINTS / "reasoner.pt"),
            args.noreason or str(CHECKPOINTS / "reasoner_noreason.pt"),
            out,
            args.workers,
            args.episodes,
            args.split,
            seed=seed,
            pretrained=None if pair[0] is None else pair,
            baseline_vlm=args.baseline_vlm,
            only=args.only,
            ground_points=ground_points(args),
        )
    else:
        result = eval_incontext(
            args.policy,
            baseline,
            out,
            args.workers,
            args.episodes,
            args.planner,
            args.task,
            args.queries,
            args.allow_fallback,
            seed=seed,
            perception=args.perception,
            vlm=args.vlm,
        )
    doc = result.pop("doc")
    summary = {
        "suite": args.suite,
        "out": str(out),
        "seed": seed,
        **result,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    for warning in result.get("warnings", []):
        print(f"steerlab eval: WARNING: {warning}", file=sys.stderr)
    if not args.json:
        if args.suite == "reasoner":
            from steerlab.reasoner.experiment import format_table

            print(format_table(doc))
        elif args.suite == "incontext":
            from steerlab.incontext.experiment import format_table2, format_vlm

            print(format_table2(doc["table"]))
            vlm_lines = format_vlm(doc["summaries"])
            if vlm_lines:
                print(vlm_lines)
        else:
            from steerlab.control.experiment import format_failures

            print(format_scores(summary["scores"], summary["metric"]))
            print(format_failures(summary.pop("failures")))
        summary.pop("scores")
    return summary


# ------------------------------------------------------------------ the tour

#: tour sizes, normal and under STEERLAB_FAST=1
#: (``queries``: in-context high-level steps, None: the paper's)
TOUR_SIZES = {
    "episodes": (16, 4),
    "train_steps": (200, 10),
    "eval_episodes": (2, 1),
    "steer_seeds": (3, 1),
    "queries": (None, 2),
}
TOUR_CHECKPOINTS = ("steerable.pt", "baseline.pt", "reasoner.pt", "reasoner_noreason.pt")
#: the results file and split (or rubric task) of each stage that the shipped runs measured too
TOUR_COLUMNS = {
    "eval_policy": ("oracle", "in_distribution"),
    "oracle": ("oracle", "spatial"),
    "reasoner": ("reasoner", "in_distribution"),
    "incontext": ("incontext", "spatial"),
}
#: per steering stage: what it measures, the row it reports, the paper's figure, the paper's claim
TOUR_FINDINGS = {
    "oracle": (
        "success on the spatial split (two identical plates: the task says which)",
        "method",
        "its figure gives no numbers",
        "with every style the oracle nearly saturates, and each style beats the task command alone",
    ),
    "reasoner": (
        "success on in-distribution pick and place (paper Table I)",
        "controller",
        "Table I, aggregate over its splits",
        "the reasoner leads its non-reasoning ablation and the task-only policy, most of all off"
        " the training distribution",
    ),
    "incontext": (
        "task progress (the share of rubric steps done) on the spatial task (paper Table II)",
        "controller",
        "Table II, the same task",
        "the full planner first, the task-only policy last",
    ),
}
#: what to open after the tour
TOUR_NEXT = (
    "Next: the course, one idea a notebook, every knob in one Configuration cell:",
    "  jupyter lab notebooks/      then open 00_the_widowx_sim.ipynb",
    "Every experiment at full size, with the command that regenerates it: docs/results.md",
)


def _pm(v, scale: float = 1.0) -> str:
    return f"{scale * v[0]:.0f} ± {scale * v[1]:.0f}"


def _tour_line(name: str, result: dict) -> str:
    """One stage's result in a few words."""
    if name == "collect":
        return (
            f"{result['episodes']} episodes, {result['steps']} steps; "
            f"expert success {result['success_rate']}"
        )
    if name == "label":
        share = ", ".join(
            f"{style} {100 * n / max(result['commands'], 1):.0f} %"
            for style, n in result["per_style"].items()
        )
        return (
            f"{result['episodes']} episodes -> {result['subtasks']} subtasks "
            f"(+ {result['detours']} detours) -> {result['commands']} commands "
            f"({result['unique_commands']} unique): {share}"
        )
    if name == "train":
        val = result["val"]
        if not val:
            return f"{result['steps']} steps (no validation episodes)"
        return (
            f"{result['steps']} steps; validation: loss {val['loss']:.3f}, translation error "
            f"{val['xyz_error_mm']:.1f} mm/step, gripper {100 * val['gripper_accuracy']:.0f} %"
        )
    if name == "eval_policy":
        return (
            f"task success {_pm(result['task_success'], 100)} %, motion agreement "
            f"{_pm(result['motion_agreement'], 100)} %, "
            f"point reaching {_pm(result['point_reaching'], 100)} %"
        )
    column = TOUR_COLUMNS[name][1]
    cells = [
        f"{row_name} {_pm(row.get(column) or row.get('aggregate') or next(iter(row.values())))}"
        for row_name, row in result["scores"].items()
    ]
    return f"{result['metric']} ({column}): " + ", ".join(cells)


def _shipped_training(path: Path) -> dict | None:
    """Steps, demonstrations, minutes and last validation figures of a shipped policy checkpoint."""
    from steerlab.policy import load_checkpoint

    try:
        ckpt = load_checkpoint(path)
    except Exception:  # noqa: BLE001  (a note, not a stage: without it the tour goes on)
        return None
    info, val = ckpt["info"], (ckpt["history"].get("val_metrics") or [[None, {}]])[-1][1]
    episodes = len(info.get("train_episodes", [])) + len(info.get("val_episodes", []))
    return {
        "steps": ckpt["train_config"].get("steps"),
        "batch_size": ckpt["train_config"].get("batch_size"),
        "episodes": episodes,
        "minutes": info.get("train_seconds", 0) / 60,
        "val": val,
    }


def _tour_notes(name: str, result: dict, size: dict, shipped: dict) -> list[str]:
    """What a stage's figure means for a toy run, and what the shipped checkpoints score there."""
    trained = shipped.get("train")
    if name == "collect":
        lines = [
            "the scripted expert reads the simulator's truth, so it finishes (nearly) every task;"
            " these demonstrations are the toy policy's training data"
        ]
        if trained:
            lines.append(
                f"(the shipped policies were trained on {trained['episodes']:,} such"
                " demonstrations)"
            )
        return lines
    if name == "label":
        return [
            "every subtask becomes a pool of steering commands in six styles and a rationale;"
            " training gives each frame one command from its pool"
        ]
    if name == "train":
        lines = [
            f"a toy run: {result['steps']} steps on {size['episodes']} demonstrations, to show the"
            " loop; a policy needs thousands of steps on hundreds of demonstrations"
        ]
        if trained and trained["val"]:
            val = trained["val"]
            lines.append(
                f"shipped steerable.pt: {trained['steps']:,} steps of batch {trained['batch_size']}"
                f" on {trained['episodes']:,} demonstrations, {trained['minutes']:.0f} min: "
                f"translation error {val['xyz_error_mm']:.1f} mm/step, gripper "
                f"{100 * val['gripper_accuracy']:.0f} %"
            )
        return lines
    figures = shipped.get(name)
    per_row = result["episodes"] / max(len(result["scores"]), 1) if "episodes" in result else None
    if name == "eval_policy":
        episodes = size["eval_episodes"]
        lines = [
            f"{episodes} episode(s) per task: one episode moves a task's rate by "
            f"{100 / episodes:.0f} points, and ± is one standard error. After "
            f"{size['train_steps']} training steps a task success near 0 % is expected; "
            "motion agreement and point reaching show whether commands steer it at all"
        ]
        if figures and "task" in figures["scores"]:
            lines.append(
                f"shipped steerable.pt, same suite, {figures['episodes_per_task']} episodes per"
                f" task: task success {_pm(figures['scores']['task'])} % ({figures['file']},"
                " method 'task')"
            )
        return lines
    what = TOUR_FINDINGS[name]
    lines = []
    if per_row:
        lines.append(
            f"{what[0]}: {per_row:.0f} episode(s) per {what[1]}, so a rate moves in steps of"
            f" {100 / per_row:.0f} points: too coarse to rank them; the shipped run below can"
        )
    if figures:
        rows = {r: v for r, v in figures["scores"].items() if r in result["scores"]}
        cells = ", ".join(f"{row} {_pm(v)}" for row, v in (rows or figures["scores"]).items())
        lines.append(
            f"shipped run ({figures['episodes_per_task']} episodes per task, {figures['file']}):"
            f" {cells}"
        )
        paper = figures.get("paper") or shipped.get(f"{name}_paper") or {}
        paper = {r: v for r, v in paper.items() if r in (rows or figures["scores"])}
        if paper:
            lines.append(
                f"the paper ({what[2]}): " + ", ".join(f"{r} {v:.0f}" for r, v in paper.items())
            )
    lines.append(f"the paper's finding: {what[3]}")
    return lines


def cmd_tour(args) -> dict:
    """Run every stage once, small: demonstrations, labels, a short training run and its closed-loop
    check, then the three steering experiments on a few episodes with the shipped checkpoints.
    Each stage's figure comes with what it means at this size and what the shipped checkpoints
    score on the same stage (`steerlab.report.shipped_scores`)."""
    from steerlab.commands import label_dataset
    from steerlab.data import collect
    from steerlab.report import shipped_scores

    size = {k: v[runtime.FAST] for k, v in TOUR_SIZES.items()}
    size.update(
        {k: getattr(args, k) for k in ("episodes", "train_steps") if getattr(args, k) is not None}
    )
    out, ckpt, n, workers = (
        Path(args.out),
        Path(args.checkpoints),
        size["eval_episodes"],
        args.workers,
    )
    policy, baseline = str(ckpt / "steerable.pt"), str(ckpt / "baseline.pt")
    missing = [str(ckpt / f) for f in TOUR_CHECKPOINTS if not (ckpt / f).is_file()]
    if missing:
        raise FileNotFoundError(
            f"the tour's steering runs need {', '.join(missing)} (see --checkpoints)"
        )
    results = data_samples() / "results"
    shipped = {
        stage: shipped_scores(file, column, results)
        for stage, (file, column) in TOUR_COLUMNS.items()
    }
    shipped["train"] = _shipped_training(CHECKPOINTS / "steerable.pt")
    shipped["reasoner_paper"] = (shipped_scores("reasoner", "aggregate", results) or {}).get(
        "paper"
    )

    train = argparse.Namespace(
        data=str(out / "data"),
        out=str(out / "steerable.pt"),
        steps=size["train_steps"],
        device="auto",
        seed=args.seed,
        baseline=False,
        preset="lesson",
    )
    check = argparse.Namespace(
        policy=train.out,
        episodes=n,
        families=None,
        workers=workers,
        steerability=True,
        results=str(out / "eval_policy.jsonl"),
        steer_seeds=size["steer_seeds"],
        temperature=None,
        arm=None,
    )
    stages = [
        (
            "collect",
            "collecting scripted demonstrations",
            lambda: collect(
                out / "data",
                episodes=size["episodes"],
                workers=workers,
                seed=args.seed,
                overwrite=True,  # the tour's own folder: a rerun starts it afresh
            ),
        ),
        (
            "label",
            "labelling: subtasks, steering-command pools, rationales",
            lambda: label_dataset(out / "data", seed=args.seed).to_dict(),
        ),
        (
            "train",
            f"training a small steerable policy ({size['train_steps']} steps)",
            lambda: cmd_train(train),
        ),
        (
            "eval_policy",
            "closed-loop check of that policy: task success, steerability",
            lambda: cmd_eval_policy(check),
        ),
        (
            "oracle",
            "oracle steering (shipped policy): task command vs all styles, spatial split",
            lambda: eval_oracle(
                policy,
                out / "oracle" / "oracle.json",
                workers,
                n,
                ["task", "all styles"],
                ["spatial"],
            ),
        ),
        (
            "reasoner",
            "embodied reasoner (shipped checkpoints), in-distribution",
            lambda: eval_reasoner(
                policy,
                baseline,
                ckpt / "reasoner.pt",
                ckpt / "reasoner_noreason.pt",
                out / "reasoner" / "reasoner.json",
                workers,
                n,
                ["in_distribution"],
            ),
        ),
        (
            "incontext",
            "in-context planners (shipped policies), spatial task",
            lambda: eval_incontext(
                policy,
                baseline,
                out / "incontext" / "incontext.json",
                workers,
                n,
                tasks=["spatial"],
                queries=size["queries"],
            ),
        ),
    ]
    summary: dict = {"fast": runtime.FAST, "out": str(out), "seconds_per_stage": {}}
    t0 = time.perf_counter()
    for i, (name, text, run) in enumerate(stages, 1):
        print(f"== {i}/{len(stages)} {text}  [{time.perf_counter() - t0:.0f} s]", flush=True)
        lap = time.perf_counter()
        result = run()
        result.pop("doc", None)
        summary[name] = result
        summary["seconds_per_stage"][name] = round(time.perf_counter() - lap, 1)
        print("   " + _tour_line(name, result), flush=True)
        for line in _tour_notes(name, result, size, shipped):
            kept = line.replace(" ± ", "\xa0±\xa0")  # "17 ± 8" stays on one line
            text = textwrap.fill(kept, 100, initial_indent="   - ", subsequent_indent="     ")
            print(text.replace("\xa0", " "), flush=True)
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    width = max(map(len, summary["seconds_per_stage"]))
    print(f"\n{'stage':<{width}}  {'seconds':>7}")
    for name, seconds in summary["seconds_per_stage"].items():
        print(f"{name:<{width}}  {seconds:>7.0f}")
    print(f"{'total':<{width}}  {summary['seconds']:>7.0f}  everything is under {out}\n")
    print("\n".join(TOUR_NEXT))
    return summary if args.json else {}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="steerlab", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, func, help):
        p = sub.add_parser(name, help=help)
        p.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
        p.set_defaults(func=func)
        return p

    p = add("tour", cmd_tour, "run every stage once, small (the main job)")
    p.add_argument("--out", default="runs/tour", help="folder for everything the tour writes")
    for flag, what in (
        ("episodes", "demonstrations to collect"),
        ("train_steps", "training steps"),
    ):
        normal, fast = TOUR_SIZES[flag]
        p.add_argument(
            f"--{flag.replace('_', '-')}",
            type=positive_int,
            help=f"{what} (default {normal}; {fast} under STEERLAB_FAST=1)",
        )
    p.add_argument(
        "--checkpoints",
        default=str(CHECKPOINTS),
        help=f"folder of {', '.join(TOUR_CHECKPOINTS)} for the steering runs "
        "(default the shipped ones)",
    )
    p.add_argument("--workers", type=positive_int, default=2)
    p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser(
        "learn-affordances",
        add_help=False,
        help="learn which steering style works when, from rollouts (`--help` lists its flags)",
    )
    p.set_defaults(func=cmd_learn_affordances, json=False)

    p = add("collect", cmd_collect, "collect scripted demonstrations")
    p.add_argument("--episodes", type=positive_int, default=64)
    p.add_argument("--workers", type=positive_int, default=2)
    p.add_argument("--out", required=True)
    again = p.add_mutually_exclusive_group()
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue the run that made --out (same settings, checked against its "
        "collection.json): keep its episodes, record the missing ones",
    )
    again.add_argument(
        "--overwrite",
        action="store_true",
        help="remove --out's dataset files (episodes, labels, collection.json) first",
    )
    p.add_argument(
        "--families",
        nargs="+",
        default=None,
        help="task families (default: the in-distribution ones)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--perturb",
        type=float,
        default=DEFAULT_PERTURB,
        help="DART noise std (m) on the executed translation; 0 records the plain expert",
    )
    p.add_argument(
        "--detour",
        type=float,
        default=DEFAULT_DETOUR,
        help="chance an episode starts with a steering detour "
        "(the arm moves one way, then the expert takes over)",
    )
    p.add_argument(
        "--hold",
        type=int,
        default=DEFAULT_HOLD,
        help="still steps recorded after the expert is done (where a policy learns to stop)",
    )
    p.add_argument(
        "--held-detour",
        type=float,
        default=0.0,
        help="chance of a steering detour with the object in hand, once the expert has lifted it",
    )
    p.add_argument(
        "--visit",
        type=float,
        default=0.0,
        help="chance that a detour with the object in hand carries it above another object",
    )
    p.add_argument(
        "--detour-stop",
        type=int,
        default=0,
        help='still steps after each detour, said "stop" (where a policy learns to stop)',
    )

    p = add(
        "label",
        cmd_label,
        "write steering-command pools and rationales beside the episodes (labels.json)",
    )
    p.add_argument("data", help="a dataset folder from `steerlab collect`")
    p.add_argument("--seed", type=int, default=0)

    p = add(
        "export-lerobot", cmd_export_lerobot, "export a labelled dataset in the LeRobot v3.0 layout"
    )
    p.add_argument("data")
    p.add_argument("out")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--no-language",
        action="store_true",
        help="leave out the language columns (LeRobot 0.4 releases refuse them)",
    )

    p = add("train", cmd_train, "train the steerable policy (or the task-only baseline)")
    p.add_argument("--data", required=True, help="dataset folder: episode_*.npz (+ labels.json)")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument(
        "--baseline",
        action="store_true",
        default=None,
        help="train on the task instruction only (the standard policy)",
    )
    p.add_argument(
        "--preset",
        default="lesson",
        help="lesson (default): TrainConfig's defaults, the course's 10-minute run; full: the "
        "shipped checkpoints' recipe, every field pinned; --config and the flags override it",
    )
    p.add_argument("--config", help="JSON file of TrainConfig fields; the flags below override it")
    p.add_argument(
        "--init",
        help="a VLM checkpoint (`steerlab pretrain-vlm`) whose image trunk and text encoder the "
        "policy starts from, the VLA recipe (default: from scratch)",
    )
    p.add_argument("--steps", type=positive_int, help="optimiser steps (default: the preset's)")
    p.add_argument("--batch-size", type=positive_int, help="frames per step, all processes")
    p.add_argument("--lr", type=float, help="peak learning rate")
    p.add_argument("--seed", type=int, help="seeds the split, weights and draws (default 0)")
    p.add_argument("--image-size", type=positive_int, help="network input side in pixels")
    p.add_argument("--max-episodes", type=positive_int, help="use at most this many episodes")
    p.add_argument("--device", help="cpu, cuda, cuda:N or auto (default: CUDA when available)")
    p.add_argument("--no-progress", action="store_false", dest="progress", default=None)
    p.add_argument(
        "--threads",
        type=thread_count,
        dest="num_threads",
        help="torch CPU threads per process (default: the idle CPUs, or OMP_NUM_THREADS)",
    )

    p = add(
        "train-reasoner",
        cmd_train_reasoner,
        "train the embodied reasoner (or its non-reasoning ablation)",
    )
    p.add_argument("--data", required=True, help="a labelled dataset folder (with rationales)")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument(
        "--config", help="JSON file of ReasonerConfig fields; the flags below override it"
    )
    p.add_argument(
        "--no-reasoning",
        "--no-rationale",
        action="store_false",
        dest="with_rationale",
        default=None,
        help="the ablation: emit the command alone",
    )
    p.add_argument("--steps", type=positive_int, help="optimiser steps (default: ReasonerConfig's)")
    p.add_argument("--batch-size", type=positive_int, help="frames per step")
    p.add_argument("--lr", type=float, help="peak learning rate")
    p.add_argument("--seed", type=int, help="seeds the split, weights and draws (default 0)")
    p.add_argument("--max-episodes", type=positive_int, help="use at most this many episodes")
    p.add_argument("--no-progress", action="store_false", dest="progress", default=None)
    p.add_argument(
        "--threads",
        type=thread_count,
        dest="num_threads",
        help="torch CPU threads per process (default: the idle CPUs, or OMP_NUM_THREADS)",
    )
    p.add_argument(
        "--init",
        help="a VLM checkpoint (`steerlab pretrain-vlm`) to fine-tune (default: from scratch)",
    )

    p = add("pretrain-vlm", cmd_pretrain_vlm, "pretrain the tiny VLM on the web corpus")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument("--config", help="JSON file of VLMConfig fields; the flags below override it")
    p.add_argument("--steps", type=positive_int, help="optimiser steps (default: VLMConfig's)")
    p.add_argument("--scenes", type=positive_int, help="training scenes in the corpus")
    p.add_argument("--corpus", dest="data", help="corpus cache folder (default runs/vlm/corpus)")
    p.add_argument("--workers", type=positive_int, help="processes rendering the corpus")
    p.add_argument("--batch-size", type=positive_int, help="questions per step")
    p.add_argument("--lr", type=float, help="peak learning rate")
    p.add_argument("--seed", type=int, help="seeds the split, weights and draws (default 0)")
    p.add_argument("--no-progress", action="store_false", dest="progress", default=None)
    p.add_argument(
        "--threads",
        type=thread_count,
        dest="num_threads",
        help="torch CPU threads (default: the idle CPUs, or OMP_NUM_THREADS)",
    )

    p = add("eval-vlm", cmd_eval_vlm, "the tiny VLM's pointing and answers on evaluation scenes")
    p.add_argument("--vlm", required=True, help="a VLM checkpoint (`steerlab pretrain-vlm`)")
    p.add_argument(
        "--scenes", type=positive_int, default=400, help="evaluation scenes (default 400)"
    )
    p.add_argument(
        "--corpus", default="runs/vlm/corpus", help="corpus cache folder (default runs/vlm/corpus)"
    )
    p.add_argument("--workers", type=positive_int, default=1, help="processes rendering scenes")
    p.add_argument(
        "--out",
        default=str(data_samples() / "results" / "vlm.json"),
        help="results file (default data_samples/results/vlm.json)",
    )

    from steerlab.incontext.experiment import PLANNERS
    from steerlab.incontext.perception import PERCEPTIONS
    from steerlab.incontext.rubrics import SUITE_TASKS

    p = add(
        "eval", cmd_eval, "an experiment's suite: the oracle, the reasoner or in-context steering"
    )
    p.add_argument("--suite", required=True, choices=["oracle", "reasoner", "incontext"])
    add_seed_flags(p)
    p.add_argument(
        "--episodes",
        type=positive_int,
        help="episodes per task (default the experiment's: 24; incontext 10)",
    )
    p.add_argument("--workers", type=positive_int, default=2)
    p.add_argument(
        "--threads",
        type=thread_count,
        help="torch CPU threads per evaluation process (default: the idle CPUs shared among "
        "the workers, or OMP_NUM_THREADS)",
    )
    p.add_argument(
        "--policy", default=str(CHECKPOINTS / "steerable.pt"), help="steerable policy checkpoint"
    )
    p.add_argument(
        "--out",
        help="results JSON, resumable JSONL files beside it (default runs/SUITE/SUITE.json)",
    )
    p.add_argument(
        "--style",
        nargs="+",
        choices=list(oracle_style_names()),
        metavar="S",
        help=f"oracle: methods to run, of {', '.join(oracle_style_names())} (default all)",
    )
    p.add_argument("--split", nargs="+", help="oracle, reasoner: splits to run (default all)")
    own_keypoints(p, "oracle, reasoner: ")
    p.add_argument(
        "--chooser",
        help="oracle: a style chooser from `steerlab learn-affordances` (its chooser.json); "
        "adds the method 'learned chooser'",
    )
    p.add_argument(
        "--planner",
        choices=list(PLANNERS),
        help="incontext: one planner (default: Table II's four controllers)",
    )
    p.add_argument(
        "--task",
        nargs="+",
        choices=SUITE_TASKS,
        metavar="T",
        help=f"incontext: tasks to run, of {', '.join(SUITE_TASKS)} (default all)",
    )
    p.add_argument(
        "--queries",
        type=positive_int,
        help="incontext: high-level steps per episode (default the paper's)",
    )
    p.add_argument(
        "--allow-fallback",
        action="store_true",
        default=None,
        help="incontext, --planner vlm: score episodes in which the VLM gave no usable command "
        "(every query fell back), with a warning, instead of stopping with an error",
    )
    p.add_argument(
        "--perception",
        choices=list(PERCEPTIONS),
        help="incontext: what the offline planners see through: the tiny VLM pointing at the "
        "objects the task names (vlm, the default) or the simulator's segmentation and true "
        "labels (privileged)",
    )
    p.add_argument(
        "--vlm",
        help="incontext, --perception vlm: the tiny VLM checkpoint (default the shipped "
        "data_samples/checkpoints/vlm.pt)",
    )
    p.add_argument(
        "--baseline", help="reasoner, incontext: task-only policy (default the shipped baseline.pt)"
    )
    p.add_argument(
        "--reasoner", help="reasoner: reasoner checkpoint (default the shipped reasoner.pt)"
    )
    p.add_argument(
        "--noreason",
        help="reasoner: non-reasoning ablation (default the shipped reasoner_noreason.pt)",
    )
    p.add_argument(
        "--reasoner-vlm",
        help="reasoner: a reasoner fine-tuned from the VLM (train-reasoner --init), run as two "
        "more controllers with --noreason-vlm (e.g. the shipped reasoner_vlm.pt)",
    )
    p.add_argument(
        "--noreason-vlm",
        help="reasoner: the non-reasoning ablation fine-tuned from the VLM, with --reasoner-vlm",
    )
    p.add_argument(
        "--baseline-vlm",
        help="reasoner: a task-only policy started from the VLM (train --baseline --init), run "
        "as one more controller, standard_vlm (e.g. the shipped baseline_vlm.pt)",
    )
    p.add_argument(
        "--only",
        nargs="+",
        metavar="CONTROLLER",
        help="reasoner: run only these controllers (e.g. standard_vlm) and keep the others' rows "
        "from the --out file already there, which must hold the same splits, episodes, seeds "
        "and checkpoints",
    )

    p = add("eval-policy", cmd_eval_policy, "closed-loop task success and steerability of a policy")
    p.add_argument("--policy", required=True, help="checkpoint")
    p.add_argument("--episodes", type=positive_int, default=24, help="episodes per task family")
    p.add_argument("--families", nargs="+", default=None)
    p.add_argument("--workers", type=positive_int, default=2)
    p.add_argument(
        "--threads",
        type=thread_count,
        help="torch CPU threads per evaluation process (default: the idle CPUs shared among "
        "the workers, or OMP_NUM_THREADS)",
    )
    p.add_argument(
        "--results", default="runs/eval_policy.jsonl", help="JSONL file results are appended to"
    )
    add_seed_flags(p)
    p.add_argument("--no-steerability", dest="steerability", action="store_false")
    p.add_argument(
        "--no-per-style",
        dest="per_style",
        action="store_false",
        help="leave out the per-style check from start phases across the task",
    )
    p.add_argument(
        "--steer-seeds",
        type=positive_int,
        default=12,
        help="steerability start states (per style and phase in the per-style check)",
    )
    p.add_argument(
        "--temperature",
        type=float,
        help="sampling temperature of the policy's drawn action bins, 0 "
        "greedy (default steerlab.policy.TEMPERATURE)",
    )
    p.add_argument(
        "--arm",
        choices=("mean", "draw"),
        help="arm dimensions: the mean bin of their distribution, or "
        "drawn like the gripper (default steerlab.policy.ARM_DECODING)",
    )
    own_keypoints(p)

    p = add("report", cmd_report, "regenerate docs/results.md from the experiments' results files")
    p.add_argument("--results", default="data_samples/results", help="folder of results JSON")
    p.add_argument("--out", default="docs/results.md", help="Markdown page to write")

    p = add("bench", cmd_bench, "speed measurements (ours vs the raw ceiling, side by side)")
    p.add_argument("what", choices=["env", "infer", "train"])
    p.add_argument("--seconds", type=float, default=3.0, help="env: seconds per measurement")
    p.add_argument(
        "--checkpoint", default=None, help="infer: a checkpoint (default: a fresh model)"
    )
    p.add_argument("--data", default=None, help="train: a labelled dataset (default: synthetic)")
    return parser


#: what bad input raises (a bad value, file or folder: steerlab's own errors are ValueErrors);
#: `main` prints it as one line and exits 2, anything else is a bug and keeps its traceback
USER_ERRORS = (
    ValueError,
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if (
        args.command == "learn-affordances"
    ):  # its own parser reads the rest (`steerlab.affordance.cli_main`)
        args.json, args.rest = "--json" in rest, [r for r in rest if r != "--json"]
    elif rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    try:
        with runtime.requested_threads(getattr(args, "threads", None)):  # eval, eval-policy
            summary = args.func(args)
    except USER_ERRORS as exc:
        text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"steerlab {args.command}: error: {text or type(exc).__name__}", file=sys.stderr)
        return 2
    _emit(summary, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
