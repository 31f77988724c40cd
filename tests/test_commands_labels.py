"""Pools, rationales, statistics, held-out names, the paraphraser hook and labels.json."""

import json

import numpy as np
import pytest
from commands_synthetic import make_episode

from steerlab.commands import (
    LABELS_FILE,
    STYLES,
    HeldOutFilter,
    LabelsError,
    Segment,
    TemplateParaphraser,
    compute_stats,
    extract_features,
    format_stats,
    frame_commands,
    label_dataset,
    label_episodes,
    parse,
    rationale,
    read_labels,
    render,
    segment_pool,
    style_of,
)
from steerlab.commands.generate import TASK_FORMS
from steerlab.commands.grammar import (
    COMBINATION_FORMS,
    MOTION_VERBS,
    POINT_FORMS,
    SUBTASK_FORMS,
    TRACE_FORMS,
)
from steerlab.io import file_digest
from steerlab.sim.catalog import HELD_OUT_NAMES


@pytest.fixture(scope="module")
def episodes():
    return [make_episode(i) for i in range(8)]


@pytest.fixture(scope="module")
def labelled(episodes):
    return label_episodes(episodes, seed=0)


def test_every_style_has_at_least_five_templates():
    assert len(TASK_FORMS) >= 5 and len(MOTION_VERBS) >= 5
    assert all(len(t) >= 5 for t in (TRACE_FORMS, POINT_FORMS, COMBINATION_FORMS))
    assert all(len(forms) >= 5 for forms in SUBTASK_FORMS.values())


def test_pools_cover_every_style_and_parse(episodes, labelled):
    labels, _ = labelled
    for ep in episodes:
        segments = labels[ep.name]
        assert [s["subtask"] for s in segments][0].startswith("reach for the ")
        for seg in segments:
            assert len(seg["commands"]) >= 8 and len(set(seg["commands"])) == len(seg["commands"])
            assert set(seg["styles"]) == set(STYLES), seg
            assert ep.instruction in seg["commands"] and seg["subtask"] in seg["commands"]
            for text, style in zip(seg["commands"], seg["styles"]):
                cmd = parse(text)
                assert render(cmd) == text
                assert style == style_of(cmd) or (
                    style == "task" and style_of(cmd) in ("task", "subtask")
                )
            assert seg["rationale"].endswith(".") and len(seg["rationale"].split()) >= 8


def test_pools_reference_the_features(episodes):
    ep = episodes[0]
    f = extract_features(ep)
    reach = f.segments[0]
    texts = [t for t, _ in segment_pool(f, reach, ep.meta["task"], np.random.default_rng(0))]
    obj_pixel = "[{}, {}]".format(*f.object_point(reach.obj, reach.start))
    start_pixel = "[{}, {}]".format(*f.gripper_pixels[reach.start])
    assert any(obj_pixel in t for t in texts), texts
    assert any(
        t.count("[") >= 3 and start_pixel in t for t in texts
    )  # a trace from the gripper's start
    assert any(reach.obj in t and "[" not in t for t in texts)


def test_labelling_is_deterministic_given_the_seed(episodes, labelled):
    labels, _ = labelled
    again, _ = label_episodes(episodes, seed=0)
    other, _ = label_episodes(episodes, seed=1)
    reordered, _ = label_episodes(episodes[::-1], seed=0)
    assert again == labels and reordered == labels and other != labels


def test_statistics_count_what_was_written(labelled):
    labels, stats = labelled
    commands = [c for segs in labels.values() for s in segs for c in s["commands"]]
    assert stats.episodes == 8 and stats.subtasks == 56 and stats.commands == len(commands)
    assert stats.unique_commands == len(set(commands)) and sum(stats.per_style.values()) == len(
        commands
    )
    words = {
        w for c in commands for w in c.replace(",", " ").split() if not w.strip("[]").isdigit()
    }
    assert stats.vocabulary == len(words)
    assert stats == compute_stats(labels)
    text = format_stats(stats)
    assert "8 episodes -> 56 subtasks" in text and "combination" in text


