"""The offline in-context planner: reads the scene, judges the last command from the history, picks
step and style.

It stands in for the paper's in-context VLM without a network, and is deterministic.
Each query it (1) perceives the scene (`steerlab.incontext.perception`: by default it asks the
tiny VLM to point at the objects the task names; ``perception="privileged"`` reads the
simulator's segmentation and true labels instead, `scene_from_env`), (2)
reads the task text into goals (object -> place), (3) judges what the previous command
did by comparing this scene with the one stored at the previous query (progress, no
progress, or undone: a placed object moved off, an object slipped, the wrong one was
grasped), (4) picks the next step (reach, grasp, move, place, or drop a wrong object),
and (5) picks the abstraction: it keeps a style that made progress, and switches
abstraction (subtask -> point -> motion -> combination) for a step where a style made
no progress or undid progress, preferring styles that have worked in this episode.
It writes the paper's five-part reasoning ending in ``COMMAND: ...``; `Decision` records
keep it for the notebook.

Variants (`PLANNER_MODES`): ``full``; ``saycan`` (subtasks only: on failure it can only
reword); ``no-reasoning`` (no judging of the history: the scene-based default style
every time, and no reasoning text). With a ``chooser`` (a `steerlab.affordance.StyleChooser`)
the style is the one it ranks first for the step, among those the phase allows.

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field

from steerlab.commands import Subtask, render
from steerlab.incontext.perception import make_perception
from steerlab.incontext.phrasebook import (
    STYLE_ORDER,
    Dest,
    Step,
    ViewAxes,
    candidates,
    dest_point,
    near,
)
from steerlab.incontext.scene_parse import HOLD_OPENING, Scene
from steerlab.sim.catalog import get_spec

PLANNER_MODES = ("full", "saycan", "no-reasoning")
PROGRESS_CM = 1.5  # cm closer that count as progress within a step
PLACE_REACH = 0.045  # m: a held object this close (sideways) to its place is over it
_RANK = {"drop": -1, "reach": 0, "grasp": 1, "move": 2, "place": 3}
_ONLY = re.compile(
    r"^(?:make|leave) (?:only )?the (?P<obj>.+?) (?:the only object )?on the (?P<dest>.+)$"
)
_SORT = re.compile(r"^sort the food and the toys into the (?P<a>.+) and the (?P<b>.+)$")
_STACK_ALL = re.compile(r"^stack the blocks on the (?P<dest>.+)$")
_NEAR = re.compile(r"^move the (?P<obj>.+?) to the (?P<side>left|right) of the (?P<dest>.+)$")
_PUT = re.compile(
    r"^(?:put|place|move|stack) the (?P<obj>.+?) (?:on|in|into|onto|to) the "
    r"(?:(?P<side>left|right) )?(?P<dest>.+)$"
)


@dataclass(frozen=True)
class Goal:
    """Put the object ``obj`` (a visible label) at ``dest``."""

    obj: str
    dest: Dest

    def text(self) -> str:
        where = (
            f"beside the {self.dest.label}" if self.dest.beside else f"on the {self.dest.phrase()}"
        )
        return f"the {self.obj} {where}"


@dataclass
class Decision:
    """One query of the planner: what it saw, how it judged the last command, what it chose and
    why."""

    query: int
    scene: Scene
    goals: list[Goal]
    satisfied: frozenset[int]
    goal: int | None  # index of the goal worked on (None: all done / task not understood)
    phase: str
    metric: float  # cm still to go within the step
    judgement: str  # "progress" | "no progress" | "undone" | "" (first query, or not judged)
    why: str  # what the judgement is based on
    style: str
    command: str
    candidates: dict = field(default_factory=dict)
    reasoning: str = ""


def is_graspable(label: str) -> bool:
    """World knowledge: a catalogue object (not a plate, bowl, pot or towel)."""
    try:
        return get_spec(label.replace(" ", "_")).role == "object"
    except ValueError:
        return False


def is_food(label: str) -> bool:
    try:
        return get_spec(label.replace(" ", "_")).category == "food"
    except ValueError:
        return False


def _held(scene: Scene):
    """The graspable object in the gripper, if any (fingers pressed on a towel hold nothing)."""
    held = scene.by_index(scene.holding) if scene.holding is not None else None
    return held if held is not None and is_graspable(held.label) else None


class InContextPlanner:
    """The offline in-context high level (see the module docstring); ``mode`` is one of
    `PLANNER_MODES`; ``chooser`` picks the style (None: the planner's own rules);
    ``perception``: a spec of `make_perception` (``"vlm"``, ``"vlm=<checkpoint>"``,
    ``"privileged"``) or a perception object (``reset(env)``, ``scene(obs)``, ``stats``)."""

    def __init__(self, mode: str = "full", seed: int = 0, chooser=None, perception="vlm"):
        if mode not in PLANNER_MODES:
            raise ValueError(
                f"InContextPlanner: unknown mode {mode!r}; modes: {', '.join(PLANNER_MODES)}"
            )
        self.mode, self.chooser = mode, chooser
        self.perception = make_perception(perception) if isinstance(perception, str) else perception
        self.seed = seed  # the planner is deterministic; kept for the factory's signature
        self.trace: list[Decision] = []

    @property
    def stats(self) -> dict[str, int]:
        """The perception's counts this episode (the VLM's questions and unparsed answers)."""
        return dict(self.perception.stats)

    def reset(self, env) -> None:
        self._env = env
        self.perception.reset(env)
        self.task = env.task.instruction
        self._axes = ViewAxes(env)
        self._plan: list[Goal] | None = None
        self._seen: dict[int, object] = {}  # body index -> where it was last seen
        self._failed: dict[tuple, list[str]] = {}
        self._score = {s: 0 for s in STYLE_ORDER}
        self.trace = []

    # ---------------------------------------------------------------- one query
    def command(self, obs: dict, history: list) -> str:
        scene = self._remember(self.perception.scene(obs))
        goals = self._goals(scene)
        if goals is None:  # a task the planner cannot read: say the task itself
            return self._decide(
                scene, [], frozenset(), None, "task", 0.0, {"task": self.task}, "task", "", ""
            )
        sat = frozenset(i for i, g in enumerate(goals) if self._satisfied(g, scene))
        todo = [i for i in range(len(goals)) if i not in sat]
        if not todo:
            retreat = render(Subtask("retreat"))
            return self._decide(
                scene, goals, sat, None, "retreat", 0.0, {"subtask": retreat}, "subtask", "", ""
            )
        gi = todo[0]
        if scene.find(goals[gi].obj) is None:  # never seen: the name alone is all there is
            return self._decide(
                scene, goals, sat, None, "task", 0.0, {"task": self.task}, "task", "", ""
            )
        step, metric = self._step(goals[gi], scene)
        judged = self.mode != "no-reasoning" and self.trace
        judgement, why = self._judge(scene, goals, sat, gi, step, metric) if judged else ("", "")
        self._learn(judgement)
        key = (goals[gi], step.phase)
        form = len(self._failed.get(key, [])) if self.mode == "saycan" else 0
        cands = candidates(step, scene, self._axes, subtask_form=form)
        if self.mode == "saycan":
            cands = {"subtask": cands["subtask"]}
        style = self._style(key, cands, scene, step, judgement)
        return self._decide(scene, goals, sat, gi, step.phase, metric, cands, style, judgement, why)

    # ---------------------------------------------------------------- perception and plan
    def _remember(self, scene: Scene) -> Scene:
        """Objects hidden now (behind the arm) keep their last seen place, as a VLM remembers the
        history images.

        An object held at the last query and hidden now, with the fingers still stopped, is still
        held.
        """
        visible = {o.index for o in scene.objects}
        for o in scene.objects:
            self._seen[o.index] = o
        hidden = tuple(o for index, o in sorted(self._seen.items()) if index not in visible)
        if not hidden:
            return scene
        holding = scene.holding
        prev = self.trace[-1].scene if self.trace else None
        if (
            holding is None
            and prev is not None
            and prev.holding is not None
            and scene.opening is not None
            and HOLD_OPENING[0] < scene.opening < HOLD_OPENING[1]
            and any(o.index == prev.holding for o in hidden)
        ):
            holding = prev.holding
        return dataclasses.replace(scene, objects=scene.objects + hidden, holding=holding)

    def _goals(self, scene: Scene) -> list[Goal] | None:
        """The task's goals, read from its text and (first query) the scene; None if the text is not
        understood."""
        if self._plan is None:
            self._plan = self._read_task(scene)
        if self._plan is None:
            return None
        goals = list(self._plan)
        m = _ONLY.match(self.task)
        if m:  # anything else that lands on the target must leave too
            dest = goals[-1].dest
            target = scene.find(dest.label)
            extra = [
                o.label
                for o in scene.objects
                if target is not None
                and is_graspable(o.label)
                and o.label != m["obj"]
                and target.contains(o.point)
                and all(g.obj != o.label for g in goals)
            ]
            goals[-1:-1] = [
                Goal(x, Dest(dest.label, beside=self._free_side(scene, dest.label))) for x in extra
            ]
        return goals

    def _read_task(self, scene: Scene) -> list[Goal] | None:
        graspable = [o for o in scene.objects if is_graspable(o.label)]
        if m := _ONLY.match(self.task):
            target = scene.find(m["dest"])
            if target is None:
                return None
            side = self._free_side(scene, m["dest"])
            others = [
                o.label for o in graspable if o.label != m["obj"] and target.contains(o.point)
            ]
            return [Goal(x, Dest(m["dest"], beside=side)) for x in others] + [
                Goal(m["obj"], Dest(m["dest"]))
            ]
        if m := _SORT.match(self.task):
            return [Goal(o.label, Dest(m["a"] if is_food(o.label) else m["b"])) for o in graspable]
        if m := _STACK_ALL.match(self.task):
            blocks = sorted(
                (o for o in graspable if o.label.endswith("block")), key=lambda o: -o.area
            )
            if len(blocks) < 2:
                return None
            return [
                Goal(blocks[0].label, Dest(m["dest"])),
                Goal(blocks[1].label, Dest(blocks[0].label)),
            ]
        if m := _NEAR.match(self.task):
            return [Goal(m["obj"], Dest(m["dest"], beside=m["side"]))]
        if m := _PUT.match(self.task):
            return [Goal(m["obj"], Dest(m["dest"], side=m["side"]))]
        return None

    @staticmethod
    def _free_side(scene: Scene, label: str) -> str:
        """Set things down on the side of ``label`` with more room in the image."""
        target = scene.find(label)
        return "left" if target is not None and target.point[0] > 128 else "right"

    @staticmethod
    def _satisfied(goal: Goal, scene: Scene) -> bool:
        obj, dest = scene.find(goal.obj), scene.find(goal.dest.label, goal.dest.side)
        if obj is None or dest is None or _held(scene) == obj:
            return False
        if goal.dest.beside:  # off it, on the named side ("left" is image-left, as the robot's +y)
            side = (
                obj.point[0] < dest.point[0]
                if goal.dest.beside == "left"
                else obj.point[0] > dest.point[0]
            )
            return side and not dest.contains(obj.point, margin=4)
        return dest.contains(obj.point, margin=3 if is_graspable(goal.dest.label) else -2)

    def _step(self, goal: Goal, scene: Scene) -> tuple[Step, float]:
        """The phase the goal is in, and the centimetres still to go within it."""
        obj = scene.find(goal.obj)
        held = _held(scene)
        if held is not None and held.label != goal.obj:
            return Step("drop", held.label), 0.0
        if scene.gripper is None:  # out of view: nothing to measure
            return Step("reach", goal.obj, goal.dest), float("inf")
        if held is not None:
            p = dest_point(goal.dest, scene)
            phase = "place" if near(scene, p, self._axes, PLACE_REACH) else "move"
            return Step(phase, goal.obj, goal.dest), 100 * self._axes.distance(
                scene, p, horizontal=True
            )
        phase = "grasp" if near(scene, obj.point, self._axes) else "reach"
        return Step(phase, goal.obj, goal.dest), 100 * self._axes.distance(scene, obj.point)

    # ---------------------------------------------------------------- history
    def _judge(self, scene, goals, sat, gi, step, metric) -> tuple[str, str]:
        """Compare with the previous query: progress, no progress, or undone (and why)."""
        prev = self.trace[-1]
        done_before = {prev.goals[i] for i in prev.satisfied}
        done_now = {goals[i] for i in sat}
        lost = [g for g in goals if g in done_before and g not in done_now]
        if lost:
            return "undone", f"{lost[0].text()} is no longer true"
        same = prev.goal is not None and prev.goals[prev.goal] == goals[gi]
        held_before, held_now = _held(prev.scene), _held(scene)
        if (
            same
            and held_before is not None
            and held_before.label == goals[gi].obj
            and held_now is None
        ):
            return "undone", f"the {held_before.label} slipped out of the gripper"
        if step.phase == "drop" and (held_before is None or held_before.label != held_now.label):
            return (
                "undone",
                f"the gripper picked up the {held_now.label} instead of the {goals[gi].obj}",
            )
        gained = [g for g in goals if g in done_now and g not in done_before]
        if gained:
            return "progress", f"{gained[0].text()} now"
        if same and _RANK[step.phase] > _RANK[prev.phase]:
            return "progress", f"the {step.obj} moved on from {prev.phase} to {step.phase}"
        if scene.gripper is None:
            return "no progress", "the gripper is out of view"
        if same and prev.phase == step.phase and metric < prev.metric - PROGRESS_CM:
            gain = (
                "is back in view"
                if prev.metric == float("inf")
                else f"got {prev.metric - metric:.0f} cm closer"
            )
            return "progress", f"the gripper {gain}"
        return (
            "no progress",
            f"the {step.phase} step did not get visibly closer ({metric:.0f} cm to go)",
        )

    def _learn(self, judgement: str) -> None:
        """Credit or blame the previous command's style (and remember where it failed)."""
        prev = self.trace[-1] if self.trace else None
        if (
            prev is None
            or prev.goal is None
            or judgement not in ("progress", "no progress", "undone")
        ):
            return
        self._score[prev.style] = self._score.get(prev.style, 0) + (
            1 if judgement == "progress" else -1
        )
        if judgement != "progress":
            self._failed.setdefault((prev.goals[prev.goal], prev.phase), []).append(prev.style)

    def _style(self, key, cands, scene: Scene, step: Step, judgement: str) -> str:
        """Keep a style that made progress; after a failure switch to an untried one, preferring
        styles that worked."""
        allowed = [s for s in STYLE_ORDER if s in cands]
        if self.chooser is not None:
            last = self.trace[-1].style if self.trace else None
            return self.chooser.rank_for(
                self._env, step.phase, step.obj, len(self._failed.get(key, [])), last, allowed
            )[0]
        default = self._default_style(allowed, scene, step)
        if self.mode == "no-reasoning" or not self.trace:
            return default
        prev = self.trace[-1]
        prev_key = (prev.goals[prev.goal], prev.phase) if prev.goal is not None else None
        if judgement == "progress" and prev_key == key and prev.style in allowed:
            return prev.style
        failed = self._failed.get(key, [])
        ranked = sorted(
            allowed, key=lambda s: (-self._score.get(s, 0), s != default, STYLE_ORDER.index(s))
        )
        fresh = [s for s in ranked if s not in failed]
        if fresh:
            return fresh[0]
        counts = {
            s: failed.count(s) for s in ranked
        }  # every style failed here: the least-failed, not the last
        return min(
            (s for s in ranked if s != failed[-1] or len(ranked) == 1), key=lambda s: counts[s]
        )

    @staticmethod
    def _default_style(allowed, scene: Scene, step: Step) -> str:
        """Without history: a point when look-alikes make a name ambiguous, else a subtask."""
        labels = [o.label for o in scene.objects]
        twins = labels.count(step.obj) > 1 or (
            step.dest is not None and labels.count(step.dest.label) > 1
        )
        return "point" if twins and "point" in allowed else allowed[0]

    # ---------------------------------------------------------------- output
    def _decide(self, scene, goals, sat, gi, phase, metric, cands, style, judgement, why) -> str:
        command = cands[style]
        d = Decision(
            len(self.trace),
            scene,
            goals,
            sat,
            gi,
            phase,
            metric,
            judgement,
            why,
            style,
            command,
            cands,
        )
        d.reasoning = self._reasoning(d)
        self.trace.append(d)
        return command

    def _reasoning(self, d: Decision) -> str:
        if self.mode == "no-reasoning":
            return f"COMMAND: {d.command}"
        prev = self.trace[-1] if self.trace else None
        history = (
            "no commands yet."
            if prev is None
            else (
                f"'{prev.command}' ({prev.style}): {d.judgement or 'not judged'}, "
                f"{d.why or 'nothing to compare'}."
            )
        )
        if d.goal is None:
            nxt = (
                "the task is done: move away."
                if d.goals
                else "I cannot split this task into steps: give the task itself."
            )
        else:
            verb = {"reach": "reach for", "place": "put down", "drop": "let go of"}.get(
                d.phase, d.phase
            )
            what = d.goals[d.goal].obj if d.phase != "drop" else "wrong object"
            nxt = (
                f"{verb} the {what}, for {d.goals[d.goal].text()} (goal {d.goal + 1} of "
                f"{len(d.goals)})."
            )
        cands = " | ".join(f"{s}: {c}" for s, c in d.candidates.items())
        failed = self._failed.get((d.goals[d.goal], d.phase), []) if d.goal is not None else []
        if prev is not None and d.judgement == "progress" and d.style == prev.style:
            because = "it made progress last time; keep going the same way"
        elif self.chooser is not None:
            because = "the learned style chooser rates it best in this situation"
        elif failed:
            because = (
                f"{', '.join(sorted(set(failed)))} made no progress at this step; change "
                "the abstraction"
            )
        elif d.style == "point":
            because = "a point removes the ambiguity between look-alike objects"
        else:
            because = f"{d.style} commands are the most dependable choice here"
        if self.mode == "saycan" and failed:
            because = (
                f"this subtask failed {len(failed)} time(s); only subtasks are available, "
                "so reword it"
            )
        return (
            f"1. Scene: {d.scene.describe()}.\n2. History: {history}\n3. Next step: {nxt}\n"
            f"4. Candidates: {cands}\n5. Choice: {d.style}, because {because}.\nCOMMAND: "
            f"{d.command}"
        )


def build_planner(arg: str, seed: int):
    """``incontext:offline|saycan|no-reasoning[:<perception>]`` (offline planners; perception
    ``vlm``, the default, ``vlm=<checkpoint>`` or ``privileged``) or
    ``incontext:vlm[-saycan|-no-reasoning]`` (a real VLM through `VLMClient`)."""
    arg, _, perception = arg.partition(":")
    offline = {
        "": "full",
        "offline": "full",
        "full": "full",
        "saycan": "saycan",
        "no-reasoning": "no-reasoning",
    }
    vlm = {"vlm": "full", "vlm-saycan": "saycan", "vlm-no-reasoning": "no_reasoning"}
    if arg in offline:
        return InContextPlanner(offline[arg], seed=seed, perception=perception or "vlm")
    if arg in vlm and perception:
        raise ValueError(
            f"in-context planner {arg!r} reads the camera image itself: it takes no perception "
            f"({perception!r})"
        )
    if arg in vlm:
        from steerlab.incontext.vlm_planner import VLMPlanner

        return VLMPlanner.from_env(mode=vlm[arg], seed=seed)
    raise ValueError(
        f"unknown in-context planner {arg!r}; known: {', '.join([*list(offline)[1:], *vlm])}"
    )
