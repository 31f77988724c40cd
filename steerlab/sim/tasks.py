"""Task specs, seeded task/layout sampling and SimplerEnv-style success predicates.

Families: ``put`` X in/on Y, ``move_near`` X to the left/right of Y, ``reach`` for X,
``stack`` X on Y, and the multi-step ``only_on_plate`` (make X the only object on the
plate) and ``sort`` (food into the first container, toys into the second). Splits:
``in_distribution``; ``motion`` (the target on a pedestal, higher than any training
surface); ``spatial`` (two identical targets, the instruction names the left or right
one); ``semantic`` (a held-out object); ``challenge`` (familiar tasks among look-alikes:
either every graspable object painted one colour, the instruction naming the object by
its name, or two copies of one object in different colours, the instruction naming the
colour: "put the green spoon on the plate"). Success is read at the final step.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from steerlab.sim.catalog import (
    COLOURS,
    HELD_OUT_NAMES,
    TARGET_NAMES,
    TRAIN_OBJECT_NAMES,
    ObjectSpec,
    colour_of,
    get_spec,
    recolour,
    variant_base,
)
from steerlab.sim.scene import (
    PEDESTAL_HALF,
    PEDESTAL_HEIGHT,
    START_EE,
    WORKSPACE_X,
    WORKSPACE_Y,
    Instance,
    Layout,
    footprint_box,
    place_on_table,
)

FAMILIES = ("put", "move_near", "reach", "stack", "only_on_plate", "sort")
SPLITS = ("in_distribution", "motion", "spatial", "semantic", "challenge")
SPLIT_FAMILIES = {
    "in_distribution": FAMILIES,
    "motion": ("put",),
    "spatial": ("put",),
    "semantic": ("put", "move_near", "reach"),
    "challenge": ("put", "move_near"),
}
CHALLENGES = ("same_colour", "twin")  # the two kinds of challenge-split scene
HORIZON = {"put": 60, "move_near": 60, "reach": 30, "stack": 60, "only_on_plate": 160, "sort": 160}
SIDES = ("left", "right")  # left = +y in the base frame (also left in the camera image)
FOOD = ("carrot", "corn", "eggplant", "mushroom", "banana")
TOYS = ("green_block", "yellow_block", "spoon")

XY_MARGIN = 0.003  # m added to a footprint (SimplerEnv)
MAX_GAP = 0.02  # m: the object's bottom at most this far above the support surface
CONTACT_TOL = 0.002  # m: MuJoCo's soft contacts let a resting object sink this much
MOVED = 0.03  # m: "moved" threshold (SimplerEnv moved_correct_obj)
NEAR_RANGE = (0.04, 0.15)  # m: centre-to-centre distance for move_near
REACH_DIST = 0.03  # m: tool to object centre for reach


@dataclass(frozen=True)
class TaskSpec:
    """What to do. ``objects`` are the graspable objects in the scene, the ones the task
    names first (then distractors); ``target``/``second_target`` are catalogue names.
    ``side``: move_near's side of the target, or (spatial split) which of the two
    identical targets is meant. ``raised``: the target stands on a pedestal. ``tint``: a
    colour of `COLOURS` every graspable object is painted (challenge split only)."""

    family: str
    objects: tuple[str, ...]
    target: str | None
    second_target: str | None
    instruction: str
    split: str = "in_distribution"
    side: str | None = None
    raised: bool = False
    tint: str | None = None

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(
                f"TaskSpec: unknown family {self.family!r}; valid: {', '.join(FAMILIES)}"
            )
        if self.split not in SPLITS:
            raise ValueError(f"TaskSpec: unknown split {self.split!r}; valid: {', '.join(SPLITS)}")
        if self.family not in SPLIT_FAMILIES[self.split]:
            raise ValueError(
                f"TaskSpec: split {self.split!r} is defined for families "
                f"{SPLIT_FAMILIES[self.split]}, not {self.family!r}"
            )
        if not self.objects:
            raise ValueError("TaskSpec: objects must name at least one graspable object")
        for name in (*self.objects, self.target, self.second_target):
            if name is not None:
                get_spec(name)
        if self.side is not None and self.side not in SIDES:
            raise ValueError(f"TaskSpec: side must be one of {SIDES} or None, got {self.side!r}")
        if self.instruction != self.instruction.lower():
            raise ValueError(f"TaskSpec: instruction must be lowercase, got {self.instruction!r}")
        if self.split != "challenge" and (
            self.tint is not None or any(map(variant_base, self.objects))
        ):
            raise ValueError(
                f"TaskSpec: a tint or a colour variant ({self.objects}) belongs to the challenge "
                f"split, not {self.split!r}"
            )
        if self.tint is not None:
            if self.tint not in COLOURS:
                raise ValueError(
                    f"TaskSpec: tint must be one of {tuple(COLOURS)} or None, got {self.tint!r}"
                )
            clash = [n for n in self.objects if colour_of(n) not in (None, self.tint)]
            if clash:
                raise ValueError(
                    f"TaskSpec: objects {clash} are named for a colour other than the tint "
                    f"{self.tint!r}"
                )
        if self.split == "challenge" and self.challenge is None:
            raise ValueError(
                "TaskSpec: a challenge task needs a tint or two colour variants of one object "
                f"(e.g. green_spoon and yellow_spoon), got objects {self.objects} and no tint"
            )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["objects"] = list(self.objects)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TaskSpec:
        d = dict(d)
        d["objects"] = tuple(d["objects"])
        return cls(**d)

    @property
    def horizon(self) -> int:
        return HORIZON[self.family]

    @property
    def challenge(self) -> str | None:
        """ "same_colour" (a tint), "twin" (the named object is a colour variant with a copy in
        another colour) or None."""
        if self.tint is not None:
            return "same_colour"
        base = variant_base(self.objects[0])
        return (
            "twin"
            if base is not None and any(variant_base(n) == base for n in self.objects[1:])
            else None
        )


def scene_instances(task: TaskSpec) -> list[Instance]:
    """The bodies a task's scene holds: its objects (painted the tint, if any), then its
    targets (spatial: two)."""
    out = [
        Instance(n, get_spec(n) if task.tint is None else recolour(get_spec(n), task.tint))
        for n in task.objects
    ]
    names = set(task.objects)
    if task.split == "spatial":
        out += [Instance(f"{task.target}_{s}", get_spec(task.target)) for s in SIDES]
        return out
    for t in (task.target, task.second_target):
        if t is not None and t not in names:
            out.append(Instance(t, get_spec(t)))
            names.add(t)
    return out


def target_instance(task: TaskSpec) -> str | None:
    """Scene name of the target the instruction means."""
    if task.split == "spatial":
        return f"{task.target}_{task.side}"
    return task.target


def _prep(target: str) -> str:
    return "in" if target in ("bowl", "pot") else "on"


def _label(name: str) -> str:
    return name.replace("_", " ")


def make_task(
    family: str,
    objects,
    target=None,
    second_target=None,
    split="in_distribution",
    side=None,
    tint=None,
) -> TaskSpec:
    """Build a TaskSpec with its instruction text from the family's template."""
    objects = tuple(objects)
    o, t = _label(objects[0]), _label(target) if target else None
    if family == "put":
        where = f"the {side} {t}" if split == "spatial" else f"the {t}"
        text = f"put the {o} {_prep(target)} {where}"
    elif family == "move_near":
        text = f"move the {o} to the {side} of the {t}"
    elif family == "reach":
        text = f"reach for the {o}"
    elif family == "stack":
        text = f"stack the {o} on the {t}"
    elif family == "only_on_plate":
        text = f"make the {o} the only object on the {t}"
    elif family == "sort":
        text = f"sort the food and the toys into the {t} and the {_label(second_target)}"
    else:
        raise ValueError(f"unknown family {family!r}; valid: {', '.join(FAMILIES)}")
    side = side if family == "move_near" or split == "spatial" else None
    return TaskSpec(
        family, objects, target, second_target, text, split, side, split == "motion", tint
    )


