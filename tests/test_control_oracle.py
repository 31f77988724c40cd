"""The scripted oracle: subtask tracking, style restriction, cadence, determinism, training-like
commands."""

import numpy as np
import pytest

from steerlab.commands import parse, style_of
from steerlab.commands.generate import TRACE_POINTS
from steerlab.control import ORACLE_STYLES, Oracle, make_high_level, run_hierarchical
from steerlab.expert import ScriptedExpert
from steerlab.sim import SteerEnv, sample_task


class ExpertPolicy:
    """A low level that ignores the command and runs the scripted expert (a perfect follower)."""

    def __init__(self, env, seed):
        self.env, self.seed = env, seed

    def act(self, image, command, state):
        if self.env.steps == 0:
            self.expert = ScriptedExpert(np.random.default_rng(self.seed))
            self.expert.reset(self.env)
        return self.expert.act(self.env)


def rollout(family="put", split="in_distribution", style="any", seed=0, min_gap=10):
    task, layout = sample_task(family, np.random.default_rng(seed), split=split)
    env = SteerEnv(task, render=False)
    oracle = Oracle(style, seed=seed, min_gap=min_gap)
    out = run_hierarchical(
        env, ExpertPolicy(env, seed), oracle, seed=seed, layout=layout, query_every=min_gap
    )
    env.close()
    return out, oracle


def test_unknown_style_and_bad_gap_are_refused():
    with pytest.raises(ValueError, match="unknown style 'pointy'"):
        Oracle("pointy")
    with pytest.raises(ValueError, match="min_gap"):
        Oracle("any", min_gap=0)
    assert make_high_level("oracle:motion", seed=3).style == "motion"
    assert make_high_level("oracle", seed=3).style == "any"


@pytest.mark.parametrize("family", ["put", "move_near", "stack"])
def test_phase_follows_the_experts_subtasks(family):
    """Queried every step beside the expert, the oracle names the expert's subtask nearly always."""
    task, layout = sample_task(family, np.random.default_rng(0))
    env = SteerEnv(task, render=False)
    env.reset(seed=0, options={"layout": layout})
    expert = ScriptedExpert(np.random.default_rng(0))
    expert.reset(env)
    oracle = Oracle(seed=0, min_gap=1)
    oracle.reset(env)
    pairs = []
    while not expert.done and env.steps < env.max_steps:
        phase, _ = oracle.phase()
        env.step(expert.act(env))
        pairs.append((expert.subtask["name"], phase.skill if phase else None))
    env.close()
    # boundaries may differ by a step or two (the oracle reads the state before the action)
    experts = [a for a, _ in pairs]
    agree = [b in experts[max(0, t - 2) : t + 3] for t, (_, b) in enumerate(pairs) if b is not None]
    assert len(agree) >= 20 and np.mean(agree) >= 0.9, pairs
    seen = [b for _, b in pairs if b]
    assert [s for i, s in enumerate(seen) if i == 0 or s != seen[i - 1]][:4] == [
        "reach",
        "grasp",
        "lift",
        "move",
    ]


@pytest.mark.parametrize("style", [s for s in ORACLE_STYLES if s not in ("any", "task")])
def test_a_restricted_oracle_speaks_only_its_style(style):
    out, oracle = rollout(style=style, seed=1)
    said = [q for q in out.queries if q.text is not None]
    assert said and all(q.valid for q in said)
    allowed = {"trace", "point"} if style == "trace_point" else {style}
    assert {style_of(parse(q.text)) for q in said} <= allowed
    assert [r["style"] for r in oracle.log] and {r["style"] for r in oracle.log} <= allowed


def test_task_style_says_the_instruction_once():
    out, _ = rollout(style="task", seed=2)
    said = [q.text for q in out.queries if q.text is not None]
    assert len(said) == 1 and said[0] == sample_task("put", np.random.default_rng(2))[0].instruction


def test_cadence_and_silence_when_nothing_changed():
    out, oracle = rollout(style="any", seed=0, min_gap=10)
    steps = [r["step"] for r in oracle.log]
    assert all(b - a >= 10 for a, b in zip(steps, steps[1:]))
    # with a perfect follower some queries find nothing new to say
    assert any(q.text is None for q in out.queries)
    # a gap shorter than the loop's query interval is still honoured
    task, layout = sample_task("put", np.random.default_rng(0))
    env = SteerEnv(task, render=False)
    o = Oracle("motion", seed=0, min_gap=10)
    run_hierarchical(env, ExpertPolicy(env, 0), o, seed=0, layout=layout, query_every=3)
    env.close()
    steps = [r["step"] for r in o.log]
    assert len(steps) >= 2 and all(b - a >= 10 for a, b in zip(steps, steps[1:]))


def test_same_seed_same_commands_other_seed_other_words():
    a = [q.text for q in rollout(style="any", seed=4)[0].queries]
    b = [q.text for q in rollout(style="any", seed=4)[0].queries]
    assert a == b
    task, layout = sample_task("put", np.random.default_rng(4))
    env = SteerEnv(task, render=False)
    c = run_hierarchical(env, ExpertPolicy(env, 4), Oracle("any", seed=5), seed=4, layout=layout)
    env.close()
    assert [q.text for q in c.queries] != a


def test_commands_are_grounded_like_the_training_pools():
    """Points sit on the object's pixel, traces start at the gripper's pixel with 3-5 points."""
    task, layout = sample_task("put", np.random.default_rng(3))
    env = SteerEnv(task, render=False)
    env.reset(seed=3, options={"layout": layout})
    for style in ("point", "trace"):
        oracle = Oracle(style, seed=3)
        oracle.reset(env)
        cmd = parse(oracle.command({"state": env.state()}, []))
        priv = env.privileged()
        if style == "point":
            i = env.object_names.index(task.objects[0])
            assert cmd.point == tuple(int(v) for v in priv["object_pixels"][i])
        else:
            assert cmd.points[0] == tuple(int(v) for v in priv["gripper_pixel"])
            assert 2 <= len(cmd.points) <= TRACE_POINTS[1]  # 3-5 drawn, consecutive repeats dropped
    env.close()


@pytest.mark.parametrize(
    "split, skill, style",
    [
        ("in_distribution", "reach", "subtask"),
        ("semantic", "reach", "point"),
        ("spatial", "move", "point"),
        ("motion", "move", "trace"),
    ],
)
def test_any_style_fits_the_situation(split, skill, style):
    """Subtasks for familiar parts, points for held-out objects and for the one of two
    look-alikes, traces for heights."""
    _, oracle = rollout(split=split, style="any", seed=0)
    first = next(r for r in oracle.log if r["skill"] == skill)
    assert first["style"] == style, oracle.log


def test_a_stalled_policy_hears_a_more_specific_style():
    class Still:
        def act(self, image, command, state):
            return np.array([0, 0, 0, 0, 0, 0, 1.0])

    task, layout = sample_task("put", np.random.default_rng(0))
    env = SteerEnv(task, render=False, max_steps=40)
    oracle = Oracle("any", seed=0)
    out = run_hierarchical(env, Still(), oracle, seed=0, layout=layout)
    env.close()
    assert [r["stalls"] for r in oracle.log] == [0, 1, 2, 3]
    assert [r["style"] for r in oracle.log] == ["subtask", "point", "combination", "trace"]
    assert len({q.text for q in out.queries}) == 4
