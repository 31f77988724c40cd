"""The offline in-context planner: scene parsing, pointing, the phrasebook, judging the history,
switching styles."""

import numpy as np
import pytest

from steerlab.commands import parse, style_of
from steerlab.control import make_high_level, run_hierarchical
from steerlab.expert import ScriptedExpert
from steerlab.incontext import (
    InContextPlanner,
    Scene,
    SceneObject,
    parse_scene,
    resolve_placeholders,
    resolve_point,
    scene_from_env,
)
from steerlab.incontext.phrasebook import PHASES, Dest, Step, ViewAxes, candidates, directions
from steerlab.sim import SteerEnv, make_task, sample_layout


class StillPolicy:
    """Keeps the arm where it is: every command stalls."""

    def act(self, image, command, state):
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


class ExpertPolicy:
    """Ignores the command and does the task: every command makes progress."""

    def __init__(self, env, seed=0):
        self.env, self.expert = env, None
        self.rng = np.random.default_rng(seed)

    def act(self, image, command, state):
        if self.expert is None:  # the loop has reset the env by now
            self.expert = ScriptedExpert(self.rng)
            self.expert.reset(self.env)
        return self.expert.act(self.env)


def put_env(objects=("carrot", "corn"), target="plate", seed=3, steps=None, **kw):
    task = make_task("put", list(objects), target, **kw)
    env = SteerEnv(task, max_steps=steps)
    return env, sample_layout(task, np.random.default_rng(seed))


# ---------------------------------------------------------------- scene parse


def test_parse_scene_points_boxes_and_holding_in_the_256_frame():
    seg = np.full((128, 128), -1)
    seg[10:20, 30:50] = 0  # a small object: rows 10..19, columns 30..49
    seg[60:100, 60:120] = 1  # a plate
    seg[0, 0] = 2  # one stray pixel: below min_pixels
    scene = parse_scene(
        seg, ["carrot", "plate", "corn"], gripper=(80, 30), opening=0.2, height=0.05
    )
    carrot, plate = scene.find("carrot"), scene.find("plate")
    assert scene.find("corn") is None and len(scene.objects) == 2
    assert carrot.box == (60, 20, 99, 39) and plate.box == (120, 120, 239, 199)
    assert carrot.contains(carrot.point) and plate.contains(plate.point)
    assert 78 <= carrot.point[0] <= 80 and 28 <= carrot.point[1] <= 30
    assert scene.holding == 0 and "holding the carrot" in scene.describe()
    assert (
        parse_scene(seg, ["carrot", "plate", "corn"], gripper=(80, 30), opening=1.0).holding is None
    )
    assert (
        parse_scene(seg, ["carrot", "plate", "corn"], gripper=(200, 10), opening=0.2).holding
        is None
    )


@pytest.mark.parametrize(
    "seg, labels, kw, match",
    [
        (np.zeros((4, 4, 3), int), ["a"], {}, "segmentation"),
        (np.zeros((4, 4), float), ["a"], {}, "segmentation"),
        (np.full((4, 4), 3), ["a"], {}, "body index 3"),
        (np.zeros((4, 4), int), ["a"], {"gripper": (300, 2)}, "outside 0..255"),
        (np.zeros((4, 4), int), ["a"], {"opening": 2.0}, "opening"),
    ],
)
def test_parse_scene_rejects_bad_input(seg, labels, kw, match):
    with pytest.raises(ValueError, match=match):
        parse_scene(seg, labels, **kw)


def test_pointing_picks_twins_by_side_and_rejects_unknown_descriptions():
    seg = np.full((64, 64), -1)
    seg[40:50, 5:15] = 0
    seg[40:50, 45:55] = 1
    seg[10:14, 30:34] = 2
    scene = parse_scene(seg, ["plate", "plate", "green block"], gripper=(128, 20))
    left, right = (
        resolve_point("the plate on the left", scene),
        resolve_point("the right plate", scene),
    )
    assert left[0] < 100 < 150 < right[0]
    assert resolve_point("the small green block", scene) == scene.find("green block").point
    assert resolve_point("the gripper", scene) == (128, 20)
    text = resolve_placeholders(
        "move left from <the gripper> to the plate at <the left plate>", scene
    )
    assert text == f"move left from [128, 20] to the plate at [{left[0]}, {left[1]}]" and parse(
        text
    )
    with pytest.raises(
        ValueError, match="nothing visible matches 'the hammer'; visible: green block, plate"
    ):
        resolve_point("the hammer", scene)


def test_scene_from_env_sees_every_object_near_its_true_pixel():
    env, layout = put_env()
    try:
        obs, _ = env.reset(seed=3, options={"layout": layout})
        scene = scene_from_env(env, obs)
        truth = env.privileged()
        for k, name in enumerate(env.object_names):
            seen = scene.find(name)
            assert seen is not None and seen.index == k
            assert np.hypot(*np.subtract(seen.point, truth["object_pixels"][k])) < 25
        assert tuple(truth["gripper_pixel"]) == scene.gripper and scene.holding is None
    finally:
        env.close()


