"""The style chooser: situations and buckets, Beta posteriors with backoff, Thompson sampling,
storage."""

import json

import numpy as np
import pytest

from steerlab.affordance import (
    ARMS,
    ChooserError,
    Situation,
    StyleChooser,
    context_label,
    known,
    learning_curve,
    paper_pattern,
    skill_of,
    split_rows,
)
from steerlab.affordance.synthetic import synthetic_online, synthetic_trials


def situation(skill="reach", novel=False, relation=False, raised=False, stalls=0):
    return Situation(
        "put the carrot on the plate", skill, "carrot", novel, relation, raised, stalls
    )


def test_situation_keys_labels_and_round_trip():
    s = situation("grasp", novel=True, stalls=2)
    assert s.key() == "grasp|novel,stalled" and s.context() == "novel,stalled" and s.stalled
    assert situation(None).key() == "?|familiar"
    assert context_label("relation,stalled") == "left/right · stalled"
    full = Situation("t", "move", "green block", False, True, False, 1, "point", 3, True, (10, 20))
    assert Situation.from_dict(json.loads(json.dumps(full.to_dict()))) == full
    with pytest.raises(ValueError, match="unknown fields"):
        Situation.from_dict({**full.to_dict(), "colour": "red"})


def test_vocabulary_and_skills_of_commands():
    assert known("green block", {"green", "block"}) and not known("green block", {"block"})
    assert not known("hammer") and known(
        "carrot"
    )  # no vocabulary: the held-out names are the unfamiliar ones
    assert skill_of("grasp the carrot") == "grasp"
    assert skill_of("put it in the bowl at [10, 20]") == "place"
    assert skill_of("move left and close the gripper") is None
    assert skill_of("not a command at all") is None


def test_posterior_moves_toward_the_style_a_synthetic_reward_favours():
    rng = np.random.default_rng(0)
    truth = {"subtask": 0.2, "motion": 0.2, "trace": 0.8, "point": 0.3, "combination": 0.2}
    chooser = StyleChooser(explore=True, seed=0)
    s = situation("move", relation=True)
    picks = []
    for _ in range(300):
        style = chooser.rank(s)[0]
        chooser.update(s, style, bool(rng.random() < truth[style]))
        picks.append(style)
    means = chooser.means(s)
    assert max(means, key=means.get) == "trace"
    assert picks[-100:].count("trace") > 80  # Thompson sampling exploits once it knows
    assert chooser.copy(explore=False).rank(s)[0] == "trace"


def test_an_unseen_bucket_backs_off_to_its_context_then_to_everything():
    chooser = StyleChooser(strength=4.0)
    for _ in range(30):
        chooser.update(situation("reach", novel=True), "point", True)
        chooser.update(situation("reach", novel=True), "subtask", False)
    assert chooser.rank(situation("place", novel=True))[0] == "point"  # same context, another skill
    assert (
        chooser.rank(situation(None, novel=True))[0] == "point"
    )  # a high level that cannot tell the skill
    unseen = chooser.means(situation("reach", raised=True))  # another context: the overall rates
    assert unseen["point"] > unseen["motion"] > unseen["subtask"]
    assert chooser.rank(situation(), allowed=["motion", "point", "task"]) == [
        "point",
        "motion",
        "task",
    ]


def test_save_load_round_trip_and_clear_errors(tmp_path):
    chooser = StyleChooser(vocabulary={"carrot"}).fit(synthetic_trials(10))
    path = chooser.save(tmp_path / "chooser.json")
    back = StyleChooser.load(path)
    assert back.to_dict() == chooser.to_dict() and back.vocabulary == {"carrot"}
    with pytest.raises(FileNotFoundError, match="does not exist"):
        StyleChooser.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ChooserError, match="bad.json.*not valid JSON"):
        StyleChooser.load(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ChooserError, match="not a style chooser"):
        StyleChooser.load(tmp_path / "other.json")
    broken = chooser.to_dict()
    broken["counts"] = {"reach|familiar": {"dance": [1, 2]}}
    with pytest.raises(ChooserError, match="bad bucket"):
        StyleChooser.from_dict(broken)
    with pytest.raises(ChooserError, match="not an arm"):
        chooser.update(situation(), "dance", True)
    with pytest.raises(ChooserError, match="distinct"):
        StyleChooser(arms=("point", "point"))


def test_the_paper_pattern_is_found_in_synthetic_data_that_holds_it():
    chooser = StyleChooser().fit(synthetic_trials(240, seed=1))
    pattern = paper_pattern(chooser)
    assert {p["context"] for p in pattern} == {"novel", "relation", "raised", "familiar"}
    assert all(p["agrees"] for p in pattern), pattern
    rows, means, counts = chooser.table("context")
    assert means.shape == counts.shape == (len(rows), len(ARMS)) and counts.sum() == 240 * len(ARMS)
    keys, _, _ = chooser.table("key")
    assert all("|" in k for k in keys)


def test_learning_curve_offline_then_online_on_synthetic_trials():
    train, held = split_rows(synthetic_trials(60, seed=2))
    assert {r["seed"] % 5 for r in held} == {4} and not {r["seed"] % 5 for r in train} & {4}
    chooser, batches = synthetic_online(StyleChooser().fit(train), 24, batch=8, seed=0)
    assert [len(b) for b in batches] == [8, 8, 8] and chooser.trials == len(train) + 24
    curve = learning_curve(train, held, batches, points=3)
    assert [p["phase"] for p in curve] == ["offline"] * 3 + ["online"] * 3
    assert [p["trials"] for p in curve] == sorted(p["trials"] for p in curve)
    last = curve[-1]
    assert last["best possible"][0] >= max(
        last["learned"][0], last["rules"][0], last["random style"][0]
    )
    assert last["states"] == len(held) // len(ARMS)
