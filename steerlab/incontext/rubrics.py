"""The multi-step suite of the in-context experiment: five tasks, each scored by a rubric
(paper Table II).

Tasks (two prompts each, trials split equally between them): ``long_horizon_1`` (make X
the only object on the plate), ``long_horizon_2`` (sort food and toys into two
containers), ``motion`` (stack the two blocks on a plate or towel: the second block goes
higher than anything in training), ``spatial`` (the left or right one of two identical
targets) and ``semantic`` (a held-out object). A `Rubric` is a list of steps, each scored
success/fail from the sim state at every high-level query and at the end; credit is
revoked when progress is undone, except for first interactions and pick-ups, which keep
it. Once every step holds, the score is frozen (the paper stops the episode there). Task
progress is the mean of the final credits. 20 high-level steps (25 for long horizon 2) of
20 control steps each. `run_rubric_suite` runs episodes with `steerlab.control.run_suite`
(spawned processes, appended to a resumable JSONL file); `steerlab.incontext.incontext_experiment`
runs the four controllers of Table II on it.

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from steerlab.control.runner import controller_key, controller_policy, run_suite, styles_of
from steerlab.incontext.vlm import VLMRunError
from steerlab.sim.tasks import FOOD, TOYS, TaskSpec, WorldState, is_on, make_task, sample_layout
from steerlab.stats import mean_sem

QUERY_EVERY = 20  # control steps per high-level query
INTERACT = 0.02  # m: an object moved this far from its start has been interacted with


@dataclass(frozen=True)
class RubricItem:
    """One rubric step: its text, its check on the world, whether its credit is kept once earned."""

    text: str
    check: Callable[[WorldState], bool]
    keep: bool = False  # first interaction / pick-up: never revoked


class RubricTracker:
    """Scores a rubric at each query: ``credits`` now, ``history`` one row per update, ``done``
    once all hold."""

    def __init__(self, items: list[RubricItem]):
        if not items:
            raise ValueError("RubricTracker: a rubric needs at least one item")
        self.items = list(items)
        self.credits = [False] * len(items)
        self.history: list[list[bool]] = []
        self.done = False

    def update(self, world: WorldState) -> list[bool]:
        """Score ``world``; kept items OR their earlier credit; frozen after a full score."""
        if not self.done:
            now = [bool(item.check(world)) for item in self.items]
            self.credits = [
                (c or n) if item.keep else n for item, c, n in zip(self.items, self.credits, now)
            ]
            self.done = all(self.credits)
        self.history.append(list(self.credits))
        return list(self.credits)

    @property
    def progress(self) -> float:
        """Task progress: the share of rubric steps credited, 0..1."""
        return float(np.mean(self.credits))


# ------------------------------------------------------------------ rubric steps


def _label(name: str) -> str:
    return name.replace("_", " ")


def picked(name: str) -> RubricItem:
    return RubricItem(
        f"pick up the {_label(name)}", lambda w: bool(w.ever_grasped[w.index(name)]), keep=True
    )


def interacted(name: str) -> RubricItem:
    def check(w: WorldState) -> bool:
        i = w.index(name)
        return bool(w.ever_grasped[i] or np.linalg.norm(w.pos[i] - w.start_pos[i]) > INTERACT)

    return RubricItem(f"interact with the {_label(name)}", check, keep=True)


def placed(name: str, target: str, text: str | None = None) -> RubricItem:
    return RubricItem(
        text or f"the {_label(name)} on the {_label(target)}", lambda w: is_on(w, name, target)
    )


def removed(name: str, target: str) -> RubricItem:
    return RubricItem(
        f"the {_label(name)} no longer on the {_label(target)}",
        lambda w: not is_on(w, name, target),
    )


def picked_count(names: list[str], k: int) -> RubricItem:
    what = "a first" if k == 1 else "a second"
    return RubricItem(
        f"pick up {what} block",
        lambda w: sum(bool(w.ever_grasped[w.index(n)]) for n in names) >= k,
        keep=True,
    )


def stacked(names: list[str], target: str, levels: int) -> RubricItem:
    """``levels`` = 1: some block on ``target``; 2: one block on another that is on ``target``."""

    def check(w: WorldState) -> bool:
        if levels == 1:
            return any(is_on(w, n, target) for n in names)
        return any(
            is_on(w, a, target) and is_on(w, b, a) for a, b in itertools.permutations(names, 2)
        )

    return RubricItem(f"stack {levels} complete", check)


# ------------------------------------------------------------------ the suite

SUITE_TASKS = ("long_horizon_1", "long_horizon_2", "motion", "spatial", "semantic")
HIGH_LEVEL_STEPS = {
    "long_horizon_1": 20,
    "long_horizon_2": 25,
    "motion": 20,
    "spatial": 20,
    "semantic": 20,
}
BLOCKS = ("yellow_block", "green_block")  # bottom first: the larger block carries the smaller


@dataclass(frozen=True)
class RubricSpec:
    """One suite episode: which task, which of its two prompts, which seed."""

    task: str
    prompt: int
    seed: int


def make_rubric_suite(
    episodes_per_task: int = 10, seed: int = 20_000, tasks=SUITE_TASKS
) -> list[RubricSpec]:
    """Seeded specs; episodes alternate between a task's two prompts (seeds far from training's)."""
    out = []
    for task in tasks:
        if task not in SUITE_TASKS:
            raise ValueError(
                f"make_rubric_suite: unknown task {task!r}; tasks: {', '.join(SUITE_TASKS)}"
            )
        out += [RubricSpec(task, i % 2, seed + i) for i in range(int(episodes_per_task))]
    return out


def suite_task(spec: RubricSpec) -> tuple[TaskSpec, list[RubricItem]]:
    """The `TaskSpec` (drawn from ``spec.seed``) and rubric of one suite episode."""
    if spec.task not in SUITE_TASKS or spec.prompt not in (0, 1):
        raise ValueError(
            f"suite_task: no task {spec.task!r} prompt {spec.prompt!r}; "
            f"tasks {SUITE_TASKS}, prompts 0, 1"
        )
    rng = np.random.default_rng(spec.seed)
    pick = lambda pool: str(rng.choice(sorted(pool)))  # noqa: E731
    if spec.task == "long_horizon_1":
        main = ("mushroom", "green_block")[spec.prompt]
        other = pick({"mushroom", "green_block", "yellow_block", "eggplant"} - {main})
        task = make_task("only_on_plate", [main, other], "plate")
        rubric = [
            interacted(other),
            removed(other, "plate"),
            picked(main),
            placed(main, "plate", f"put the {_label(main)} down on the plate"),
        ]
    elif spec.task == "long_horizon_2":
        first, second = (("bowl", "pot"), ("pot", "bowl"))[spec.prompt]
        n_food = int(rng.integers(1, 3))
        food = [str(x) for x in rng.choice(sorted(FOOD), size=n_food, replace=False)]
        toys = [str(x) for x in rng.choice(sorted(TOYS), size=3 - n_food, replace=False)]
        objects = [str(x) for x in rng.permutation(food + toys)]
        task = make_task("sort", objects, first, second)
        rubric = []
        for name in objects:
            rubric += [picked(name), placed(name, first if name in FOOD else second)]
    elif spec.task == "motion":
        target = ("plate", "towel")[spec.prompt]
        task = TaskSpec("put", BLOCKS, target, None, f"stack the blocks on the {target}")
        rubric = [
            picked_count(list(BLOCKS), 1),
            stacked(list(BLOCKS), target, 1),
            picked_count(list(BLOCKS), 2),
            stacked(list(BLOCKS), target, 2),
        ]
    elif spec.task == "spatial":
        main, target = (("banana", "plate"), ("corn", "bowl"))[spec.prompt]
        side = ("left", "right")[(spec.seed // 2) % 2]
        task = make_task(
            "put",
            [main, pick({"carrot", "spoon", "green_block"})],
            target,
            split="spatial",
            side=side,
        )
        rubric = [
            picked(main),
            placed(main, f"{target}_{side}", f"put the {_label(main)} on the {side} {target}"),
        ]
    else:  # semantic
        main, target = (("hammer", "towel"), ("screw", "plate"))[spec.prompt]
        task = make_task(
            "put", [main, pick({"carrot", "mushroom", "yellow_block"})], target, split="semantic"
        )
        rubric = [picked(main), placed(main, target, f"put the {_label(main)} on the {target}")]
    return task, rubric


class ScoredHighLevel:
    """Wraps a high level: before each of its queries the rubric is scored on the sim state."""

    def __init__(self, inner, rubric: list[RubricItem]):
        self.inner = inner
        self.rubric = rubric
        self.tracker = RubricTracker(rubric)
        self._env = None

    def reset(self, env) -> None:
        self._env = env
        self.tracker = RubricTracker(self.rubric)
        self.inner.reset(env)

    def command(self, obs, history):
        self.tracker.update(self._env.world_state())
        return self.inner.command(obs, history)


# ------------------------------------------------------------------ running


def all_fell_back(stats: dict) -> bool:
    """Whether a high level's ``stats`` say every query of its episode fell back."""
    return stats.get("fallbacks", 0) >= stats.get("queries", 0) > 0


