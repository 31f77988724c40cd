"""The scripted expert: waypoint pick-and-place demonstrations with human-like variation.

`ScriptedExpert` reads the env's privileged truth (it is the expert) and emits Bridge
7-D actions one step at a time. Each task becomes a plan of pick-place subgoals; each
subgoal runs through the subtasks ``reach`` -> ``grasp`` -> ``lift`` -> ``move`` ->
``place`` -> ``release`` -> ``retreat`` (``reach`` alone for the reach family); travel is
level, descents are vertical, the hand turns only for objects too long to take at any
yaw, and the release opens the hand while rising. Per episode it
samples speeds, hover and carry heights, grasp-height and approach offsets, placement
jitter, action noise and pauses, so demos differ as human ones do. A failed grasp is
retried; a goal still unmet after the plan is re-planned once or twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from steerlab.conventions import ACTION_HIGH, ACTION_LOW, GRIPPER_CLOSED, GRIPPER_OPEN
from steerlab.sim.kinematics import GAP_RANGE
from steerlab.sim.scene import WORKSPACE_X, WORKSPACE_Y, footprint_box, place_on_table
from steerlab.sim.tasks import FOOD, evaluate, is_on, target_instance

SUBTASKS = ("reach", "grasp", "lift", "move", "place", "release", "retreat")
MIN_TOOL_Z = 0.014  # m: keeps the fingertips just above the table
MAX_PHASE_STEPS = 40  # a waypoint not reached in this many steps is given up
RELEASE_RISE = 0.01  # m the tool rises during the step that opens the gripper
COMPACT_CLEARANCE = (
    0.01  # m between open fingers and neighbours that lets a compact object be grasped unturned
)


@dataclass(frozen=True)
class Subgoal:
    """Move ``obj`` to ``dest``: ("on", target) | ("near", target, side) | ("table",) |
    ("reach",)."""

    obj: str
    dest: tuple

    @property
    def target(self) -> str | None:
        if self.dest[0] in ("on", "near"):
            return self.dest[1]
        return "table" if self.dest[0] == "table" else None


def plan(task, world) -> list[Subgoal]:
    """The subgoals still needed for ``task`` in ``world`` (a `steerlab.sim.tasks.WorldState`)."""
    main, tgt = task.objects[0], target_instance(task)
    if task.family in ("put", "stack"):
        return [Subgoal(main, ("on", tgt))]
    if task.family == "move_near":
        return [Subgoal(main, ("near", tgt, task.side))]
    if task.family == "reach":
        return [Subgoal(main, ("reach",))]
    if task.family == "only_on_plate":
        out = [Subgoal(n, ("table",)) for n in task.objects[1:] if is_on(world, n, tgt)]
        return out + ([] if is_on(world, main, tgt) else [Subgoal(main, ("on", tgt))])
    out = []
    for n in task.objects:
        dest = task.target if n in FOOD else task.second_target
        if not is_on(world, n, dest):
            out.append(Subgoal(n, ("on", dest)))
    return out


class ScriptedExpert:
    """``expert.reset(env)`` then ``expert.act(env)`` each step; ``subtask`` says what it does."""

    def __init__(self, rng: np.random.Generator | int | None = None):
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._gen = None
        self._subtask = {"name": "reach", "object": None, "target": None}
        self.done = False

    @property
    def subtask(self) -> dict:
        """``{"name", "object", "target"}`` of the action `act` returned last."""
        return dict(self._subtask)

    def reset(self, env) -> None:
        """Sample this episode's style and plan from the env's current (reset) state."""
        r = self.rng
        self.style = {
            "speed": r.uniform(0.022, 0.036),  # m per step when travelling
            "fine": r.uniform(0.012, 0.022),  # m per step near objects
            "hover": r.uniform(0.05, 0.09),  # m above the grasp point before descending
            "approach": r.uniform(-0.012, 0.012, size=2),  # xy offset of the hover point (m)
            "grasp_dz": r.uniform(-0.004, 0.004),
            "carry": r.uniform(0.09, 0.14),  # m, tool height while carrying (at least)
            "clearance": r.uniform(0.004, 0.014),  # m above the surface at release
            "noise": r.uniform(0.0008, 0.0025),  # action noise std (m)
            "pause": r.uniform(0.0, 0.35),  # chance of a pause at a phase boundary
            "close_steps": int(r.integers(2, 4)),
            "yaw_noise": r.uniform(-0.08, 0.08),
        }
        self._gen = self._episode(env)
        self.done = False
        self._grip = GRIPPER_OPEN
        self._subtask = {
            "name": "reach",
            "object": env.task.objects[0],
            "target": target_instance(env.task),
        }

    def act(self, env) -> np.ndarray:
        """The next (7,) action; once done, hold still with the gripper open."""
        if self._gen is None:
            raise RuntimeError("ScriptedExpert.act called before reset(env)")
        if not self.done:
            try:
                return next(self._gen)
            except StopIteration:
                self.done = True
        return self._action(env, np.zeros(3), None, self._grip, noise=False)

    # ---------------------------------------------------------------- the script
    def _episode(self, env):
        world = env.world_state()
        replans = 0
        subgoals = plan(env.task, world)
        while subgoals:
            for sg in subgoals:
                yield from self._subgoal(env, sg)
            if (
                env.task.family == "reach"
                or evaluate(env.task, env.world_state())["success"]
                or replans >= 2
            ):
                return
            replans += 1
            subgoals = plan(env.task, env.world_state())

    def _subgoal(self, env, sg: Subgoal):
        self._subtask = {"name": "reach", "object": sg.obj, "target": sg.target}
        for _attempt in range(3):
            yield from self._reach(env, sg)
            if sg.dest[0] == "reach":
                return
            self._set("grasp")
            for _ in range(self.style["close_steps"]):
                yield self._hold(env, grip=GRIPPER_CLOSED)
            self._set("lift")
            tool = env.privileged()["tool_pos"]
            yield from self._goto(
                env,
                [tool[0], tool[1], self.carry_height(env, sg.obj)],
                None,
                GRIPPER_CLOSED,
                self.style["fine"] * 1.5,
            )
            if env.privileged()["grasped"][env.object_names.index(sg.obj)]:
                break
            self._set("release")
            yield self._hold(env, grip=GRIPPER_OPEN)  # missed: open and try again
        else:
            return
        i = env.object_names.index(sg.obj)
        priv = env.privileged()
        offset = priv["tool_pos"] - priv["object_pos"][i]  # tool relative to the held object
        hang = priv["tool_pos"][2] - priv["object_bottom"][i]
        spot, surface = self.destination(env, sg)
        self._set("move")
        carry = self.carry_height(env, sg.obj)
        yield from self._goto(
            env,
            [spot[0] + offset[0], spot[1] + offset[1], carry],
            None,
            GRIPPER_CLOSED,
            self.style["speed"],
        )
        if not env.privileged()["grasped"][i]:
            return  # dropped on the way: the re-plan picks it up again
        self._set("place")
        z = max(surface + self.style["clearance"] + hang, MIN_TOOL_Z)
        yield from self._goto(
            env,
            [spot[0] + offset[0], spot[1] + offset[1], z],
            None,
            GRIPPER_CLOSED,
            self.style["fine"],
        )
        yield from self._settle(env, GRIPPER_CLOSED)
        # open while starting up: then an open hand low over an object always means "close next"
        # (a one-frame policy cannot tell "about to grasp" from "just let go" otherwise)
        self._set("release")
        tool, _ = env.target_pose
        yield self._action(env, np.array([0.0, 0.0, RELEASE_RISE]), 0.0, GRIPPER_OPEN, noise=False)
        self._set("retreat")
        up = tool[2] + self.rng.uniform(0.04, 0.08)
        yield from self._goto(env, [tool[0], tool[1], up], None, GRIPPER_OPEN, self.style["speed"])

    def _reach(self, env, sg: Subgoal):
        self._set("reach")
        i = env.object_names.index(sg.obj)
        priv = env.privileged()
        spec = env.instances[i].spec
        q = priv["object_quat"][i]
        rot = _quat_mat(q)
        grasp = priv["object_pos"][i] + rot @ np.asarray(spec.grasp_point)
        yaw = self._grasp_yaw(env, i, grasp)
        if (
            sg.dest[0] == "reach"
        ):  # end just above the object's centre, the point the predicate reads
            centre = priv["object_pos"][i]
            z = max(centre[2], MIN_TOOL_Z) + self.rng.uniform(0.008, 0.02)
            yield from self._clear_path(
                env, i, [centre[0], centre[1], z + self.style["hover"]], yaw
            )
            yield from self._travel(env, [centre[0], centre[1], z + self.style["hover"]], yaw)
            yield from self._goto(
                env, [centre[0], centre[1], z], yaw, GRIPPER_OPEN, self.style["fine"]
            )
            yield from self._settle(env, GRIPPER_OPEN)
            return
        z = max(grasp[2] + self.style["grasp_dz"], MIN_TOOL_Z)
        ax, ay = self.style["approach"]
        hover = [grasp[0] + ax, grasp[1] + ay, z + self.style["hover"]]
        yield from self._clear_path(env, i, hover, yaw)
        yield from self._travel(env, hover, yaw)
        yield from self._pause(env, GRIPPER_OPEN)
        yield from self._goto(env, [grasp[0], grasp[1], z], yaw, GRIPPER_OPEN, self.style["fine"])
        yield from self._settle(env, GRIPPER_OPEN)

    # ---------------------------------------------------------------- geometry
    def _grasp_yaw(self, env, i: int, grasp: np.ndarray) -> float:
        """Gripper yaw that closes across the object's narrow axis, keeping the open fingers
        clear of neighbours; ties go to the yaw nearest the current one. An object that fits
        the open hand at any yaw (blocks, spheres, mushrooms) is grasped without turning,
        unless a neighbour crowds the fingers: a policy cannot see a turn's reason there."""
        priv = env.privileged()
        spec = env.instances[i].spec
        obj_yaw = _yaw(priv["object_quat"][i])
        _, rpy = env.target_pose
        hx, hy, _ = spec.half_extents
        if spec.shape in ("sphere", "mushroom"):
            candidates = np.linspace(-1.5, 1.5, 13)
        else:
            period = math.pi / 2 if abs(hx - hy) < 1e-6 else math.pi
            candidates = np.array([obj_yaw + k * period for k in range(-4, 5)])
            candidates = candidates[np.abs(candidates) <= 1.65]  # inside the controller's yaw clamp
        others = [
            (priv["object_pos"][k, :2], inst.spec.radius)
            for k, inst in enumerate(env.instances)
            if k != i
        ]

        def clearance(yaw):
            close_dir = np.array([-math.sin(yaw), math.cos(yaw)])  # the fingers' closing axis
            fingers = [grasp[:2] + sgn * 0.045 * close_dir for sgn in (1, -1)]
            return min([np.linalg.norm(f - c) - r for f in fingers for c, r in others], default=1.0)

        fits_any_yaw = (
            2 * spec.radius < GAP_RANGE[1] - 0.004
        )  # 2 mm to spare on each side of the open hand
        if fits_any_yaw and clearance(rpy[2]) > COMPACT_CLEARANCE:
            return float(rpy[2])
        score = [min(clearance(y), 0.03) - 0.01 * abs(_wrap(y - rpy[2])) for y in candidates]
        return float(candidates[int(np.argmax(score))] + self.style["yaw_noise"])

    def _clear_path(self, env, i: int, goal, yaw):
        """If the straight line to ``goal`` would sweep the fingers through something tall
        (a raised target, a container wall), go up first and travel above it."""
        priv = env.privileged()
        start, _ = env.target_pose
        a, b = start[:2], np.asarray(goal[:2])
        seg = b - a
        high = 0.0
        for k, inst in enumerate(env.instances):
            if k == i:
                continue
            c = priv["object_pos"][k, :2]
            t = np.clip(np.dot(c - a, seg) / max(np.dot(seg, seg), 1e-12), 0.0, 1.0)
            if np.linalg.norm(a + t * seg - c) < inst.spec.radius + 0.05:
                high = max(high, priv["object_bottom"][k] + 2 * inst.spec.half_extents[2])
        safe = high + 0.045  # fingertips hang 12 mm below the tool point
        if safe > min(start[2], goal[2]):
            up = max(safe, start[2])
            if (
                up - start[2] > 0.002
            ):  # straight up; the turn happens on the way over, never on the spot
                yield from self._goto(
                    env, [start[0], start[1], up], None, GRIPPER_OPEN, self.style["speed"]
                )
            yield from self._goto(
                env, [goal[0], goal[1], max(up, goal[2])], yaw, GRIPPER_OPEN, self.style["speed"]
            )

    def _travel(self, env, goal, yaw):
        """Fly level to above ``goal``, then straight down to it (never on a slant: were height and
        distance to go to fall together, a one-frame policy could read "time to descend" off its
        own height instead of off where the object is)."""
        tool, _ = env.target_pose
        yield from self._goto(
            env, [goal[0], goal[1], max(tool[2], goal[2])], yaw, GRIPPER_OPEN, self.style["speed"]
        )
        yield from self._goto(env, goal, yaw, GRIPPER_OPEN, self.style["speed"])

    def carry_height(self, env, obj: str) -> float:
        """Tool height that keeps the carried object 3 cm above everything else."""
        priv = env.privileged()
        i = env.object_names.index(obj)
        hang = max(priv["tool_pos"][2] - priv["object_bottom"][i], 0.02)
        tops = [
            priv["object_bottom"][k] + 2 * inst.spec.half_extents[2]
            for k, inst in enumerate(env.instances)
            if k != i
        ]
        return float(min(max(self.style["carry"], max(tops, default=0.0) + 0.03 + hang), 0.28))

    def destination(self, env, sg: Subgoal) -> tuple[np.ndarray, float]:
        """(xy where the object's centre should go, support-surface height)."""
        priv = env.privileged()
        names = env.object_names
        r = self.rng
        if sg.dest[0] == "on":
            j = names.index(sg.dest[1])
            spec = env.instances[j].spec
            _, size = spec.footprint
            jitter = 0.3 * min(size) if spec.role == "target" else 0.003
            centre = priv["object_pos"][j, :2]
            # of a few jittered spots, take the one farthest from what already lies there
            others = [
                priv["object_pos"][k, :2]
                for k in range(len(names))
                if k not in (j, names.index(sg.obj))
            ]
            spots = centre + r.uniform(-jitter, jitter, size=(6, 2))
            room = [
                min(
                    [np.linalg.norm(s - o) for o in others if np.linalg.norm(o - centre) < 0.1],
                    default=1.0,
                )
                for s in spots
            ]
            return spots[int(np.argmax(room))], float(priv["object_pos"][j, 2] + spec.surface)
        if sg.dest[0] == "near":
            j = names.index(sg.dest[1])
            tspec, ospec = env.instances[j].spec, env.instances[names.index(sg.obj)].spec
            i = names.index(sg.obj)
            yaw = _yaw(priv["object_quat"][i])
            hx, hy, _ = ospec.half_extents
            ext = abs(math.sin(yaw)) * hx + abs(math.cos(yaw)) * hy  # object's half-extent along y
            t_half = tspec.half_extents[1] if tspec.footprint[0] == "box" else tspec.footprint[1][0]
            dist = min(t_half + ext + r.uniform(0.015, 0.03), 0.135)
            sign = 1.0 if sg.dest[2] == "left" else -1.0
            xy = priv["object_pos"][j, :2] + np.array([r.uniform(-0.01, 0.01), sign * dist])
            return xy, 0.0
        # ("table",): a free spot away from everything else
        i = names.index(sg.obj)
        occupied = [
            footprint_box(
                inst.spec, (*priv["object_pos"][k, :2], 0.0, _yaw(priv["object_quat"][k]))
            )
            for k, inst in enumerate(env.instances)
            if k != i
        ]
        spot = place_on_table(
            [(sg.obj, env.instances[i].spec)], r, occupied, (WORKSPACE_X, WORKSPACE_Y), margin=0.02
        )
        return np.array(spot[sg.obj][:2]), 0.0

    # ---------------------------------------------------------------- motion
    def _set(self, name: str) -> None:
        self._subtask["name"] = name

    def _goto(self, env, pos, yaw, grip, speed):
        """Step the target toward ``pos`` (and ``yaw``) at ``speed`` m per step."""
        pos = np.asarray(pos, dtype=np.float64)
        for _ in range(MAX_PHASE_STEPS):
            tp, rpy = env.target_pose
            err = pos - tp
            yaw_err = 0.0 if yaw is None else _wrap(yaw - rpy[2])
            if np.linalg.norm(err) < 0.002 and abs(yaw_err) < 0.02:
                return
            norm = np.linalg.norm(err)
            step = err * min(1.0, speed / norm) if norm > 0 else err
            # noise only while travelling: the last step lands on the waypoint
            yield self._action(env, step, np.clip(yaw_err, -0.2, 0.2), grip, noise=norm > speed)
        return

    def _settle(self, env, grip, tol: float = 0.006, steps: int = 3):
        """Hold until the measured tool is within ``tol`` of the target (at most ``steps``)."""
        for _ in range(steps):
            tp, _ = env.target_pose
            if np.linalg.norm(env.privileged()["tool_pos"] - tp) < tol:
                return
            yield self._hold(env, grip)

    def _pause(self, env, grip):
        if self.rng.random() < self.style["pause"]:
            for _ in range(int(self.rng.integers(1, 3))):
                yield self._hold(env, grip)

    def _hold(self, env, grip: float) -> np.ndarray:
        return self._action(env, np.zeros(3), 0.0, grip, noise=False)

    def _action(self, env, step, dyaw, grip: float, noise: bool = True) -> np.ndarray:
        _, rpy = env.target_pose
        self._grip = grip
        a = np.zeros(7)
        a[:3] = step
        if noise:
            a[:3] += self.rng.normal(0.0, self.style["noise"], size=3)
        a[3], a[4] = -rpy[0], -rpy[1]  # keep the gripper pointing down
        a[5] = 0.0 if dyaw is None else dyaw
        a[6] = grip
        return np.clip(a, ACTION_LOW, ACTION_HIGH)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _yaw(q) -> float:
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _quat_mat(q) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
