"""Affordance data: seeded states, one trial per style from the same state, the row schema, resume,
bad files."""

import json

import numpy as np
import pytest

from steerlab.affordance import (
    AffordanceDataError,
    Situation,
    StateSpec,
    StyleChooser,
    collect_affordances,
    make_states,
    read_affordances,
    rollouts,
    run_state,
    trial_settings,
    trials,
)
from steerlab.control import controller_key, runner


class StillPolicy:
    """Stands in for the steerable policy: holds still with the gripper open (or closed); refuses
    long commands."""

    def __init__(self, grip=1.0, words=("carrot", "plate")):
        self.grip, self.seen = grip, []
        self.command_tokenizer = type("Tok", (), {"words": list(words)})()

    def encode_command(self, text):
        if len(text.split()) > 12:
            raise ValueError("too long")
        return np.zeros(1)

    def act(self, image, command, state):
        self.seen.append(command)
        return np.array([0, 0, 0, 0, 0, 0, self.grip])


@pytest.fixture
def still(monkeypatch, tmp_path):
    policy = StillPolicy()
    monkeypatch.setattr(runner, "cached_policy", lambda path, *settings: policy)
    ckpt = tmp_path / "policy.pt"
    ckpt.write_bytes(b"a stand-in checkpoint")
    return policy, ckpt


def test_states_are_seeded_and_cover_splits_skills_and_warm_ups():
    a, b = make_states(48, seed=5), make_states(48, seed=5)
    assert a == b and len({s.name for s in a}) == 48
    assert {s.split for s in a} == {"in_distribution", "motion", "spatial", "semantic"}
    assert {s.skill for s in a} == set(rollouts.SKILLS)
    assert 0 < sum(s.warm is not None for s in a) < 48
    assert all(s.warm is None for s in make_states(6, warm_fraction=0.0))
    assert {s.split for s in make_states(4, splits="spatial")} == {"spatial"}
    for bad in ({"n": 0}, {"n": 3, "warm_fraction": 2.0}, {"n": 3, "splits": ["mars"]}):
        with pytest.raises(ValueError):
            make_states(**bad)


def test_a_state_gives_one_trial_per_style_from_the_same_situation(still, tmp_path):
    policy, ckpt = still
    settings = trial_settings(ckpt, arms=("subtask", "point"), steps=3)
    row = run_state(StateSpec("put", "spatial", 7, "reach"), settings)
    assert [t["style"] for t in row["trials"]] == ["subtask", "point"]
    (tmp_path / "rows.jsonl").write_text(json.dumps(row) + "\n")
    assert read_affordances(tmp_path / "rows.jsonl")[0]["state"] == "put/spatial/7/reach/-"
    situations = [Situation.from_dict(t["situation"]) for t in row["trials"]]
    assert (
        situations[0] == situations[1] and situations[0].skill == "reach" and situations[0].relation
    )
    assert all(
        t["success"] is False and t["steps"] == 3 and t["prefix"] == 0 for t in row["trials"]
    )
    assert (
        row["trials"][0]["rule_style"] == "subtask"
    )  # the oracle's rule for reaching a familiar object
    assert policy.seen[:3] == [row["trials"][0]["command"]] * 3


def test_opening_the_gripper_finishes_a_release_and_a_closed_one_does_not(still, monkeypatch):
    _, ckpt = still
    settings = trial_settings(ckpt, arms=("motion",), steps=4)
    spec = StateSpec("put", "in_distribution", 3, "release")
    opened = run_state(spec, settings)["trials"][0]
    monkeypatch.setattr(runner, "cached_policy", lambda path, *settings: StillPolicy(grip=0.0))
    closed = run_state(spec, settings)["trials"][0]
    assert (
        opened["success"] and opened["steps"] <= 4 and opened["progress"][1] > opened["progress"][0]
    )
    assert not closed["success"] and closed["prefix"] == opened["prefix"] > 0


