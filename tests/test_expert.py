"""Scripted expert: success on a small seeded sample, subtask records, determinism and variation."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from steerlab.expert import SUBTASKS, ScriptedExpert, plan
from steerlab.sim.env import SteerEnv
from steerlab.sim.tasks import FAMILIES, SPLIT_FAMILIES, sample_task


def rollout(family, seed, split="in_distribution"):
    rng = np.random.default_rng(seed)
    task, layout = sample_task(family, rng, split)
    env = SteerEnv(task, render=False)
    env.reset(seed=seed, options={"layout": layout})
    expert = ScriptedExpert(rng)
    expert.reset(env)
    actions, subtasks, info = [], [], {}
    for _ in range(env.max_steps):
        actions.append(expert.act(env))
        subtasks.append(expert.subtask)  # the subtask of the action just produced
        _, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated or expert.done:
            break
    env.close()
    return np.array(actions), subtasks, info


@pytest.mark.parametrize("family", FAMILIES)
def test_expert_succeeds_on_a_small_sample(family):
    results = [rollout(family, seed)[2]["success"] for seed in range(3)]
    assert sum(r["success"] for r in results) >= 2, results
    if family != "reach":
        assert all(r["partial"] for r in results)


@pytest.mark.parametrize("split", ["motion", "spatial", "semantic", "challenge"])
def test_expert_handles_the_generalisation_splits(split):
    for family in SPLIT_FAMILIES[split]:
        wins = [rollout(family, seed, split)[2]["success"]["success"] for seed in range(2)]
        assert any(wins), (family, split)


def test_subtasks_follow_the_pick_place_order():
    actions, subtasks, info = rollout("put", 1)
    names = [s["name"] for s in subtasks]
    assert set(names) <= set(SUBTASKS)
    firsts = [n for k, n in enumerate(names) if k == 0 or names[k - 1] != n]
    assert firsts[:7] == ["reach", "grasp", "lift", "move", "place", "release", "retreat"]
    assert all(s["object"] == subtasks[0]["object"] for s in subtasks)
    closed = actions[:, 6] < 0.5
    assert closed.any() and all(
        names[k] in ("grasp", "lift", "move", "place") for k in np.flatnonzero(closed)
    )
    assert np.abs(actions[:, :3]).max() <= 0.05 and np.abs(actions[:, 3:6]).max() <= 0.25


def test_multi_step_plans_name_each_pick_place():
    _, subtasks, info = rollout("only_on_plate", 2)
    moved = []
    for s in subtasks:
        if s["name"] == "grasp" and (not moved or moved[-1] != s["object"]):
            moved.append(s["object"])
    assert len(moved) >= 2 and info["success"]["success"]
    assert {s["target"] for s in subtasks if s["name"] == "release"} >= {"table", "plate"}


def test_same_seed_same_demo_and_seeds_vary():
    a, _, _ = rollout("put", 4)
    b, _, _ = rollout("put", 4)
    assert np.array_equal(a, b)
    lengths = {len(rollout("put", 4 + k)[0]) for k in range(4)}
    assert len(lengths) > 1  # demos are not all alike


def test_act_before_reset_and_plan_contents():
    with pytest.raises(RuntimeError, match="reset"):
        ScriptedExpert(0).act(None)
    task, layout = sample_task("sort", np.random.default_rng(0))
    env = SteerEnv(task, render=False)
    env.reset(seed=0, options={"layout": layout})
    subgoals = plan(task, env.world_state())
    assert [g.obj for g in subgoals] == list(task.objects)
    assert {g.dest[1] for g in subgoals} <= {task.target, task.second_target}
    env.close()


def test_compact_objects_are_grasped_without_turning_and_long_ones_across():
    """Blocks fit the open hand at any yaw, so the expert only turns for long objects (or
    crowding)."""
    stack_turns = [np.abs(rollout("stack", seed)[0][:, 5]).sum() for seed in range(3)]
    assert max(stack_turns) < 1e-6, stack_turns
    put_turns = [np.abs(rollout("put", seed)[0][:, 5]).sum() for seed in range(6)]
    assert max(put_turns) > 0.1, put_turns
