"""Task specs, sampling and the success predicates on hand-placed states."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from steerlab.sim.catalog import HELD_OUT_NAMES, get_spec
from steerlab.sim.env import SteerEnv
from steerlab.sim.tasks import FAMILIES, SPLIT_FAMILIES, TaskSpec, evaluate, make_task, sample_task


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
    env = SteerEnv(make_task("stack", ["green_block", "yellow_block"], "yellow_block"), render=False)
    env.reset(seed=1)
    y = env.data.xpos[env.model.body("yellow_block").id].copy()
    env.place("green_block", [y[0] + 0.01, y[1], y[2] + 0.02 + 0.018 + 0.001])
    assert evaluate(env.task, env.world_state())["success"]
    env.place("green_block", [y[0] + 0.03, y[1], y[2] + 0.02 + 0.018 + 0.001])  # off the 40 mm block
    assert not evaluate(env.task, env.world_state())["success"]
    env.close()

    for side, dy, ok in (("left", 0.10, True), ("right", 0.10, False), ("right", -0.10, True), ("left", 0.20, False)):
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
    assert make_task("move_near", ["carrot"], "plate", side="left").instruction == "move the carrot to the left of the plate"
    assert make_task("stack", ["green_block", "yellow_block"], "yellow_block").instruction == "stack the green block on the yellow block"
    assert make_task("only_on_plate", ["carrot", "mushroom"], "plate").instruction == "make the carrot the only object on the plate"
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
