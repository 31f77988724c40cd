"""Steerability checks in closed loop: does the policy do what one command says, from a given state?

From the start pose:

* `motion_agreement`: "move left", "move up", ... for a few steps from the same start;
  a run agrees when the tool's net displacement lies within 60° of the commanded axis
  (cosine >= 0.5) and covers at least ``min_move`` along it.
* `point_reaching`: "reach for the object at [x, y]", naming only the point (the word
  "object", never the object's name) of one scene object; a run succeeds when the tool
  ends within ``tolerance`` (2 cm) of that object horizontally.

Across the task, `style_steerability`: a seeded put task, the scripted expert run until a
start phase of `PHASES` holds (`reach_phase`), then the policy given one command of each
style of `STYLE_CHECKS` (a run passes or not; the table is the pass rate per style and phase):

* point: "reach for" (hand empty) or "move above" (holding) the object at its pixel: the next
  object of the task (empty: the task's object; holding: the target), or, where the hand is
  there already (low beside the object, above the target), another object of the scene. Pass:
  the tool, or the held object, ends within `POINT_TOL` (xy) of that object.
* motion: "move <direction>" for `MOTION_STEPS` steps, then "stop" for `STOP_STEPS`; the
  direction turns with the seed (never "down" from low beside an object). Pass: the commanded
  steps' net motion within `MOTION_COSINE` of the axis and at least `MIN_MOVE` along it, and no
  more than `STOP_TOL` further that way once told to stop.
* trace: "move along" `TRACE_POINTS` pixels of the expert's own next `TRACE_STEPS` steps. Its
  figure is the symmetric mean distance (frame pixels) between the tool's projected path and
  the trace (standing at the trace's start does not score); pass: at most `TRACE_TOL`.
* subtask: the task's next subtask in words, judged by the sim's predicates: reach (empty; the
  tool within `steerlab.sim.tasks.REACH_DIST` of the object), grasp (low beside; the object
  held), move (holding; the object ends over the target, `steerlab.sim.tasks.is_over`, still
  held or already set down: a policy that goes on to place it has done the move), place (above the
  target; the object on it, `steerlab.sim.tasks.is_on`).

Task success under the task command is `steerlab.control.run_suite` with the ``"task"``
high level. Rollouts go through `steerlab.control.run_hierarchical` with a
`steerlab.control.FixedCommand` (the motion check: a two-command script), so the grammar gate
and the loop are the ones every experiment uses. The start-pose checks return the tool paths
(``(T + 1, 3)`` m, base frame) for plotting; the same seeds give the same start states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steerlab import sim
from steerlab.commands import Motion, Point, Segment, Trace, render
from steerlab.commands.features import object_phrase
from steerlab.commands.grammar import AXES
from steerlab.control.loop import FixedCommand, run_hierarchical
from steerlab.conventions import FRAME, to_pixels
from steerlab.expert import ScriptedExpert
from steerlab.sim.tasks import REACH_DIST, is_on, is_over, target_instance
from steerlab.stats import mean_sem

#: start phases of `style_steerability`, each reached by the scripted expert
PHASES = ("empty", "holding", "above_target", "low_beside")
#: the styles `style_steerability` checks
STYLE_CHECKS = ("point", "motion", "trace", "subtask")
#: the expert's subtask whose first action ends the lead-in to each phase (None: the start pose)
PHASE_SKILL = {"empty": None, "holding": "move", "above_target": "place", "low_beside": "grasp"}
#: the subtask each phase commands next (its `steerlab.commands.SKILLS` name)
NEXT_SKILL = {"empty": "reach", "holding": "move", "above_target": "place", "low_beside": "grasp"}
LEAD_IN_STEPS = 80  # an expert not in the phase by then (a failed grasp, say): the seed is skipped
POINT_TOL = 0.02  # m (xy) from the pointed object
MOTION_COSINE = 0.8  # the commanded steps' net motion within about 37° of the axis
MIN_MOVE = 0.01  # m along the axis over the commanded steps
MOTION_STEPS, STOP_STEPS = 5, 3  # steps of "move <direction>", then of "stop"
STOP_TOL = 0.01  # m further along the axis after "stop"
TRACE_STEPS, TRACE_POINTS = 8, 5  # expert steps a trace shows, pixels it has
TRACE_TOL = 10.0  # frame pixels: about 2 cm on the table's middle
#: control steps each style's run lasts (motion: `MOTION_STEPS` + `STOP_STEPS`)
CHECK_STEPS = {"point": 15, "trace": TRACE_STEPS + 7, "subtask": 20}


def _run(env, policy, command: str, steps: int, seed: int, layout) -> np.ndarray:
    rollout = run_hierarchical(
        env, policy, FixedCommand(command), seed=seed, layout=layout, max_steps=steps
    )
    return rollout.path[:, :3]


def motion_agreement(
    policy,
    seeds,
    family: str = "reach",
    directions=tuple(AXES),
    steps: int = 5,
    min_move: float = 0.01,
) -> dict:
    """Share of (start state, direction) runs whose net tool motion follows "move <direction>".

    Returns ``agreement`` and its standard error, per-run ``rows`` and ``paths[(seed, direction)]``.
    """

    rows, paths = [], {}
    for seed in seeds:
        task, layout = sim.sample_task(family, np.random.default_rng(seed))
        env = sim.SteerEnv(task)
        try:
            for d in directions:
                path = _run(env, policy, f"move {d}", steps, seed, layout)
                disp = path[-1] - path[0]
                along = float(disp @ np.asarray(AXES[d], dtype=float))
                cosine = along / max(float(np.linalg.norm(disp)), 1e-9)
                rows.append(
                    {
                        "seed": seed,
                        "direction": d,
                        "along_m": along,
                        "cosine": cosine,
                        "agrees": bool(along >= min_move and cosine >= 0.5),
                    }
                )
                paths[(seed, d)] = path
        finally:
            env.close()
    rate, se = mean_sem([r["agrees"] for r in rows])
    return {"agreement": rate, "agreement_se": se, "rows": rows, "paths": paths}


def point_reaching(
    policy, seeds, family: str = "put", steps: int = 15, tolerance: float = 0.02
) -> dict:
    """Share of runs that end within ``tolerance`` m (xy) of the object at the commanded pixel.

    The object is drawn (per seed) among the task's visible objects. Returns ``reached``
    and its standard error, per-run ``rows`` and ``paths[seed]``.
    """

    rows, paths = [], {}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        task, layout = sim.sample_task(family, rng)
        env = sim.SteerEnv(task)
        try:
            env.reset(seed=seed, options={"layout": layout})
            priv = env.privileged()
            names = priv["object_names"]
            movable = [
                i for i, n in enumerate(names) if n in task.objects and priv["object_visible"][i]
            ]
            if not movable:
                continue
            i = int(rng.choice(movable))
            x, y = (int(v) for v in priv["object_pixels"][i])
            path = _run(env, policy, f"reach for the object at [{x}, {y}]", steps, seed, layout)
            miss = float(np.linalg.norm(path[-1, :2] - env.privileged()["object_pos"][i][:2]))
            rows.append(
                {
                    "seed": seed,
                    "object": names[i],
                    "pixel": [x, y],
                    "miss_m": miss,
                    "reached": miss <= tolerance,
                }
            )
            paths[seed] = path
        finally:
            env.close()
    rate, se = mean_sem([r["reached"] for r in rows])
    return {"reached": rate, "reached_se": se, "rows": rows, "paths": paths}


# ------------------------------------------------------------------ across the task


@dataclass
class PhaseStart:
    """A seeded start state mid-task: the expert's lead-in and what held at its end.

    actions (K, 7): the expert's actions from reset to the phase (replayed before the policy
    takes over); state (7,): the tool's state there; priv: ``env.privileged()`` there; held:
    the task's object is grasped; trace (P, 2) int: pixels of the expert's next steps.
    """

    phase: str
    seed: int
    task: sim.TaskSpec
    layout: sim.Layout
    actions: np.ndarray
    state: np.ndarray
    priv: dict
    held: bool
    trace: np.ndarray


def reach_phase(task, layout, seed: int, phase: str) -> PhaseStart | None:
    """Run the scripted expert (seeded ``[seed, 11]``) on ``task`` from ``layout`` until ``phase``
    holds; None if it does not within `LEAD_IN_STEPS` (or the phase needs a held object and the
    expert holds none)."""
    if phase not in PHASES:
        raise ValueError(f"reach_phase: unknown phase {phase!r}; phases: {PHASES}")
    env = sim.SteerEnv(task, render=False, max_steps=LEAD_IN_STEPS + TRACE_STEPS + 1)
    try:
        env.reset(seed=seed, options={"layout": layout})
        expert = ScriptedExpert(np.random.default_rng([seed, 11]))
        expert.reset(env)
        actions, pending = [], None
        while PHASE_SKILL[phase] is not None:
            pending = expert.act(env)
            if expert.subtask["name"] == PHASE_SKILL[phase]:
                break  # the phase holds: its first action is not taken
            if len(actions) == LEAD_IN_STEPS or expert.done:
                return None
            env.step(pending)
            actions.append(pending)
        priv = {
            k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in env.privileged().items()
        }
        held = bool(priv["grasped"][env.object_names.index(task.objects[0])])
        if phase in ("holding", "above_target") and not held:
            return None
        state, path = env.state(), [priv["tool_pos"]]
        for _ in range(TRACE_STEPS):  # where the expert goes next: the trace check's path
            env.step(pending if pending is not None else expert.act(env))
            pending = None
            path.append(env.privileged()["tool_pos"].copy())
        pixels = to_pixels(env.project(np.array(path)))
    finally:
        env.close()
    keep = pixels[np.unique(np.linspace(0, TRACE_STEPS, TRACE_POINTS).round().astype(int))]
    keep = keep[(keep >= 0).all(1)]
    trace = [p for k, p in enumerate(keep) if k == 0 or (p != keep[k - 1]).any()]
    return PhaseStart(
        phase,
        int(seed),
        task,
        layout,
        np.array(actions, dtype=np.float64).reshape(-1, 7),
        state,
        priv,
        held,
        np.array(trace * 2 if len(trace) == 1 else trace, dtype=np.int64).reshape(-1, 2),
    )


class _Resumed:
    """``env`` whose reset replays a `PhaseStart`'s lead-in: the policy takes over at the phase."""

    def __init__(self, env, start: PhaseStart):
        self.env, self.start = env, start

    def reset(self, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        for action in self.start.actions:
            obs, _, _, _, info = self.env.step(action)
        if not np.allclose(obs["state"], self.start.state, atol=1e-5):
            raise RuntimeError(
                f"the replayed lead-in to {self.start.phase!r} (seed {self.start.seed}) drifted "
                "from the recorded one: the simulation is not deterministic here"
            )
        return obs, info

    def __getattr__(self, name):
        return getattr(self.env, name)


class _TakingOver:
    """``policy`` told, at reset, that the lead-in's last action brought the arm where it is."""

    def __init__(self, policy, start: PhaseStart):
        self.policy = policy
        self.last = start.actions[-1] if len(start.actions) else None

    def reset(self, seed=None) -> None:
        if hasattr(self.policy, "reset"):
            if self.last is None:
                self.policy.reset(seed=seed)
            else:
                self.policy.reset(last_action=self.last, seed=seed)

    def act(self, image, command, state):
        return self.policy.act(image, command, state)


class _Script:
    """A high level saying ``texts``, one per query, then nothing."""

    def __init__(self, texts):
        self.texts = list(texts)

    def reset(self, env) -> None:
        pass

    def command(self, obs, history):
        return self.texts[len(history)] if len(history) < len(self.texts) else None


def _run_from(policy, start: PhaseStart, texts, steps: int, measure, every: int = 0) -> dict:
    """Roll ``policy`` out from ``start`` for ``steps`` steps under ``texts`` (the next one every
    ``every`` steps); ``measure(env, path)`` reads the end state before the env closes."""
    env = sim.SteerEnv(start.task, max_steps=len(start.actions) + steps + 1)
    try:
        high = FixedCommand(texts[0]) if len(texts) == 1 else _Script(texts)
        rollout = run_hierarchical(
            _Resumed(env, start),
            _TakingOver(policy, start),
            high,
            seed=start.seed,
            layout=start.layout,
            query_every=every or steps,
            max_steps=steps,
            parse=getattr(policy, "encode_command", None),
        )
        return {
            "command": " / ".join(texts),
            "refused": rollout.refused,
            **measure(env, rollout.path),
        }
    finally:
        env.close()


def _point(policy, start: PhaseStart) -> dict | None:
    task, names = start.task, start.priv["object_names"]
    i = names.index(task.objects[0])
    focus = {"empty": task.objects[0], "holding": target_instance(task)}.get(
        start.phase, task.objects[1]
    )
    j = names.index(focus)
    pixel = tuple(int(v) for v in start.priv["object_pixels"][j])
    if min(pixel) < 0:
        return None  # out of the picture: nothing to point at
    verb = "move above" if start.held else "reach for"
    spot = start.priv["object_pos"][j, :2]

    def measure(env, path):
        priv = env.privileged()
        end = priv["object_pos"][i, :2] if start.held else priv["tool_pos"][:2]
        miss = float(np.linalg.norm(end - spot))
        return {"passed": miss <= POINT_TOL, "miss_m": miss}

    text = render(Point(verb, object_phrase(focus), pixel))
    return _run_from(policy, start, [text], CHECK_STEPS["point"], measure)


def _motion(policy, start: PhaseStart) -> dict:
    choices = [d for d in AXES if not (start.phase == "low_beside" and d == "down")]
    direction = choices[start.seed % len(choices)]
    axis = np.asarray(AXES[direction], dtype=np.float64)

    def measure(env, path):
        turn = min(MOTION_STEPS, len(path) - 1)
        moved = path[turn, :3] - path[0, :3]
        along = float(moved @ axis)
        cosine = along / max(float(np.linalg.norm(moved)), 1e-9)
        after = float((path[-1, :3] - path[turn, :3]) @ axis)
        follows = along >= MIN_MOVE and cosine >= MOTION_COSINE
        return {
            "passed": bool(follows and after <= STOP_TOL),
            "direction": direction,
            "along_m": along,
            "cosine": cosine,
            "after_stop_m": after,
        }

    texts = [render(Motion((direction,))), render(Motion())]
    return _run_from(policy, start, texts, MOTION_STEPS + STOP_STEPS, measure, MOTION_STEPS)


def _trace(policy, start: PhaseStart) -> dict:
    trace = start.trace + 0.5  # pixel centres, frame coordinates

    def measure(env, path):
        tool = env.project(path[:, :3])  # in the frame, as a trace's pixels are (`to_pixels`)
        tool = np.clip(tool[np.isfinite(tool).all(1)], 0.0, FRAME)
        distance = 0.5 * (_to_polyline(tool, trace).mean() + _to_polyline(trace, tool).mean())
        return {"passed": bool(distance <= TRACE_TOL), "distance_px": float(distance)}

    text = render(Trace(tuple((int(x), int(y)) for x, y in start.trace)))
    return _run_from(policy, start, [text], CHECK_STEPS["trace"], measure)


def _subtask(policy, start: PhaseStart) -> dict:
    task, skill = start.task, NEXT_SKILL[start.phase]
    obj, target = task.objects[0], target_instance(task)
    with_target = skill in ("move", "place")
    phrase = object_phrase(target) if with_target else None
    text = render(Segment(skill, object_phrase(obj), phrase, 0, 1).label())

    def measure(env, path):
        world, priv = env.world_state(), env.privileged()
        i = env.object_names.index(obj)
        done = {
            "reach": lambda: np.linalg.norm(world.tool_pos - world.pos[i]) <= REACH_DIST,
            "grasp": lambda: priv["grasped"][i],
            "move": lambda: is_over(world, obj, target),  # carried there, held or set down
            "place": lambda: is_on(world, obj, target),
        }[skill]()
        return {"passed": bool(done), "skill": skill}

    return _run_from(policy, start, [text], CHECK_STEPS["subtask"], measure)


_CHECKS = {"point": _point, "motion": _motion, "trace": _trace, "subtask": _subtask}


def _to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(N,) distance of each of ``points`` (N, 2) to the polyline through ``line`` (M, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("nmk,mk->nm", points[:, None] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12)
    nearest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - nearest, axis=2).min(1)


def style_steerability(policy, seeds, phases=PHASES, styles=STYLE_CHECKS) -> dict:
    """Per style and start phase, the share of runs that follow the command (module docstring).

    seeds: episode seeds of in-distribution put tasks, one start per seed and phase. Returns
    ``table`` (`style_table`), ``trace_distance_px`` (``{phase: {"mean", "se", "n"}}``),
    ``unreached`` (``{phase: seeds whose expert never got there}``) and the per-run ``rows``.
    """
    for name, given, valid in (("phases", phases, PHASES), ("styles", styles, STYLE_CHECKS)):
        unknown = [g for g in ([given] if isinstance(given, str) else given) if g not in valid]
        if unknown:
            raise ValueError(f"style_steerability: unknown {name} {unknown}; {name}: {valid}")
    phases = [phases] if isinstance(phases, str) else list(phases)
    styles = [styles] if isinstance(styles, str) else list(styles)
    rows, unreached = [], dict.fromkeys(phases, 0)
    for seed in seeds:
        task, layout = sim.sample_task("put", np.random.default_rng(seed))
        for phase in phases:
            start = reach_phase(task, layout, seed, phase)
            if start is None:
                unreached[phase] += 1
                continue
            for style in styles:
                row = _CHECKS[style](policy, start)
                if row is not None:
                    rows.append({"seed": int(seed), "phase": phase, "style": style, **row})
    traces = [r for r in rows if r["style"] == "trace"]
    return {
        "table": style_table(rows, phases, styles),
        "trace_distance_px": {
            p: _cell([r["distance_px"] for r in traces if r["phase"] == p]) for p in phases
        },
        "unreached": unreached,
        "rows": rows,
    }


def _cell(values) -> dict:
    mean, se = mean_sem(values) if values else (None, None)
    return {"mean": mean, "se": se, "n": len(values)}


def style_table(rows: list[dict], phases=PHASES, styles=STYLE_CHECKS) -> dict:
    """``{style: {phase: {"mean", "se", "n"}}}``: the pass rate of ``rows`` per style and phase
    (mean and se None where no run was made)."""
    return {
        s: {
            p: _cell([r["passed"] for r in rows if (r["style"], r["phase"]) == (s, p)])
            for p in phases
        }
        for s in styles
    }


def _order(report: dict) -> tuple[list[str], list[str]]:
    """The report's phases and styles in `PHASES` and `STYLE_CHECKS` order (JSON sorts keys)."""
    return (
        [p for p in PHASES if p in report["unreached"]],
        [s for s in STYLE_CHECKS if s in report["table"]],
    )


def format_style_table(report: dict) -> str:
    """`style_steerability`'s table as text: a row per style, a column per phase, "mean ± se (n)";
    then the trace's mean distance and the seeds whose expert never reached a phase."""
    phases, styles = _order(report)
    cell = lambda c, f: "-" if not c["n"] else f"{c['mean']:{f}} ± {c['se']:{f}} ({c['n']})"  # noqa: E731
    width = 22
    lines = [f"{'pass rate':<{width}}" + "".join(f"{p:>20}" for p in phases)]
    for style, row in ((s, report["table"][s]) for s in styles):
        lines.append(f"{style:<{width}}" + "".join(f"{cell(row[p], '.2f'):>20}" for p in phases))
    trace = report["trace_distance_px"]
    lines.append(
        f"{'trace distance (px)':<{width}}"
        + "".join(f"{cell(trace[p], '.1f'):>20}" for p in phases)
    )
    lines.append(
        f"{'phase not reached':<{width}}" + "".join(f"{report['unreached'][p]:>20}" for p in phases)
    )
    return "\n".join(lines)


def plot_style_table(report: dict, title: str = "steerability by style and start phase", ax=None):
    """`style_steerability`'s table as a heat map (`steerlab.viz.plots.rate_heatmap`)."""
    from steerlab.viz.plots import rate_heatmap

    table = report["table"]
    phases, styles = _order(report)
    get = lambda key: np.array(  # noqa: E731
        [
            [np.nan if table[s][p][key] is None else table[s][p][key] for p in phases]
            for s in styles
        ],
        dtype=float,
    )
    counts = np.array([[table[s][p]["n"] for p in phases] for s in styles], dtype=int)
    return rate_heatmap(get("mean"), get("se"), counts, styles, phases, title=title, ax=ax)