# ---------------------------------------------------------------- phrasebook


def test_every_candidate_of_every_phase_parses_in_its_style():
    env, layout = put_env(target="bowl")
    try:
        obs, _ = env.reset(seed=3, options={"layout": layout})
        scene, axes = scene_from_env(env, obs), ViewAxes(env)
        for phase in PHASES:
            for dest in (Dest("bowl"), Dest("bowl", beside="left")):
                for form in range(3):
                    step = Step(phase, "carrot" if phase != "drop" else "corn", dest)
                    for style, text in candidates(step, scene, axes, subtask_form=form).items():
                        assert style_of(parse(text)) == style, (phase, style, text)
        with pytest.raises(ValueError, match="the hammer is not visible"):
            candidates(Step("reach", "hammer"), scene, axes)
    finally:
        env.close()


def test_motion_directions_point_the_right_way():
    env, layout = put_env()
    try:
        obs, _ = env.reset(seed=3, options={"layout": layout})
        scene, axes = scene_from_env(env, obs), ViewAxes(env)
        tool = env.state()[:3]
        for k, name in enumerate(env.object_names):
            words = directions(scene, scene.find(name).point, axes)
            d = env.privileged()["object_pos"][k][:2] - tool[:2]
            if abs(d[1]) > 0.05:
                assert ("left" if d[1] > 0 else "right") in words
            if abs(d[0]) > 0.05:
                assert ("forward" if d[0] > 0 else "backward") in words
    finally:
        env.close()


# ---------------------------------------------------------------- planning from the history


def run(mode, policy_for, steps=100, every=20, seed=3, **task):
    env, layout = put_env(seed=seed, steps=steps, **task)
    try:
        planner = InContextPlanner(mode, perception="privileged")
        rollout = run_hierarchical(
            env,
            policy_for(env),
            planner,
            seed=seed,
            layout=layout,
            query_every=every,
            max_steps=steps,
        )
        return planner, rollout
    finally:
        env.close()


def test_full_planner_switches_abstraction_when_stalled():
    planner, rollout = run("full", lambda env: StillPolicy())
    styles = [d.style for d in planner.trace]
    assert styles == ["subtask", "point", "motion", "combination", "subtask"]
    assert [d.judgement for d in planner.trace] == ["", *["no progress"] * 4]
    assert all(d.phase == "reach" for d in planner.trace) and all(q.valid for q in rollout.queries)
    assert "change the abstraction" in planner.trace[1].reasoning
    assert planner.trace[-1].reasoning.endswith(f"COMMAND: {planner.trace[-1].command}")


def test_saycan_rewords_subtasks_and_no_reasoning_never_adapts():
    saycan, _ = run("saycan", lambda env: StillPolicy())
    assert {d.style for d in saycan.trace} == {"subtask"}
    assert len({d.command for d in saycan.trace}) == len(
        saycan.trace
    )  # a new wording after each stall
    plain, _ = run("no-reasoning", lambda env: StillPolicy())
    assert len({d.command for d in plain.trace}) == 1 and {d.judgement for d in plain.trace} == {""}
    assert all(d.reasoning == f"COMMAND: {d.command}" for d in plain.trace)


def test_spatial_twins_start_with_a_point():
    planner, _ = run(
        "no-reasoning", lambda env: StillPolicy(), steps=20, split="spatial", side="left"
    )
    assert planner.trace[0].style == "point" and "left plate" in planner.trace[0].goals[0].text()


@pytest.mark.parametrize("side", ["left", "right"])
def test_move_near_is_a_goal_beside_the_target_on_its_side(side):
    task = make_task("move_near", ["carrot", "corn"], "plate", side=side)
    env = SteerEnv(task, max_steps=60)
    try:
        planner = InContextPlanner("full", perception="privileged")
        rollout = run_hierarchical(
            env,
            ExpertPolicy(env),
            planner,
            seed=3,
            layout=sample_layout(task, np.random.default_rng(3)),
            query_every=6,
            max_steps=60,
        )
    finally:
        env.close()
    goal = planner.trace[0].goals[0]
    assert goal.dest == Dest("plate", beside=side) and goal.text() == "the carrot beside the plate"
    assert all(q.valid for q in rollout.queries) and "of the" not in planner.trace[0].command
    assert rollout.success["success"] and planner.trace[-1].satisfied == frozenset({0})