def run_rubric_episode(
    spec: RubricSpec, controller: dict, keep_images: bool = False, policy=None
) -> dict:
    """One scored episode: its JSON-able row (with ``keep_images``, also ``frames`` and the high
    level).

    ``controller``: ``{"policy": checkpoint, "high_level": name}`` (see
    `steerlab.control.make_high_level`), optionally ``"queries"``: high-level steps instead
    of the task's (for quick runs), and ``"allow_fallback"``; ``policy`` overrides the
    checkpoint with a loaded one. ``high_level_stats`` is the high level's ``stats`` (a VLM
    planner's requests, HTTP errors, unusable answers, fallbacks). An episode in which every
    query fell back (the VLM gave no usable command) raises `VLMRunError`, and no row is
    kept, unless ``allow_fallback`` is true.
    """
    from steerlab.control import make_high_level, run_hierarchical
    from steerlab.sim import SteerEnv

    task, rubric = suite_task(spec)
    layout = sample_layout(task, np.random.default_rng([spec.seed, 1]))
    env = SteerEnv(
        task, max_steps=int(controller.get("queries", HIGH_LEVEL_STEPS[spec.task])) * QUERY_EVERY
    )
    high = ScoredHighLevel(
        make_high_level(controller.get("high_level", "task"), seed=spec.seed), rubric
    )
    try:
        rollout = run_hierarchical(
            env,
            policy or controller_policy(controller),
            high,
            seed=spec.seed,
            layout=layout,
            query_every=QUERY_EVERY,
            keep_images=keep_images,
        )
        high.tracker.update(env.world_state())  # the final state
    finally:
        env.close()
    stats = dict(getattr(high.inner, "stats", {}))
    if all_fell_back(stats) and not controller.get("allow_fallback"):
        raise VLMRunError(
            f"{controller.get('high_level')} on {spec.task}/{spec.prompt} seed {spec.seed}: all "
            f"{stats['queries']} queries fell back, the VLM gave no usable command "
            f"({stats.get('requests', 0)} requests, {stats.get('http_errors', 0)} HTTP errors, "
            f"{stats.get('timeouts', 0)} timeouts, {stats.get('connection_errors', 0)} "
            f"connection errors; last: {rollout.queries[-1].error or '?'}); check the endpoint, "
            "or pass allow_fallback (`--allow-fallback`) to score such episodes"
        )
    row = {
        **dataclasses.asdict(spec),
        "controller": controller_key(controller),
        "instruction": task.instruction,
        "rubric": [item.text for item in rubric],
        "credits": high.tracker.credits,
        "scores": high.tracker.history,
        "progress": high.tracker.progress,
        "complete": high.tracker.done,
        "styles": styles_of(rollout.queries),
        "refused": rollout.refused,
        "unstable": rollout.unstable,
        "steps": rollout.steps,
        "high_level_stats": stats,
        "timeline": rollout.timeline(),
    }
    if keep_images:
        row["frames"] = [q.image for q in rollout.queries]
        row["high_level"] = high.inner
    return row