def test_no_training_text_names_a_held_out_object():
    names = [n.replace("_", " ") for n in HELD_OUT_NAMES]
    check = HeldOutFilter(HELD_OUT_NAMES)
    assert (
        check("grasp the hammer at [1, 2]")
        and check("Move to the SCREWS")
        and not check("grasp the hammock")
    )
    eps = [make_episode(i) for i in range(4)]
    for ep in eps[:2]:  # a held-out distractor on the table
        ep.meta["object_names"][2] = HELD_OUT_NAMES[0]
    eps[3] = make_episode(3, obj="carrot", target="plate")
    eps[3].meta["task"]["instruction"] = f"put the {names[1]} on the plate"
    with pytest.warns(UserWarning, match="held-out"):
        labels, stats = label_episodes(eps, seed=0)
    assert stats.skipped_episodes == 1 and eps[3].name not in labels
    texts = [
        t
        for segs in labels.values()
        for s in segs
        for t in s["commands"] + [s["rationale"], s["subtask"]]
    ]
    assert texts and not any(check(t) for t in texts)


def test_held_out_texts_from_a_paraphraser_are_dropped(episodes):
    class Leaky:
        def rewrite(self, text, rng):
            return ["grasp the hammer at [1, 2]"]

    labels, stats = label_episodes(episodes[:1], seed=0, paraphraser=Leaky())
    assert stats.dropped_held_out == len(
        labels[episodes[0].name]
    )  # the same leak, once per segment
    assert not any("hammer" in t for s in labels[episodes[0].name] for t in s["commands"])


def test_paraphraser_hook_adds_parsed_rewrites_and_counts_bad_ones(episodes, labelled):
    base, _ = labelled

    class Sloppy:  # what an LLM might return: good text, junk, non-strings
        def rewrite(self, text, rng):
            return [
                text.upper() + ".",
                "move along [1, 2]",
                "fly away",
                None,
                "Grab the object at [9, 9]",
            ]

    labels, stats = label_episodes(episodes[:2], seed=0, paraphraser=Sloppy())
    entries = sum(len(s["commands"]) for ep in episodes[:2] for s in base[ep.name])
    assert stats.dropped_paraphrases == 2 * entries
    seg = labels[episodes[0].name][0]
    assert "grab the object at [9, 9]" in seg["commands"]
    assert seg["styles"][seg["commands"].index("grab the object at [9, 9]")] == "point"
    templated, stats = label_episodes(episodes[:2], seed=0, paraphraser=TemplateParaphraser())
    assert stats.dropped_paraphrases == 0
    for ep in episodes[:2]:
        for new, old in zip(templated[ep.name], base[ep.name]):
            assert set(old["commands"]) < set(new["commands"])


def test_label_dataset_writes_labels_json(tmp_path, episodes):
    for ep in episodes[:3]:
        ep.save(tmp_path / f"{ep.name}.npz")
    stats = label_dataset(tmp_path, seed=3)
    doc = read_labels(tmp_path)
    assert json.loads((tmp_path / LABELS_FILE).read_text()) == doc
    assert doc["format_version"] == 2 and doc["stats"] == stats.to_dict()
    assert sorted(doc["episodes"]) == [ep.name for ep in episodes[:3]]
    assert doc["episode_digests"] == {
        ep.name: file_digest(tmp_path / f"{ep.name}.npz") for ep in episodes[:3]
    }
    seg = doc["episodes"][episodes[0].name][0]
    assert set(seg) == {"subtask", "start", "end", "commands", "styles", "rationale"}
    assert len(seg["styles"]) == len(seg["commands"])
    assert not list(tmp_path.glob(".*tmp"))  # the atomic write left no temporary file


