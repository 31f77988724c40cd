"""The hooks: with a chooser the oracle, the in-context planner and the reasoner say the chosen
style; without, nothing changes."""

import numpy as np
import pytest

from steerlab.affordance import StyleChooser
from steerlab.affordance.restyle import style_tries
from steerlab.affordance.synthetic import synthetic_trials
from steerlab.commands import parse, style_of
from steerlab.control import Oracle, make_high_level, run_hierarchical
from steerlab.incontext import InContextPlanner
from steerlab.sim import SteerEnv, sample_task

REASONER = "data_samples/checkpoints/reasoner.pt"


class Still:
    def act(self, image, command, state):
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


def favouring(style: str) -> StyleChooser:
    """A chooser whose data say ``style`` works everywhere and nothing else does."""
    return StyleChooser().fit(
        synthetic_trials(40, rates=lambda s, st: 0.95 if st == style else 0.05)
    )


def put_episode(high, render=False, steps=40, query_every=10):
    task, layout = sample_task("put", np.random.default_rng(0))
    env = SteerEnv(task, render=render, max_steps=steps)
    try:
        return run_hierarchical(env, Still(), high, seed=0, layout=layout, query_every=query_every)
    finally:
        env.close()


def test_the_oracle_says_the_style_its_chooser_picks_even_when_stalled():
    oracle = Oracle("any", seed=0, chooser=favouring("trace"))
    put_episode(oracle)
    assert [r["style"] for r in oracle.log] == ["trace"] * 4 and [
        r["stalls"] for r in oracle.log
    ] == [0, 1, 2, 3]
    plain, none = Oracle("any", seed=0), Oracle("any", seed=0, chooser=None)
    put_episode(plain), put_episode(none)
    assert plain.log == none.log and [r["style"] for r in plain.log] == [
        "subtask",
        "point",
        "combination",
        "trace",
    ]
    restricted = Oracle("motion", seed=0, chooser=favouring("trace"))
    put_episode(restricted)
    assert {r["style"] for r in restricted.log} == {"motion"}  # a restriction wins over the chooser


def test_the_planner_asks_its_chooser_among_the_styles_its_phase_allows():
    planner = InContextPlanner("full", chooser=favouring("motion"))
    put_episode(planner, render=True)
    assert [d.style for d in planner.trace] == ["motion"] * 4
    assert "learned style chooser" in planner.trace[-1].reasoning
    traced = InContextPlanner(
        "full", chooser=favouring("trace")
    )  # the planner has no traces: the next best
    put_episode(traced, render=True, steps=20)
    assert all(d.style in ("subtask", "point", "motion", "combination") for d in traced.trace)


def test_names_with_a_learned_suffix_load_the_chooser(tmp_path):
    path = favouring("point").save(tmp_path / "chooser.json")
    oracle = make_high_level(f"oracle:learned={path}", seed=4)
    assert isinstance(oracle, Oracle) and oracle.style == "any" and oracle.chooser.trials == 200
    planner = make_high_level(f"incontext:offline:learned={path}")
    assert (
        isinstance(planner, InContextPlanner)
        and planner.mode == "full"
        and planner.chooser is not None
    )
    assert make_high_level("oracle").chooser is None
    with pytest.raises(ValueError, match="cannot take a style chooser"):
        make_high_level(f"task:learned={path}")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        make_high_level(f"oracle:learned={tmp_path / 'missing.json'}")


@pytest.fixture(scope="module")
def reasoner():
    import torch

    from steerlab.reasoner import Reasoner

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # token-by-token decoding: more threads only fight over the cores
    yield Reasoner.load(REASONER)
    torch.set_num_threads(threads)


def test_style_tries_split_the_reasoner_s_templates_by_style(reasoner):
    tries = style_tries(reasoner)
    assert {"subtask", "point"} <= set(tries) and style_tries(reasoner) is tries  # cached


def test_the_reasoner_rewrites_its_command_in_the_chosen_style(reasoner):
    from steerlab.reasoner import ReasonerHighLevel

    high = ReasonerHighLevel(reasoner, seed=0, chooser=favouring("point"))
    put_episode(high, render=True, steps=1)
    assert [style_of(parse(r["command"])) for r in high.log] == ["point"], high.log
    plain = ReasonerHighLevel(reasoner, seed=0)
    put_episode(plain, render=True, steps=1)
    unchanged = ReasonerHighLevel(reasoner, seed=0, chooser=None)
    put_episode(unchanged, render=True, steps=1)
    assert plain.log == unchanged.log