def run_rubric_suite(
    specs: list[RubricSpec],
    controller: dict,
    results: str | os.PathLike,
    workers: int = 2,
    progress: bool = True,
) -> dict:
    """Run every spec not yet in ``results`` (JSONL) in ``workers`` spawned processes;
    `summarize_rubrics` of them."""
    return run_suite(
        specs,
        controller,
        results,
        workers,
        progress,
        episode_fn=run_rubric_episode,
        summary_fn=summarize_rubrics,
    )


def summarize_rubrics(rows: list[dict]) -> dict:
    """Task progress in percent, mean ± s.e., per (task, prompt), per task and over all episodes;
    styles used; ``vlm`` (`summarize_vlm`) when a VLM drove the episodes; ``perception`` (the
    tiny VLM's questions and unparsed answers, summed) when the planner saw through it."""
    pct = lambda sel: [100.0 * r["progress"] for r in sel]  # noqa: E731
    out = {"episodes": len(rows), "tasks": {}, "prompts": {}, "styles": {}}
    for task in SUITE_TASKS:
        sel = [r for r in rows if r["task"] == task]
        if sel:
            out["tasks"][task] = {
                "episodes": len(sel),
                "progress": mean_sem(pct(sel)),
                "complete": mean_sem([100.0 * r["complete"] for r in sel]),
            }
        for p in (0, 1):
            part = [r for r in sel if r["prompt"] == p]
            if part:
                out["prompts"][f"{task}/{p}"] = {
                    "episodes": len(part),
                    "instruction": part[0]["instruction"],
                    "progress": mean_sem(pct(part)),
                }
    for r in rows:
        for style, n in r.get("styles", {}).items():
            out["styles"][style] = out["styles"].get(style, 0) + n
    out["progress"] = mean_sem(pct(rows))
    vlm = summarize_vlm(rows)
    if vlm is not None:
        out["vlm"] = vlm
    perception = [
        r["high_level_stats"] for r in rows if "vlm_questions" in r.get("high_level_stats", {})
    ]
    if perception:  # the offline planner saw through the tiny VLM
        out["perception"] = {
            "episodes": len(perception),
            **{k: sum(int(s[k]) for s in perception) for k in PERCEPTION_COUNTS},
        }
    return out