def sample_task(
    family: str, rng: np.random.Generator, split: str = "in_distribution"
) -> tuple[TaskSpec, Layout]:
    """A random task of ``family`` in ``split`` and a layout for it, both from ``rng``."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; valid: {', '.join(FAMILIES)}")
    if split not in SPLITS or family not in SPLIT_FAMILIES.get(split, ()):
        raise ValueError(
            f"split {split!r} is not defined for family {family!r}; splits: {SPLIT_FAMILIES}"
        )
    train = list(TRAIN_OBJECT_NAMES)

    def pick(pool, k):
        return [str(x) for x in rng.choice(pool, size=k, replace=False)]

    if split == "challenge":
        return _sample_challenge(family, rng)
    main = pick(list(HELD_OUT_NAMES), 1)[0] if split == "semantic" else pick(train, 1)[0]
    others = [n for n in train if n != main]
    side = str(rng.choice(SIDES))
    if family in ("put", "move_near"):
        pool = ["plate", "bowl", "towel"] if split == "spatial" else list(TARGET_NAMES)
        task = make_task(
            family,
            [main, *pick(others, int(rng.integers(1, 3)))],
            str(rng.choice(pool)),
            split=split,
            side=side,
        )
    elif family == "reach":
        task = make_task(family, [main, *pick(others, int(rng.integers(1, 3)))], split=split)
    elif family == "stack":
        a, b = pick(["green_block", "yellow_block"], 2)
        rest = [n for n in train if n not in (a, b)]
        task = make_task(family, [a, b, *pick(rest, int(rng.integers(0, 2)))], b)
    elif family == "only_on_plate":
        k = int(rng.integers(1, 3))
        small = (
            ["mushroom", "green_block", "yellow_block"]
            if k == 2
            else ["mushroom", "green_block", "yellow_block", "eggplant"]
        )
        on_plate = pick([n for n in small if n != main], k)
        task = make_task(family, [main, *on_plate], "plate")
    else:  # sort
        n_food, n_toy = [(1, 1), (2, 1), (1, 2)][int(rng.integers(0, 3))]
        first, second = pick(["bowl", "pot"], 2)
        task = make_task(
            family, [*pick(list(FOOD), n_food), *pick(list(TOYS), n_toy)], first, second
        )
    return task, sample_layout(task, rng)


def _sample_challenge(family: str, rng: np.random.Generator) -> tuple[TaskSpec, Layout]:
    """A put / move_near task among look-alikes: a same-colour scene or a coloured twin."""
    kind = str(rng.choice(CHALLENGES))
    target, side = str(rng.choice(TARGET_NAMES)), str(rng.choice(SIDES))
    if kind == "same_colour":
        tint = str(rng.choice(list(COLOURS)))
        pool = [n for n in TRAIN_OBJECT_NAMES if colour_of(n) in (None, tint)]
        objects = [str(x) for x in rng.choice(pool, size=3, replace=False)]
    else:
        tint = None
        base = str(rng.choice([n for n in TRAIN_OBJECT_NAMES if colour_of(n) is None]))
        colours = [str(c) for c in rng.choice(list(COLOURS), size=2, replace=False)]
        rest = [n for n in TRAIN_OBJECT_NAMES if n != base]
        objects = [f"{c}_{base}" for c in colours] + [
            str(x) for x in rng.choice(rest, size=int(rng.integers(0, 2)), replace=False)
        ]
    task = make_task(family, objects, target, split="challenge", side=side, tint=tint)
    return task, sample_layout(task, rng)


def sample_layout(task: TaskSpec, rng: np.random.Generator, tries: int = 50) -> Layout:
    """Seeded non-overlapping start poses for the task's scene, drawn again from ``rng`` (so the
    same seed still gives the same layout) while a draw is too crowded or already satisfies the
    task (`start_world`): an episode never starts solved."""
    last: object = None
    for _ in range(tries):
        try:
            layout = _layout_once(task, rng)
        except RuntimeError as exc:  # crowded draw: start over
            last = exc
            continue
        if not evaluate(task, start_world(task, layout))["success"]:
            return layout
        last = "every draw already satisfied the task"
    raise RuntimeError(f"no layout for {task.instruction!r} after {tries} attempts: {last}")


def start_world(task: TaskSpec, layout: Layout) -> WorldState:
    """The world ``layout`` starts in, read without physics: every body as placed (its bottom
    ``half_extents[2]`` below its origin), nothing grasped, the tool at ``layout.start``."""
    instances = scene_instances(task)
    pos = np.array([layout.poses[i.name][:3] for i in instances], dtype=np.float64)
    half_yaw = np.array([layout.poses[i.name][3] for i in instances], dtype=np.float64) / 2
    zero = np.zeros_like(half_yaw)
    return WorldState(
        names=[i.name for i in instances],
        specs=[i.spec for i in instances],
        pos=pos,
        quat=np.stack([np.cos(half_yaw), zero, zero, np.sin(half_yaw)], axis=1),
        bottom=pos[:, 2] - np.array([i.spec.half_extents[2] for i in instances]),
        start_pos=pos.copy(),
        ever_grasped=np.zeros(len(instances), dtype=bool),
        tool_pos=np.asarray(layout.start, dtype=np.float64),
    )


def _layout_once(task: TaskSpec, rng: np.random.Generator) -> Layout:
    insts = {i.name: i.spec for i in scene_instances(task)}
    poses: dict[str, tuple[float, float, float, float]] = {}
    occupied = []
    targets = [n for n, s in insts.items() if s.role == "target"]
    pedestal = None
    if task.split == "spatial":
        for name, ys in (
            (f"{task.target}_left", (0.07, 0.20)),
            (f"{task.target}_right", (-0.15, -0.03)),
        ):
            poses.update(
                place_on_table([(name, insts[name])], rng, occupied, region=(WORKSPACE_X, ys))
            )
            occupied.append(footprint_box(insts[name], poses[name]))
    else:
        region = (WORKSPACE_X, WORKSPACE_Y)
        if task.family == "move_near":  # leave room on the commanded side of the target
            region = (
                WORKSPACE_X,
                (WORKSPACE_Y[0], 0.08) if task.side == "left" else (-0.03, WORKSPACE_Y[1]),
            )
        poses.update(place_on_table([(n, insts[n]) for n in targets], rng, occupied, region=region))
        occupied += [footprint_box(insts[n], poses[n]) for n in targets]
    if task.raised:
        name = target_instance(task)
        x, y, z, yaw = poses[name]
        pedestal = (x, y)
        poses[name] = (x, y, z + PEDESTAL_HEIGHT, yaw)
        occupied.append((x, y, PEDESTAL_HALF, PEDESTAL_HALF, 0.0))
    movable = list(task.objects)
    if task.family == "only_on_plate":
        plate = poses["plate"]
        surface = plate[2] + insts["plate"].surface
        on_plate = movable[1:]
        ang = rng.uniform(0, 2 * math.pi)
        for k, name in enumerate(on_plate):
            r = 0.0 if len(on_plate) == 1 else 0.035
            a = ang + math.pi * k
            hz = insts[name].half_extents[2]
            poses[name] = (
                plate[0] + r * math.cos(a),
                plate[1] + r * math.sin(a),
                surface + hz + 0.002,
                float(rng.uniform(-math.pi, math.pi)),
            )
        movable = movable[:1]
    if task.family == "stack":  # the bottom block is a target too: place it first
        name = task.target
        poses.update(place_on_table([(name, insts[name])], rng, occupied))
        occupied.append(footprint_box(insts[name], poses[name]))
        movable = [n for n in movable if n != name]
    poses.update(place_on_table([(n, insts[n]) for n in movable], rng, occupied))
    start = tuple(float(v) for v in np.asarray(START_EE) + rng.uniform(-0.01, 0.01, size=3))
    return Layout(poses=poses, pedestal=pedestal, start=start)


@dataclass
class WorldState:
    """What the predicates read, for the N scene bodies (objects then targets).

    pos (N, 3) and quat (N, 4, wxyz) now; bottom (N,) lowest point z (m); start_pos
    (N, 3) at reset; ever_grasped (N,) bool; tool_pos (3,).
    """

    names: list[str]
    specs: list[ObjectSpec]
    pos: np.ndarray
    quat: np.ndarray
    bottom: np.ndarray
    start_pos: np.ndarray
    ever_grasped: np.ndarray
    tool_pos: np.ndarray

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"no body {name!r} in this scene; bodies: {self.names}") from None


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def is_over(world: WorldState, obj: str, target: str) -> bool:
    """Object's centre within the target's footprint (+3 mm), at any height."""
    i, j = world.index(obj), world.index(target)
    d = world.pos[i, :2] - world.pos[j, :2]
    kind, size = world.specs[j].footprint
    if kind == "disc":
        return bool(float(np.hypot(*d)) <= size[0] + XY_MARGIN)
    c, s = math.cos(_yaw(world.quat[j])), math.sin(_yaw(world.quat[j]))
    local = (c * d[0] + s * d[1], -s * d[0] + c * d[1])
    return bool(abs(local[0]) <= size[0] + XY_MARGIN and abs(local[1]) <= size[1] + XY_MARGIN)


def is_on(world: WorldState, obj: str, target: str) -> bool:
    """Object over the target (`is_over`) and resting on it: 0 < gap <= 2 cm.

    For containers (bowl, pot) any height between the floor and the wall top counts.
    """
    i, j = world.index(obj), world.index(target)
    spec = world.specs[j]
    gap = world.bottom[i] - (world.pos[j, 2] + spec.surface)
    top = spec.wall_top - spec.surface if spec.shape in ("bowl", "pot") else MAX_GAP
    return bool(is_over(world, obj, target) and -CONTACT_TOL < gap <= top)


def is_near(world: WorldState, obj: str, target: str, side: str) -> bool:
    """Object on ``side`` of the target (that direction dominates), 4-15 cm away, not on it."""
    i, j = world.index(obj), world.index(target)
    d = world.pos[i, :2] - world.pos[j, :2]
    lateral = d[1] if side == "left" else -d[1]
    dist = float(np.hypot(*d))
    return bool(
        lateral >= abs(d[0])
        and NEAR_RANGE[0] <= dist <= NEAR_RANGE[1]
        and not is_on(world, obj, target)
    )


def goals(task: TaskSpec, world: WorldState) -> list[bool]:
    """One flag per thing the task asks for, read from ``world``."""
    main = task.objects[0]
    tgt = target_instance(task)
    if task.family in ("put", "stack"):
        return [is_on(world, main, tgt)]
    if task.family == "move_near":
        return [is_near(world, main, tgt, task.side)]
    if task.family == "reach":
        return [float(np.linalg.norm(world.tool_pos - world.pos[world.index(main)])) <= REACH_DIST]
    if task.family == "only_on_plate":
        return [is_on(world, main, tgt)] + [not is_on(world, n, tgt) for n in task.objects[1:]]
    return [is_on(world, n, task.target if n in FOOD else task.second_target) for n in task.objects]


def movers(task: TaskSpec) -> list[str]:
    """The objects the task requires to move."""
    if task.family in ("sort", "only_on_plate"):
        return list(task.objects)
    return [task.objects[0]]


def evaluate(task: TaskSpec, world: WorldState) -> dict:
    """SimplerEnv-style result: success (all goals), partial (a required object was grasped
    at some time), moved_correct (every required object moved > 3 cm and no other
    graspable object did), progress (fraction of goals met)."""
    flags = goals(task, world)
    need = movers(task)
    moved = {
        n: float(
            np.linalg.norm(world.pos[world.index(n), :2] - world.start_pos[world.index(n), :2])
        )
        > MOVED
        for n in task.objects
    }
    if task.family == "reach":  # reaching moves nothing
        moved_correct = not any(moved.values())
    else:
        moved_correct = all(moved[n] for n in need) and not any(
            moved[n] for n in task.objects if n not in need
        )
    return {
        "success": bool(all(flags)),
        "partial": bool(any(world.ever_grasped[world.index(n)] for n in need)),
        "moved_correct": bool(moved_correct),
        "progress": float(np.mean(flags)),
    }
