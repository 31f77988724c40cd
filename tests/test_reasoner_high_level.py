"""The reasoner high level: bad answers never reach the policy, every fallback is counted, the
factory builds it."""

import numpy as np
import pytest
from reasoner_tiny import make_folder, train_tiny

from steerlab.control import make_high_level, run_hierarchical
from steerlab.reasoner import Decoded, ReasonerHighLevel
from steerlab.sim import SteerEnv, sample_task


class Scripted:
    """Stands in for a `Reasoner`: answers the given texts in turn."""

    with_rationale = True

    def __init__(self, texts):
        self.texts, self.i = texts, 0

    def answer(self, image, task, state=None, generator=None, temperature=1.0, constrained=True):
        text = self.texts[self.i % len(self.texts)]
        self.i += 1
        return Decoded(command="", rationale=None, text=text)


class EchoPolicy:
    def __init__(self):
        self.seen = []

    def act(self, image, command, state):
        self.seen.append(command)
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


class FakeEnv:
    class task:
        instruction = "put the carrot on the plate"


IMAGE = np.zeros((8, 8, 3), np.uint8)


def test_greedy_answer_is_used_when_it_parses():
    high = ReasonerHighLevel(Scripted(["RATIONALE: go\nCOMMAND: move left"]))
    high.reset(FakeEnv)
    assert high.command({"image": IMAGE}, []) == "move left"
    assert high.stats["greedy"] == 1 and high.stats["queries"] == 1
    assert high.log == [
        {
            "query": 0,
            "source": "greedy",
            "rationale": None,
            "command": "move left",
            "text": "RATIONALE: go\nCOMMAND: move left",
        }
    ]


def test_missing_or_unparseable_commands_fall_back_and_are_counted():
    high = ReasonerHighLevel(
        Scripted(
            ["RATIONALE: only thoughts", "COMMAND: move [300, 2", "COMMAND: close the gripper"]
        ),
        samples=2,
    )
    high.reset(FakeEnv)
    assert high.command({"image": IMAGE}, []) == "close the gripper"
    assert (high.stats["no_command"], high.stats["unparsed"], high.stats["sampled"]) == (1, 1, 1)
    none_good = ReasonerHighLevel(Scripted(["no command at all"]), samples=1)
    none_good.reset(FakeEnv)
    assert none_good.command({"image": IMAGE}, []) == FakeEnv.task.instruction
    assert none_good.stats["task_fallback"] == 1 and none_good.stats["no_command"] == 2
    assert none_good.log[0]["source"] == "task_fallback"
    with pytest.raises(ValueError, match="samples"):
        ReasonerHighLevel(Scripted([""]), samples=-1)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return train_tiny(make_folder(tmp_path_factory), tmp_path_factory.mktemp("ckpt") / "r.pt")


def test_factory_builds_it_and_the_loop_only_sees_valid_commands(ckpt):
    with pytest.raises(ValueError, match="checkpoint"):
        make_high_level("reasoner:")
    high = make_high_level(f"reasoner:{ckpt}", seed=3)
    assert isinstance(high, ReasonerHighLevel) and high.seed == 3
    task, layout = sample_task("reach", np.random.default_rng(0))
    env = SteerEnv(task, max_steps=10)
    try:
        policy = EchoPolicy()
        out = run_hierarchical(env, policy, high, seed=0, layout=layout, query_every=5)
    finally:
        env.close()
    assert [q.step for q in out.queries] == [0, 5] and out.refused == 0
    assert [row["command"] for row in high.log] == [q.text for q in out.queries]
    assert (
        high.stats["queries"]
        == 2
        == sum(high.stats[k] for k in ("greedy", "sampled", "task_fallback"))
    )
    assert len(policy.seen) == 10 and set(policy.seen) <= {row["command"] for row in high.log}