#: `steerlab.incontext.perception.VLMPerception.stats` counts a summary adds up over episodes
PERCEPTION_COUNTS = ("vlm_questions", "vlm_unparsed")


#: `VLMPlanner.stats` counts a VLM summary adds up over episodes
VLM_COUNTS = (
    "queries",
    "requests",
    "retries",
    "http_errors",
    "timeouts",
    "connection_errors",
    "bad_bodies",
    "bad_answers",
    "fallbacks",
    "images_refused",
)


def summarize_vlm(rows: list[dict]) -> dict | None:
    """What the VLM did over ``rows`` (None when no row was VLM-driven): `VLM_COUNTS` summed,
    ``unusable_answers`` (bad bodies + bad answers), ``fallback_rate`` (% of queries that fell
    back), ``dead_episodes`` (episodes in which every query fell back) and, when there were
    any, a ``warning`` that the figures are not the VLM's."""
    stats = [r["high_level_stats"] for r in rows if "requests" in r.get("high_level_stats", {})]
    if not stats:
        return None
    out = {k: sum(int(s.get(k, 0)) for s in stats) for k in VLM_COUNTS}
    out["episodes"] = len(stats)
    out["unusable_answers"] = out["bad_bodies"] + out["bad_answers"]
    out["fallback_rate"] = round(100.0 * out["fallbacks"] / max(out["queries"], 1), 1)
    out["dead_episodes"] = sum(map(all_fell_back, stats))
    if out["dead_episodes"]:
        out["warning"] = (
            f"{out['dead_episodes']} of {len(stats)} episodes got no usable command from the VLM "
            f"({out['fallbacks']} of {out['queries']} queries fell back); their scores are the "
            "fallback's (the task instruction or the last good command), not the VLM's"
        )
    return out


# ------------------------------------------------------------------ Table II