def test_progress_keeps_the_style_and_a_finished_task_retreats():
    planner, rollout = run("full", ExpertPolicy, steps=60, every=6)
    assert rollout.success["success"]
    judged = [d for d in planner.trace[1:] if d.goal is not None]
    assert judged and "progress" in [d.judgement for d in judged]
    for prev, d in zip(planner.trace, planner.trace[1:]):
        if (
            d.judgement == "progress"
            and d.goal is not None
            and (prev.goal, prev.phase) == (d.goal, d.phase)
        ):
            assert d.style == prev.style
    assert planner.trace[-1].command == "retreat" and planner.trace[-1].satisfied == frozenset({0})


def test_undone_progress_is_noticed_and_the_style_changes():
    env, layout = put_env()
    try:
        obs, _ = env.reset(seed=3, options={"layout": layout})
        planner = InContextPlanner("full", perception="privileged")
        planner.reset(env)
        plate = env.privileged()["object_pos"][2]
        env.place("carrot", [plate[0], plate[1], plate[2] + 0.03])
        obs = {"image": obs["image"], "state": env.state()}
        planner.command(obs, [])
        assert planner.trace[0].satisfied == frozenset({0})
        env.place("carrot", [0.33, 0.16, 0.03])
        planner.command(obs, [])
    finally:
        env.close()
    d = planner.trace[1]
    assert d.judgement == "undone" and "no longer true" in d.why and d.satisfied == frozenset()


def test_planner_is_deterministic_and_built_by_name():
    a, ra = run("full", lambda env: StillPolicy(), steps=60)
    b, rb = run("full", lambda env: StillPolicy(), steps=60)
    assert [d.reasoning for d in a.trace] == [d.reasoning for d in b.trace]
    assert ra.timeline() == rb.timeline()
    assert make_high_level("incontext:saycan").mode == "saycan"
    assert make_high_level("incontext:offline").perception.name == "vlm"  # the default
    assert make_high_level("incontext:offline:privileged").perception.name == "privileged"
    assert make_high_level("incontext:no-reasoning:vlm").mode == "no-reasoning"
    with pytest.raises(ValueError, match="unknown perception 'sam'"):
        make_high_level("incontext:offline:sam")
    with pytest.raises(ValueError, match="takes no perception"):
        make_high_level("incontext:vlm:privileged")
    with pytest.raises(ValueError, match="unknown in-context planner 'gpt'"):
        make_high_level("incontext:gpt")
    with pytest.raises(ValueError, match="unknown mode"):
        InContextPlanner("greedy")


class Scripted:
    """A perception that gives scripted scenes."""

    stats: dict = {}

    def __init__(self, scenes):
        self.scenes = scenes

    def reset(self, env):
        pass

    def scene(self, obs):
        return next(self.scenes)


def test_wrong_grasp_and_slip_are_judged_undone():
    """Scripted scenes (as the segmentation would show them): wrong object in hand, then the right
    one slips."""
    env, _ = put_env()
    try:
        px = lambda p: tuple(int(v) for v in env.project(np.array([p]))[0])  # noqa: E731
        carrot, corn, plate = (
            px([0.30, 0.12, 0.02]),
            px([0.36, -0.05, 0.02]),
            px([0.25, -0.10, 0.01]),
        )

        def box(p, r=6):
            return (p[0] - r, p[1] - r, p[0] + r, p[1] + r)

        def scene(grip, height, holding=None, carrot_at=carrot, corn_at=corn):
            objs = (
                SceneObject(0, "carrot", carrot_at, box(carrot_at), 0.001),
                SceneObject(1, "corn", corn_at, box(corn_at), 0.001),
                SceneObject(2, "plate", plate, box(plate, 30), 0.02),
            )
            return Scene(objs, px(grip), 0.2 if holding is not None else 1.0, holding, height)

        above_corn = [0.36, -0.05, 0.06]
        script = iter(
            [
                scene([0.30, 0.0, 0.15], 0.15),  # reach for the carrot
                scene(above_corn, 0.06, holding=1, corn_at=px(above_corn)),  # ... grasped the corn
                scene(
                    [0.30, 0.12, 0.08], 0.08, holding=0, carrot_at=px([0.30, 0.12, 0.08])
                ),  # carrot in hand
                scene([0.28, 0.0, 0.10], 0.10),
            ]
        )  # ... and dropped
        planner = InContextPlanner("full", perception=Scripted(script))
        planner.reset(env)
        for _ in range(4):
            parse(planner.command({}, []))
    finally:
        env.close()
    phases = [(d.phase, d.judgement) for d in planner.trace]
    assert phases == [("reach", ""), ("drop", "undone"), ("move", "progress"), ("reach", "undone")]
    assert "picked up the corn instead of the carrot" in planner.trace[1].why
    assert planner.trace[1].command in ("release the corn", "move up and open the gripper")
    assert (
        "slipped out" in planner.trace[3].why and planner.trace[3].style != planner.trace[2].style
    )
