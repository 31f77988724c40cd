"""The hierarchical loop: query cadence, grammar gate, last-valid-command rule."""

import numpy as np
import pytest

from steerlab.control import FixedCommand, make_high_level, run_hierarchical
from steerlab.sim import SteerEnv, sample_task


class EchoPolicy:
    """Moves left on 'move left', right on 'move right', stays otherwise; logs commands."""

    def __init__(self):
        self.seen = []

    def act(self, image, command, state):
        self.seen.append(command)
        dy = {"move left": 0.01, "move right": -0.01}.get(command, 0.0)
        return np.array([0, dy, 0, 0, 0, 0, 1.0])


class Script:
    def __init__(self, texts):
        self.texts = texts

    def reset(self, env):
        self.i = 0

    def command(self, obs, history):
        text = self.texts[self.i % len(self.texts)]
        self.i += 1
        return text


@pytest.fixture
def env():
    task, layout = sample_task("reach", np.random.default_rng(0))
    env = SteerEnv(task, max_steps=12)
    env.layout = layout
    yield env
    env.close()


def test_queries_every_n_steps_and_refuses_bad_commands(env):
    policy = EchoPolicy()
    out = run_hierarchical(
        env,
        policy,
        Script(["move left", "move [300, 2", "move right"]),
        seed=0,
        layout=env.layout,
        query_every=4,
    )
    assert [q.step for q in out.queries] == [0, 4, 8]
    assert [q.valid for q in out.queries] == [True, False, True]
    assert out.refused == 1 and "unclosed" in out.queries[1].error
    # the refused command never reached the policy: steps 4..7 kept "move left"
    assert policy.seen == ["move left"] * 8 + ["move right"] * 4
    assert out.path.shape == (13, 7)
    assert out.path[8, 1] > out.path[0, 1] and out.path[12, 1] < out.path[8, 1]


def test_task_high_level_issues_the_instruction_once(env):
    policy = EchoPolicy()
    out = run_hierarchical(
        env, policy, make_high_level("task"), seed=0, layout=env.layout, query_every=5
    )
    assert set(policy.seen) == {env.task.instruction}
    assert [q.text for q in out.queries] == [env.task.instruction, None, None]


def test_bad_arguments():
    with pytest.raises(ValueError, match="known"):
        make_high_level("psychic")
    with pytest.raises(ValueError, match="query_every"):
        run_hierarchical(None, None, FixedCommand("x"), seed=0, query_every=0)
