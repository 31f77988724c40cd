"""The scripted oracle: a high level that reads the sim's truth, says the next subtask in a style.

It stands in for the paper's human operator (§"Diverse Steering Commands"). At each
query it reads ``env.privileged()`` to find the current subtask (reach, grasp, lift,
move, place, release, retreat) of the expert's plan, lays out the expert's path from the
current state onward (same waypoints, heights and speeds as `steerlab.expert`), turns
that look-ahead into the features the labeller extracts from a demonstration, and draws
its command from `steerlab.commands.segment_pool`: the very generator, templates, trace
lengths and motion thresholds that made the training pools. It speaks only when
something changed: a new subtask, or no progress since its last command. At most one
command per ``min_gap`` steps (10 = 2 s, the paper's rule).

Styles: ``any`` chooses per situation much as the paper reports people did (points for
held-out objects, traces for unusual heights, subtasks for familiar parts, something more
specific when the policy stalls), but points, not motions, at the one of two look-alike
targets: our policy reads a point's pixel as its target keypoint and follows a motion while
holding poorly (evaluate notes (o2)); ``task`` says the
instruction once; ``subtask``, ``motion``, ``trace``, ``point``, ``combination`` restrict
it to one grammar style; ``trace_point`` is the paper's "trace/point" bar. With a
``chooser`` (a `steerlab.affordance.StyleChooser`), ``any`` asks it to rank the styles
for what a high level can see instead of following the hand-written rules.

Taught in notebook 04_steering_by_hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from steerlab.commands import EpisodeFeatures, Segment, motion_labels, segment_pool
from steerlab.commands.features import object_phrase
from steerlab.expert import MIN_TOOL_Z, ScriptedExpert, Subgoal, plan
from steerlab.sim import HELD_OUT_NAMES, evaluate, to_pixels
from steerlab.sim.tasks import is_near, is_on

ORACLE_STYLES = ("any", "task", "subtask", "motion", "trace", "point", "trace_point", "combination")
SKILL_ORDER = ("reach", "grasp", "lift", "move", "place", "release", "retreat")
GRASP_TOL = 0.015  # m: tool this close (xy and z) to the grasp point counts as "at the object"
OVER_TOL = 0.025  # m: held object this close (xy) to its destination counts as "above it"
PLACED_GAP = 0.015  # m: held object's bottom this close above the surface: time to release
RETREAT_RISE = 0.02  # m: tool this far above the released object's top: the oracle falls silent
MIN_PROGRESS = 0.01  # m of path the policy must cover between queries, else it is "stalled"
CLOSED = 0.5  # gripper state below this is closed


@dataclass(frozen=True)
class Phase:
    """The current subtask: ``skill`` on scene body ``obj`` toward ``target`` (scene names)."""

    skill: str
    obj: str
    target: str | None = None
    side: str | None = None


def _choose(rng: np.random.Generator, items: list):
    return items[int(rng.integers(len(items)))]


class Oracle:
    """A `HighLevel` with full knowledge of the sim; see the module docstring for ``style``.

    seed: fixes every draw (wording, paraphrase, expert style); same seed, same commands.
    min_gap: fewest control steps between two commands (10 = 2 s at 5 Hz).
    chooser: ranks the styles for ``any`` (None: the hand-written rules).
    ``gave_up``: its latest decision had something to say and no words for it in its styles
    (a point-only oracle whose object is out of view, say).
    """

    def __init__(self, style: str = "any", seed: int = 0, min_gap: int = 10, chooser=None):
        style = "trace_point" if style == "trace/point" else style
        if style not in ORACLE_STYLES:
            raise ValueError(f"Oracle: unknown style {style!r}; styles: {ORACLE_STYLES}")
        if int(min_gap) < 1:
            raise ValueError(f"Oracle: min_gap must be >= 1 step, got {min_gap}")
        self.style, self.seed, self.min_gap, self.chooser = style, int(seed), int(min_gap), chooser
        self.log: list[dict] = []
        self.gave_up = False

    # ------------------------------------------------------------------ HighLevel
    def reset(self, env) -> None:
        """Start an episode in ``env`` (just reset): fresh draws, this seed's expert style."""
        self.env = env
        self._rng = np.random.default_rng([self.seed, 7])
        self._expert = ScriptedExpert(np.random.default_rng([self.seed, 11]))
        self._expert.reset(env)
        self._spots: dict[Subgoal, tuple] = {}
        self._last: dict | None = None
        self._focus: Phase | None = None  # the retreat phase of the subgoal worked on last
        self._rest_bottom = env.privileged()["object_bottom"].copy()
        self._stalls = 0
        self.log = []
        self.gave_up = False

    def command(self, obs: dict, history) -> str | None:
        """The next command, or None to keep the current one (nothing changed, or too soon)."""
        env = self.env
        step = env.steps
        if self._last is not None and step - self._last["step"] < self.min_gap:
            return None
        if self.style == "task":
            return None if self._last else self._say(step, None, "task", env.task.instruction, 0.0)
        phase, subgoal = self.phase()
        if phase is None:
            return None
        self.gave_up = False
        states, ends = self.look_ahead(phase, subgoal, obs["state"])
        remaining = float(np.linalg.norm(np.diff(states[: ends[0] + 1, :3], axis=0), axis=1).sum())
        if self._last is not None and self._last["phase"] == phase:
            if self._last["remaining"] - remaining >= MIN_PROGRESS:
                self._last["remaining"] = remaining
                return None  # same subtask and the policy is getting on with it
            self._stalls += 1
        else:
            self._stalls = 0
        pool = self._pool(phase, states, ends)
        for style in self._styles(phase):
            texts = [t for t, s in pool if s == style]
            if texts:
                text = _choose(self._rng, texts)
                if self._last is not None and text == self._last["text"]:
                    texts = [
                        t for t in texts if t != text
                    ] or texts  # a stalled policy hears other words
                    text = _choose(self._rng, texts)
                return self._say(step, phase, style, text, remaining)
        self.gave_up = True
        return None

    # ------------------------------------------------------------------ what happens now
    def phase(self) -> tuple[Phase | None, Subgoal | None]:
        """The subtask the expert would be in from the current sim state, and its subgoal.

        ``(None, None)``: nothing left to say (the goal holds and the gripper has withdrawn).
        """
        env = self.env
        world = env.world_state()
        priv = env.privileged()
        todo = [sg for sg in plan(env.task, world) if not self._met(sg, world)]
        if not todo:
            return self._after(priv), None
        sg = todo[0]
        i = env.object_names.index(sg.obj)
        near = sg.dest[0] == "near"
        mk = lambda skill: Phase(
            skill,
            sg.obj,
            sg.target if sg.target != "table" else None,  # noqa: E731
            sg.dest[2] if near and skill in ("move", "place", "release", "retreat") else None,
        )
        self._focus = mk("retreat")
        if sg.dest[0] == "reach":
            return mk("reach"), sg
        tool, closed = priv["tool_pos"], env.state()[6] < CLOSED
        if not priv["grasped"][i]:
            grasp = self._grasp_point(i)
            at = (
                np.linalg.norm(tool[:2] - grasp[:2]) < GRASP_TOL
                and abs(tool[2] - grasp[2]) < GRASP_TOL
            )
            tried = closed and self._last is not None and self._last["phase"] == mk("grasp")
            if at:  # at the object: close; closed there without a grasp: open and try again
                return mk("release" if tried else "grasp"), sg
            return mk("reach"), sg
        spot, surface = self._spot(sg)
        if np.linalg.norm(priv["object_pos"][i, :2] - spot) > self._over_tol(sg):
            lifted = priv["object_bottom"][i] > self._rest_bottom[i] + 0.03
            return mk("move" if lifted else "lift"), sg
        return mk("place" if priv["object_bottom"][i] - surface > PLACED_GAP else "release"), sg

    def _after(self, priv) -> Phase | None:
        """Once the goal holds: release what is still held, retreat a little, then silence."""
        env = self.env
        last = self._focus
        if env.task.family == "reach" or last is None:
            return None
        i = env.object_names.index(last.obj)
        if priv["grasped"][i]:
            return Phase("release", last.obj, last.target, last.side)
        top = priv["object_bottom"][i] + 2 * env.instances[i].spec.half_extents[2]
        return last if priv["tool_pos"][2] < top + RETREAT_RISE else None

    def _over_tol(self, sg: Subgoal) -> float:
        """How close (m, xy) to its spot a held object must be to count as above it: half the
        target's footprint for "on" (anywhere well over it will do), else `OVER_TOL`."""
        if sg.dest[0] != "on":
            return OVER_TOL
        _, size = self.env.instances[self.env.object_names.index(sg.dest[1])].spec.footprint
        return max(OVER_TOL, 0.5 * min(size))

    def _met(self, sg: Subgoal, world) -> bool:
        """Whether ``sg`` is done in ``world`` (a `WorldState`)."""
        if sg.dest[0] == "on":
            return is_on(world, sg.obj, sg.dest[1])
        i = world.index(sg.obj)
        if sg.dest[0] == "near":  # beside the target *and* set down, not carried past it
            return (
                is_near(world, sg.obj, sg.dest[1], sg.dest[2])
                and world.bottom[i] < self._rest_bottom[i] + PLACED_GAP
            )
        return sg.dest[0] == "reach" and evaluate(self.env.task, world)["success"]

    # ------------------------------------------------------------------ what comes next
    def _grasp_point(self, i: int) -> np.ndarray:
        """Where the expert closes the fingers on body ``i`` (m, base frame)."""
        priv = self.env.privileged()
        w, x, y, z = (float(v) for v in priv["object_quat"][i])
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        p = priv["object_pos"][i] + rot @ np.asarray(self.env.instances[i].spec.grasp_point)
        if self.env.task.family == "reach":  # just above the centre, the point the predicate reads
            return np.array(
                [*priv["object_pos"][i, :2], max(priv["object_pos"][i, 2], MIN_TOOL_Z) + 0.014]
            )
        return np.array([p[0], p[1], max(p[2] + self._expert.style["grasp_dz"], MIN_TOOL_Z)])

    def _spot(self, sg: Subgoal) -> tuple[np.ndarray, float]:
        """Where the held object's centre goes (xy) and the supporting surface's height (m).

        The expert's choice is drawn once per subgoal and kept relative to the target, so a
        target that gets pushed takes the spot along.
        """
        env = self.env
        priv = env.privileged()
        anchor = (
            priv["object_pos"][env.object_names.index(sg.dest[1])]
            if sg.dest[0] in ("on", "near")
            else np.zeros(3)
        )
        if sg not in self._spots:
            spot, surface = self._expert.destination(env, sg)
            self._spots[sg] = (np.asarray(spot[:2]) - anchor[:2], surface - anchor[2])
        dxy, dz = self._spots[sg]
        return anchor[:2] + dxy, float(anchor[2] + dz)

    def look_ahead(self, phase: Phase, sg: Subgoal | None, state) -> tuple[np.ndarray, list[int]]:
        """The expert's path from ``state`` to the end of the subgoal: ``(T+1, 7)`` states and
        the index where each remaining subtask ends (``ends[0]``: the current one), ``T >= 1``."""
        env, style = self.env, self._expert.style
        priv = env.privileged()
        i = env.object_names.index(phase.obj)
        tool = np.asarray(state, dtype=np.float64).copy()
        grasp = self._grasp_point(i)
        held = bool(priv["grasped"][i])
        offset = priv["tool_pos"] - priv["object_pos"][i] if held else grasp - priv["object_pos"][i]
        hang = (priv["tool_pos"][2] if held else grasp[2]) - priv["object_bottom"][i]
        carry = (
            self._expert.carry_height(env, phase.obj)
            if held
            else max(style["carry"], grasp[2] + 0.05)
        )
        legs: dict[str, list] = {}
        legs["reach"] = (
            [(*grasp[:2] + style["approach"], grasp[2] + style["hover"])]
            if np.linalg.norm(tool[:2] - grasp[:2]) > GRASP_TOL
            else []
        ) + [tuple(grasp)]
        if sg is not None and sg.dest[0] in ("on", "near", "table"):
            spot, surface = self._spot(sg)
            above = (spot[0] + offset[0], spot[1] + offset[1])
            down = max(surface + style["clearance"] + hang, MIN_TOOL_Z)
            legs.update(lift=[("here", carry)], move=[(*above, carry)], place=[(*above, down)])
        speeds = {
            "reach": style["speed"],
            "lift": style["fine"] * 1.5,
            "move": style["speed"],
            "place": style["fine"],
            "retreat": style["speed"],
        }
        skills = SKILL_ORDER[SKILL_ORDER.index(phase.skill) :]
        if env.task.family == "reach":
            skills = ["reach"]
        path, ends = [tool.copy()], []
        for skill in skills:
            start = len(path)
            if skill in ("grasp", "release"):
                grip = 0.0 if skill == "grasp" else 1.0
                for _ in range(style["close_steps"] if skill == "grasp" else 2):
                    tool[6] = grip
                    path.append(tool.copy())
            else:
                if skill in ("reach", "retreat"):
                    tool[6] = 1.0
                if skill == "retreat":
                    waypoints = [(tool[0], tool[1], tool[2] + 0.06)]
                else:
                    waypoints = [
                        (tool[0], tool[1], w[1]) if w[0] == "here" else w
                        for w in legs.get(skill, [])
                    ]
                for w in waypoints:
                    path += _travel(tool, np.asarray(w, dtype=np.float64), speeds[skill])
            if len(path) == start:  # already there: one still step keeps the segment non-empty
                path.append(tool.copy())
            ends.append(len(path) - 1)
        return np.array(path), ends

    def _pool(self, phase: Phase, states: np.ndarray, ends: list[int]) -> list[tuple[str, str]]:
        """The training pool `segment_pool` builds for a demo that would go on like ``states``."""
        env = self.env
        priv = env.privileged()
        T = len(states) - 1
        phrases = [object_phrase(n) for n in env.object_names]
        rep = lambda a: np.repeat(np.asarray(a)[None], T + 1, axis=0)  # noqa: E731
        features = EpisodeFeatures(
            name="oracle",
            instruction=env.task.instruction,
            objects=phrases,
            object_pixels=rep(priv["object_pixels"]),
            object_boxes=rep(priv["object_boxes"]),
            object_visible=rep(priv["object_visible"]),
            object_pos=rep(priv["object_pos"]),
            gripper_pixels=to_pixels(env.project(states[:, :3])),
            states=states.astype(np.float32),
            motions=motion_labels(states),
            segments=[],
        )
        phrase = lambda n: object_phrase(n) if n else None  # noqa: E731
        seg = Segment(phase.skill, phrase(phase.obj), phrase(phase.target), 0, ends[0], phase.side)
        return segment_pool(features, seg, env.task.to_dict(), self._rng)

    # ------------------------------------------------------------------ how to say it
    def _styles(self, phase: Phase) -> tuple[str, ...]:
        """Grammar styles to try, best first, for this situation and this oracle's restriction."""
        skill, split = phase.skill, self.env.task.split
        if self.style == "trace_point":  # a point for wherever it names a keypoint to go to
            traced = skill in ("lift", "retreat") or (split == "motion" and skill == "place")
            return ("trace", "point") if traced else ("point", "trace")
        if self.style != "any":
            return (self.style,)
        if self.chooser is not None:
            last = self.log[-1]["style"] if self.log else None
            return tuple(self.chooser.rank_for(self.env, skill, phase.obj, self._stalls, last))
        novel = phase.obj in HELD_OUT_NAMES
        if novel and skill in ("reach", "grasp", "move", "place"):
            prefs = (
                "point",
                "combination",
                "trace",
                "motion",
            )  # the name means nothing to the policy
        elif novel and skill in ("lift", "release"):
            prefs = ("motion", "point", "trace")
        elif split == "spatial" and skill in ("move", "place"):
            prefs = ("point", "combination", "motion", "trace")  # which look-alike: point at it
        elif split == "motion" and skill in ("lift", "move", "place"):
            prefs = ("trace", "combination", "point", "motion")  # an unusual height: draw the path
        else:
            prefs = (
                "subtask",
                "point",
                "combination",
                "trace",
                "motion",
            )  # familiar: name the skill
        k = min(self._stalls, len(prefs) - 1)  # a stalled policy gets a more specific style
        return prefs[k:] + prefs[:k]

    def _say(self, step: int, phase: Phase | None, style: str, text: str, remaining: float) -> str:
        self._last = {"step": step, "phase": phase, "text": text, "remaining": remaining}
        self.log.append(
            {
                "step": step,
                "skill": phase.skill if phase else None,
                "style": style,
                "text": text,
                "stalls": self._stalls,
            }
        )
        return text


def _travel(
    tool: np.ndarray, goal: np.ndarray, speed: float, max_steps: int = 40
) -> list[np.ndarray]:
    """States stepping ``tool`` (7,) toward ``goal`` (3,) at ``speed`` m a step (in place)."""
    out = []
    for _ in range(max_steps):
        err = goal - tool[:3]
        norm = float(np.linalg.norm(err))
        if norm < 0.002:
            break
        tool[:3] += err * min(1.0, speed / norm)
        out.append(tool.copy())
    return out


def build_oracle(arg: str, seed: int) -> Oracle:
    """``oracle[:<style>]``: the scripted oracle, any style unless one is named."""
    return Oracle(style=arg or "any", seed=seed)
