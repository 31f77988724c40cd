"""Task specs, sampling and the success predicates on hand-placed states."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from steerlab.sim import tasks
from steerlab.sim.catalog import COLOURS, HELD_OUT_NAMES, colour_of, get_spec
from steerlab.sim.env import SteerEnv
from steerlab.sim.scene import Layout
from steerlab.sim.tasks import (
    CHALLENGES,
    FAMILIES,
    SPLIT_FAMILIES,
    TaskSpec,
    evaluate,
    make_task,
    sample_layout,
    sample_task,
    start_world,
)


def _settled(env, name, xy, z_above_surface_of=None, yaw=0.0):
    """Place ``name`` resting at ``xy``: on the table, or on the support body named."""
    spec = env.instances[env.object_names.index(name)].spec
    z = spec.half_extents[2]
    if z_above_surface_of is not None:
        j = env.object_names.index(z_above_surface_of)
        sup = env.instances[j].spec
        z += env.data.xpos[env.model.body(z_above_surface_of).id, 2] + sup.surface
    env.place(name, [xy[0], xy[1], z + 0.001], yaw)


@pytest.mark.parametrize("target", ["plate", "towel", "bowl", "pot"])
def test_put_success_needs_footprint_and_small_gap(target):
    env = SteerEnv(make_task("put", ["carrot"], target), render=False)
    env.reset(seed=0)
    t = env.data.xpos[env.model.body(target).id].copy()
    _settled(env, "carrot", t[:2], z_above_surface_of=target)
    for _ in range(2):
        env.step(np.r_[np.zeros(6), 1.0])  # let it rest
    assert env.world_state().bottom[0] > 0
    result = evaluate(env.task, env.world_state())
    assert result["success"] and not result["partial"] and result["moved_correct"]
    # beside the footprint: fails
    r = get_spec(target).radius
    _settled(env, "carrot", t[:2] + [0.0, r + 0.08])
    assert not evaluate(env.task, env.world_state())["success"]
    # over the footprint but high in the air: fails
    env.place("carrot", [t[0], t[1], 0.2])
    assert not evaluate(env.task, env.world_state())["success"]
    env.close()


def test_stack_move_near_and_reach_predicates():
    env = SteerEnv(
        make_task("stack", ["green_block", "yellow_block"], "yellow_block"), render=False
    )
    env.reset(seed=1)
    y = env.data.xpos[env.model.body("yellow_block").id].copy()
    env.place("green_block", [y[0] + 0.01, y[1], y[2] + 0.02 + 0.018 + 0.001])
    assert evaluate(env.task, env.world_state())["success"]
    env.place(
        "green_block", [y[0] + 0.03, y[1], y[2] + 0.02 + 0.018 + 0.001]
    )  # off the 40 mm block
    assert not evaluate(env.task, env.world_state())["success"]
    env.close()

    for side, dy, ok in (
        ("left", 0.10, True),
        ("right", 0.10, False),
        ("right", -0.10, True),
        ("left", 0.20, False),
    ):
        env = SteerEnv(make_task("move_near", ["corn"], "plate", side=side), render=False)
        env.reset(seed=2)
        p = env.data.xpos[env.model.body("plate").id].copy()
        env.place("plate", [0.30, 0.0, p[2]])
        _settled(env, "corn", [0.30, dy])
        assert evaluate(env.task, env.world_state())["success"] is ok, (side, dy)
        env.close()

    env = SteerEnv(make_task("reach", ["mushroom", "carrot"]), render=False)
    env.reset(seed=3)
    assert not evaluate(env.task, env.world_state())["success"]
    tool = env.world_state().tool_pos
    env.place("mushroom", tool - [0, 0, 0.02])
    assert evaluate(env.task, env.world_state())["success"]
    env.close()


def test_only_on_plate_and_sort_predicates():
    env = SteerEnv(make_task("only_on_plate", ["carrot", "green_block"], "plate"), render=False)
    env.reset(seed=4)
    p = env.data.xpos[env.model.body("plate").id].copy()
    ws = env.world_state()
    assert not evaluate(env.task, ws)["success"]
    _settled(env, "carrot", p[:2], z_above_surface_of="plate")
    _settled(env, "green_block", p[:2] + [0.0, 0.03], z_above_surface_of="plate")
    assert evaluate(env.task, env.world_state())["progress"] == pytest.approx(0.5)
    _settled(env, "green_block", [0.2, -0.14])
    if np.hypot(*(p[:2] - [0.2, -0.14])) > 0.1:
        assert evaluate(env.task, env.world_state())["success"]
    env.close()

    env = SteerEnv(make_task("sort", ["carrot", "green_block"], "bowl", "pot"), render=False)
    env.reset(seed=5)
    bowl = env.data.xpos[env.model.body("bowl").id].copy()
    pot = env.data.xpos[env.model.body("pot").id].copy()
    _settled(env, "carrot", pot[:2], z_above_surface_of="pot")  # food in the wrong container
    _settled(env, "green_block", bowl[:2], z_above_surface_of="bowl")
    assert evaluate(env.task, env.world_state())["progress"] == 0.0
    _settled(env, "carrot", bowl[:2] + [0.0, 0.03], z_above_surface_of="bowl")
    _settled(env, "green_block", pot[:2], z_above_surface_of="pot")
    assert evaluate(env.task, env.world_state())["success"]
    env.close()


@pytest.mark.parametrize("split", list(SPLIT_FAMILIES))
def test_sampling_is_seeded_and_valid(split):
    for family in SPLIT_FAMILIES[split]:
        a, la = sample_task(family, np.random.default_rng(7), split)
        b, lb = sample_task(family, np.random.default_rng(7), split)
        assert a == b and la.poses == lb.poses and la.start == lb.start
        assert a.instruction == a.instruction.lower() and a.split == split
        names_in_text = [n for n in HELD_OUT_NAMES if n in a.instruction]
        assert bool(names_in_text) == (split == "semantic")
        assert TaskSpec.from_dict(a.to_dict()) == a
    task, layout = sample_task("put", np.random.default_rng(0), "motion")
    assert task.raised and layout.pedestal is not None
    task, layout = sample_task("put", np.random.default_rng(0), "spatial")
    assert layout.poses[f"{task.target}_left"][1] > layout.poses[f"{task.target}_right"][1]
    assert f"the {task.side} {task.target}" in task.instruction


def test_instructions_follow_templates():
    assert make_task("put", ["carrot"], "pot").instruction == "put the carrot in the pot"
    assert make_task("put", ["spoon"], "towel").instruction == "put the spoon on the towel"
    assert (
        make_task("move_near", ["carrot"], "plate", side="left").instruction
        == "move the carrot to the left of the plate"
    )
    assert (
        make_task("stack", ["green_block", "yellow_block"], "yellow_block").instruction
        == "stack the green block on the yellow block"
    )
    assert (
        make_task("only_on_plate", ["carrot", "mushroom"], "plate").instruction
        == "make the carrot the only object on the plate"
    )
    assert set(FAMILIES) == {"put", "move_near", "reach", "stack", "only_on_plate", "sort"}


def test_bad_task_specs_raise():
    with pytest.raises(ValueError, match="valid names"):
        make_task("put", ["rubber_duck"], "plate")
    with pytest.raises(ValueError, match="unknown family"):
        sample_task("juggle", np.random.default_rng(0))
    with pytest.raises(ValueError, match="split"):
        sample_task("sort", np.random.default_rng(0), "motion")
    with pytest.raises(ValueError, match="lowercase"):
        TaskSpec("reach", ("carrot",), None, None, "Reach for the carrot")


def _object_rgba(env, name):
    """The rgba of every geom of body ``name`` (k, 4)."""
    return env.model.geom_rgba[env.model.geom_bodyid == env.model.body(name).id]


def test_challenge_sampling_draws_both_kinds_of_look_alike_scene():
    kinds = set()
    for seed in range(24):
        task, layout = sample_task("put", np.random.default_rng(seed), "challenge")
        again, layout2 = sample_task("put", np.random.default_rng(seed), "challenge")
        assert task == again and layout.poses == layout2.poses
        kinds.add(task.challenge)
        main = task.objects[0]
        if task.challenge == "same_colour":
            assert len(task.objects) == 3 and task.instruction.startswith(
                f"put the {main.replace('_', ' ')} "
            )
            assert all(
                colour_of(n) in (None, task.tint) for n in task.objects
            )  # no "green block" painted yellow
        else:
            colour, base = main.split("_", 1)
            twin = f"{({*COLOURS} - {colour}).pop()}_{base}"
            assert task.tint is None and twin in task.objects[1:]
            assert f"put the {colour} {base.replace('_', ' ')} " in task.instruction
        words = set(task.instruction.split())
        assert not words & set(HELD_OUT_NAMES)
    assert kinds == set(CHALLENGES)
    assert all(
        sample_task(f, np.random.default_rng(s))[0].challenge is None
        for f in FAMILIES
        for s in range(6)
    )


def test_same_colour_scene_paints_every_graspable_object_and_no_target():
    task = make_task(
        "put", ["carrot", "spoon", "green_block"], "towel", split="challenge", tint="green"
    )
    assert task.instruction == "put the carrot on the towel" and task.challenge == "same_colour"
    env = SteerEnv(task, image_size=64)
    obs, _ = env.reset(seed=0)
    shade = np.array([*(0.6 * c for c in COLOURS["green"][:3]), 1.0])
    for name in task.objects:
        rgba = _object_rgba(env, name)
        assert all(
            np.allclose(r, COLOURS["green"], atol=1e-6) or np.allclose(r, shade, atol=1e-6)
            for r in rgba
        ), name
    towel = get_spec("towel")
    assert np.allclose(_object_rgba(env, "towel"), towel.rgba)
    seg = env.segmentation()
    for k, name in enumerate(task.objects):  # the rendered pixels are green too
        r, g, b = obs["image"][seg == k].mean(0)
        assert g > r + 20 and g > b + 20, (name, r, g, b)
    env.close()


def test_twin_scene_renders_two_colours_and_success_needs_the_named_twin():
    task = make_task("put", ["green_spoon", "yellow_spoon"], "plate", split="challenge")
    assert task.instruction == "put the green spoon on the plate" and task.challenge == "twin"
    env = SteerEnv(task, image_size=64)
    obs, _ = env.reset(seed=3)
    seg = env.segmentation()
    green, yellow = (obs["image"][seg == k].mean(0) for k in (0, 1))
    assert yellow[0] > green[0] + 60  # yellow has red in it, green does not
    p = env.data.xpos[env.model.body("plate").id].copy()
    _settled(env, "yellow_spoon", p[:2], z_above_surface_of="plate")
    env.step(np.r_[np.zeros(6), 1.0])
    wrong = evaluate(task, env.world_state())
    assert not wrong["success"] and not wrong["moved_correct"]
    _settled(env, "yellow_spoon", [0.22, -0.14])
    _settled(env, "green_spoon", p[:2], z_above_surface_of="plate")
    env.step(np.r_[np.zeros(6), 1.0])
    assert evaluate(task, env.world_state())["success"]
    env.close()


def test_bad_challenge_specs_raise():
    with pytest.raises(ValueError, match="challenge task needs"):
        make_task("put", ["carrot", "spoon"], "plate", split="challenge")
    with pytest.raises(ValueError, match="challenge task needs"):  # one coloured spoon is no twin
        make_task("put", ["green_spoon", "carrot"], "plate", split="challenge")
    with pytest.raises(ValueError, match="belongs to the challenge split"):
        make_task("put", ["carrot"], "plate", tint="green")
    with pytest.raises(ValueError, match="belongs to the challenge split"):
        make_task("put", ["green_spoon", "yellow_spoon"], "plate")
    with pytest.raises(
        ValueError, match="challenge task needs"
    ):  # the catalogue's blocks are no colour variants
        make_task("put", ["green_block", "yellow_block"], "plate", split="challenge")
    with pytest.raises(ValueError, match="tint must be"):
        make_task("put", ["carrot"], "plate", split="challenge", tint="red")
    with pytest.raises(ValueError, match="other than the tint"):
        make_task("put", ["yellow_block", "carrot"], "plate", split="challenge", tint="green")
    with pytest.raises(ValueError, match="split 'challenge'"):
        sample_task("stack", np.random.default_rng(0), "challenge")


def _beside(side: str, dy: float) -> tuple:
    """A move_near task (corn beside the plate), a layout with the corn ``dy`` m left of it."""
    task = make_task("move_near", ["corn"], "plate", side=side)
    plate, corn = get_spec("plate"), get_spec("corn")
    poses = {
        "plate": (0.30, 0.0, plate.half_extents[2] + 0.001, 0.0),
        "corn": (0.30, dy, corn.half_extents[2] + 0.001, 0.0),
    }
    return task, Layout(poses=poses)


@pytest.mark.parametrize("side, dy, ok", [("left", 0.10, True), ("right", 0.10, False)])
def test_start_world_reads_a_layout_as_the_reset_places_it(side, dy, ok):
    task, layout = _beside(side, dy)
    assert evaluate(task, start_world(task, layout))["success"] is ok
    env = SteerEnv(task, render=False)
    _, info = env.reset(seed=0, options={"layout": layout})
    env.close()
    assert info["success"]["success"] is ok  # physics settles it the same way


def test_sample_layout_draws_again_while_the_start_already_satisfies_the_task(monkeypatch):
    task, solved = _beside("left", 0.10)
    _, open_ = _beside("left", 0.25)
    draws = iter([solved, solved, open_])
    monkeypatch.setattr(tasks, "_layout_once", lambda task, rng: next(draws))
    assert sample_layout(task, np.random.default_rng(0)) is open_
    monkeypatch.setattr(tasks, "_layout_once", lambda task, rng: solved)
    with pytest.raises(RuntimeError, match="already satisfied the task"):
        sample_layout(task, np.random.default_rng(0), tries=3)


@pytest.mark.parametrize("family", FAMILIES)
def test_no_sampled_start_satisfies_its_task(family):
    for seed in range(200):
        task, layout = sample_task(family, np.random.default_rng(seed))
        assert not evaluate(task, start_world(task, layout))["success"], (family, seed)


def test_no_move_near_episode_starts_solved_after_physics_settles():
    """The layout check agrees with the env (seeds 3 and 17 started solved before it existed)."""
    for seed in range(100):
        task, layout = sample_task("move_near", np.random.default_rng(seed))
        env = SteerEnv(task, render=False)
        _, info = env.reset(seed=seed, options={"layout": layout})
        env.close()
        assert not info["success"]["success"], seed