def test_read_labels_explains_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError, match="steerlab label"):
        read_labels(tmp_path)
    (tmp_path / LABELS_FILE).write_text("{not json")
    with pytest.raises(LabelsError, match="not valid JSON"):
        read_labels(tmp_path)
    (tmp_path / LABELS_FILE).write_text('{"format_version": 7, "episodes": {}}')
    with pytest.raises(LabelsError, match="format_version 7"):
        read_labels(tmp_path)
    (tmp_path / LABELS_FILE).write_text('{"format_version": 1, "episodes": {}}')
    with pytest.raises(LabelsError, match="format_version 1.*relabel with `steerlab label"):
        read_labels(tmp_path)


def test_labels_that_do_not_match_the_episodes_are_refused(tmp_path, episodes):
    for ep in episodes[:3]:
        ep.save(tmp_path / f"{ep.name}.npz")
    label_dataset(tmp_path, seed=0)
    relabel = f"; relabel with `steerlab label {tmp_path}`"
    first, second = (tmp_path / f"{ep.name}.npz" for ep in episodes[:2])
    kept = first.read_bytes()
    first.write_bytes(second.read_bytes())  # an episode replaced under its name
    with pytest.raises(LabelsError, match=f"{first.name} changed since it was labelled.*{relabel}"):
        read_labels(tmp_path)
    first.write_bytes(kept)
    read_labels(tmp_path)  # the same bytes again: the labels match
    episodes[3].save(tmp_path / f"{episodes[3].name}.npz")  # collected after labelling
    with pytest.raises(LabelsError, match=f"{episodes[3].name}.npz is not in it"):
        read_labels(tmp_path)
    (tmp_path / f"{episodes[3].name}.npz").unlink()
    second.unlink()
    with pytest.raises(LabelsError, match=f"{second.name}, which it labelled, is gone"):
        read_labels(tmp_path)


def test_frame_commands_draw_from_the_segment_pools():
    segments = [
        {"start": 0, "end": 3, "commands": ["a", "b"]},
        {"start": 5, "end": 8, "commands": ["c"]},
    ]
    drawn = frame_commands(segments, 8, "task", np.random.default_rng(0))
    assert (
        drawn[3:5] == ["task", "task"] and drawn[5:] == ["c"] * 3 and set(drawn[:3]) <= {"a", "b"}
    )
    many = frame_commands(
        [{"start": 0, "end": 2000, "commands": ["a", "b"]}], 2000, "t", np.random.default_rng(1)
    )
    assert 900 < many.count("a") < 1100


def test_rationales_follow_the_progress_across_cycles(episodes):
    f = extract_features(episodes[0])
    obj, target = f.segments[0].obj, f.segments[3].target
    other = next(o for o in f.objects if o not in (obj, target))
    cycle = lambda o, start: [
        Segment(skill, o, target, start + i, start + i + 1)  # noqa: E731
        for i, skill in enumerate(("reach", "grasp", "lift", "move", "place", "release", "retreat"))
    ]
    rng = np.random.default_rng(0)
    retry = cycle(obj, 0) + cycle(obj, 7)
    why = rationale(f, 9, rng, segments=retry)  # the lift of the second attempt
    assert "attempt" in why and f"reached the {obj} and grasped it" in why
    two_objects = cycle(obj, 0) + cycle(other, 7)
    why = rationale(f, 8, rng, segments=two_objects)
    assert f"put the {obj}" in why and f"reached the {other}" in why and "attempt" not in why
    assert "So far" not in rationale(f, 0, rng, segments=two_objects)


def test_an_object_never_in_view_gets_no_point_command():
    """An object pixel of -1 (behind the camera, every frame) gives no point, not a crash."""
    from steerlab.commands.generate import focus, point_commands

    f = extract_features(make_episode(0))
    seg = f.segments[0]
    i = f.object_index(focus(seg))
    assert point_commands(f, seg, np.random.default_rng(0))  # in view: points
    f.object_pixels[:, i] = -1
    f.object_visible[:, i] = False
    assert point_commands(f, seg, np.random.default_rng(0)) == []
    assert segment_pool(f, seg, {"family": "put"}, np.random.default_rng(0))  # the rest stays