def test_a_warm_up_gives_the_situation_its_history(still):
    _, ckpt = still
    row = run_state(
        StateSpec("put", "in_distribution", 2, "reach", warm="motion"),
        trial_settings(ckpt, ("point",), 2),
    )
    s = Situation.from_dict(row["trials"][0]["situation"])
    assert s.stalls == 1 and s.last_style == "motion"  # a still policy made no progress


def test_an_online_trial_uses_the_chooser_s_pick(still, tmp_path):
    _, ckpt = still
    chooser = StyleChooser(arms=("subtask", "trace"))
    for _ in range(200):
        chooser.update(Situation("", "reach", None, False, True, False), "trace", True)
        chooser.update(Situation("", "reach", None, False, True, False), "subtask", False)
    path = chooser.save(tmp_path / "chooser.json")
    row = run_state(
        StateSpec("put", "spatial", 7, "reach"), trial_settings(ckpt, chooser.arms, 2, chooser=path)
    )
    assert [t["style"] for t in row["trials"]] == ["trace"]


def test_rows_of_other_code_are_not_reused(still, monkeypatch):
    _, ckpt = still
    now = trial_settings(ckpt, arms=("subtask",), steps=2)
    monkeypatch.setattr(rollouts, "code_version", lambda: "0000000")
    older = trial_settings(ckpt, arms=("subtask",), steps=2)
    assert controller_key(now) != controller_key(older)


def test_collection_resumes_and_keeps_its_file_sound(still, tmp_path, monkeypatch):
    _, ckpt = still
    settings = trial_settings(ckpt, arms=("subtask",), steps=2)
    specs = [StateSpec("put", "in_distribution", s, "reach") for s in (1, 2)]
    path = tmp_path / "data.jsonl"
    rows = collect_affordances(specs, settings, path, workers=1, progress=False)
    assert [r["seed"] for r in rows] == [1, 2] and len(trials(rows)) == 2
    ran = []
    real = rollouts.run_state
    monkeypatch.setattr(rollouts, "run_state", lambda spec, c: ran.append(spec) or real(spec, c))
    collect_affordances(specs, settings, path, workers=1, progress=False)
    assert ran == []  # everything was there
    text = path.read_text()
    path.write_text(text + text.splitlines()[0][:40])  # a crash in the middle of a line
    assert len(read_affordances(path)) == 2
    more = specs + [StateSpec("put", "in_distribution", 3, "reach")]
    assert len(collect_affordances(more, settings, path, workers=1, progress=False)) == 3
    assert [s.seed for s in ran] == [3] and len(read_affordances(path)) == 3


def test_a_corrupt_data_file_gives_a_clear_error(still, tmp_path):
    _, ckpt = still
    path = tmp_path / "data.jsonl"
    row = run_state(
        StateSpec("put", "in_distribution", 1, "reach"), trial_settings(ckpt, ("subtask",), 2)
    )
    good = json.dumps(row)
    path.write_text(good + "\n{half a row\n" + good + "\n")
    with pytest.raises(AffordanceDataError, match="line 2 is not JSON"):
        read_affordances(path)
    with pytest.raises(AffordanceDataError, match="line 2 is not JSON"):
        collect_affordances(
            [], trial_settings(ckpt, ("subtask",), 2), path, workers=1, progress=False
        )
    del row["trials"][0]["success"]
    path.write_text(json.dumps(row) + "\n")
    with pytest.raises(AffordanceDataError, match="line 1, trial 0: field 'success' is missing"):
        read_affordances(path)
    path.write_text(json.dumps({**row, "format_version": 99}) + "\n")
    with pytest.raises(AffordanceDataError, match="format_version 99"):
        read_affordances(path)


def test_settings_are_checked(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        trial_settings(tmp_path / "nope.pt")
    ckpt = tmp_path / "p.pt"
    ckpt.write_bytes(b"x")
    with pytest.raises(ValueError, match="positive ints"):
        trial_settings(ckpt, steps=0)
    with pytest.raises(ValueError, match="arms"):
        trial_settings(ckpt, arms=("dance",))
