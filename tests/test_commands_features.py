"""Features: ECoT-style motion labels, subtask segmentation from events, points and traces."""

import numpy as np
import pytest
from commands_synthetic import make_episode

from steerlab.commands import (
    Motion,
    MotionThresholds,
    diff_distribution,
    extract_features,
    motion_labels,
    net_motion,
    render,
    segment_subtasks,
    window_diffs,
)
from steerlab.data import EpisodeError


def _states(deltas: np.ndarray) -> np.ndarray:
    """(T, 7) per-step deltas -> (T+1, 7) states from the origin with an open gripper."""
    s = np.zeros((len(deltas) + 1, 7))
    s[0, 6] = 1.0
    s[1:] = s[0] + np.cumsum(deltas, axis=0)
    return s


def test_window_diffs_use_four_states_and_repeat_the_last():
    s = _states(np.tile([0.01, 0, 0, 0, 0, 0, 0], (6, 1)))
    d = window_diffs(s)
    assert d.shape == (6, 7)
    np.testing.assert_allclose(d[:, 0], 0.03)
    short = window_diffs(s[:3])  # 2 actions, shorter than the window: end-to-end difference
    np.testing.assert_allclose(short[:, 0], 0.02)


def test_window_diffs_wrap_angles():
    s = _states(np.zeros((4, 7)))
    s[:, 5] = [3.1, 3.12, -3.12, -3.10, -3.08]
    assert np.all(np.abs(window_diffs(s)[:, 5]) < 0.2)


@pytest.mark.parametrize(
    "delta, expected",
    [
        ([0.01, 0, 0, 0, 0, 0, 0], "move forward"),
        ([0, -0.012, 0, 0, 0, 0, 0], "move right"),
        ([0.008, 0.008, -0.008, 0, 0, 0, 0], "move forward, left and down"),
        ([0.002, 0.001, 0, 0, 0, 0, 0], "stop"),  # drift inside the 1 cm dead zone
        ([0, 0, 0, 0, 0, -0.08, 0], "rotate clockwise"),
        ([0, 0, 0, 0, 0.08, 0, 0], "tilt up"),
        ([0, 0, 0.01, 0, 0, 0, -0.2], "move up and close the gripper"),
    ],
)
def test_motion_labels_follow_the_verb_table(delta, expected):
    labels = motion_labels(_states(np.tile(delta, (5, 1))))
    assert len(labels) == 5 and render(labels[0]) == expected


def test_large_motions_keep_only_their_dominant_axes():
    # 5 cm/step forward with a 1.2 cm/step sideways component: ECoT's L1 rescaling drops the minor
    # axis
    labels = motion_labels(_states(np.tile([0.05, 0.012, 0, 0, 0, 0, 0], (5, 1))))
    assert labels[0] == Motion(("forward",))
    assert motion_labels(
        _states(np.tile([0.05, 0.012, 0, 0, 0, 0, 0], (5, 1))), MotionThresholds(translation=0.05)
    )[0] == Motion(("forward",))


def test_net_motion_and_dead_zone():
    s = _states(np.tile([0, 0.01, 0.001, 0, 0, 0, 0], (10, 1)))
    assert net_motion(s, 0, 10) == Motion(("left",))
    assert net_motion(s, 0, 0) == Motion()


def test_segments_match_the_expert_and_label_like_the_paper():
    ep = make_episode(2, obj="carrot", target="bowl")
    segs = segment_subtasks(ep)
    assert [s.skill for s in segs] == [
        "reach",
        "grasp",
        "lift",
        "move",
        "place",
        "release",
        "retreat",
    ]
    assert [(s.start, s.end) for s in segs] == [(s["start"], s["end"]) for s in ep.meta["subtasks"]]
    assert [render(s.label()) for s in segs] == [
        "reach for the carrot",
        "grasp the carrot",
        "lift the carrot",
        "move the carrot above the bowl",
        "put the carrot in the bowl",
        "release the carrot",
        "retreat",
    ]


@pytest.mark.parametrize("shift", [2, -1])
def test_segment_boundaries_are_pinned_to_events(shift):
    ep = make_episode(4)
    truth = [(s.start, s.end) for s in segment_subtasks(ep)]
    sub = ep.meta["subtasks"]
    for k in (1, 2, 5, 6):  # move the starts of grasp, lift, release and retreat
        sub[k]["start"] += shift
        sub[k - 1]["end"] += shift
    assert [(s.start, s.end) for s in segment_subtasks(ep)] == truth


def test_empty_segment_is_skipped_with_a_warning():
    ep = make_episode(1)
    sub = ep.meta["subtasks"]
    sub[3]["end"] = sub[3]["start"]  # an empty "move" segment
    sub[4]["start"] = sub[3]["start"]
    with pytest.warns(UserWarning, match="subtask 3 \\(move\\) is empty"):
        segs = segment_subtasks(ep)
    assert "move" not in [s.skill for s in segs] and len(segs) == 6


def test_missing_fields_name_the_episode_and_the_field():
    ep = make_episode(0, name="episode_broken")
    del ep.arrays["grasped"]
    with pytest.raises(EpisodeError, match="episode_broken.*'grasped'"):
        extract_features(ep)
    ep = make_episode(0, name="episode_broken")
    del ep.meta["subtasks"][2]["end"]
    with pytest.raises(EpisodeError, match=r"episode_broken.*subtasks'\]\[2\].*'end'"):
        extract_features(ep)
    ep = make_episode(0, name="episode_broken")
    ep.meta["subtasks"][0]["object"] = "unicorn"
    with pytest.raises(EpisodeError, match="episode_broken.*object 'unicorn'"):
        extract_features(ep)
    ep = make_episode(0, name="episode_broken")
    del ep.meta["task"]["instruction"]
    with pytest.raises(EpisodeError, match="episode_broken.*instruction"):
        extract_features(ep)


def test_points_use_the_nearest_visible_frame_and_traces_dedupe():
    ep = make_episode(3)
    f = extract_features(ep)
    obj = f.objects[0]
    f.object_visible[:10, 0] = False
    assert f.object_point(obj, 0) == tuple(int(v) for v in f.object_pixels[10, 0])
    boxes = f.visible_boxes(5)
    assert obj not in boxes and set(boxes) == set(f.objects[1:])
    x0, y0, x1, y1 = boxes[f.objects[1]]
    assert x0 <= f.object_pixels[5, 1, 0] <= x1 and y0 <= f.object_pixels[5, 1, 1] <= y1
    trace = f.gripper_trace(0, 20, 5)
    assert 2 <= len(trace) <= 5 and all(a != b for a, b in zip(trace, trace[1:]))
    assert all(0 <= v <= 255 for p in trace for v in p)
    f.gripper_pixels[:10] = -1  # the tool behind the camera: no pixel
    assert -1 not in sum(f.gripper_trace(0, 20, 5), ()) and f.gripper_trace(0, 9, 5) == ()


def test_diff_distribution_separates_moving_from_still_axes():
    d = diff_distribution([make_episode(i) for i in range(6)])
    assert set(d) == {"x", "y", "z", "roll", "pitch", "yaw", "gripper"}
    xyz = np.concatenate([d["x"], d["y"], d["z"]])
    threshold = MotionThresholds().translation
    # the dead zone sits between still axes (mostly < 3 mm) and moving ones (mostly > 1.5 cm)
    assert np.mean(xyz < threshold / 3) > 0.3 and np.mean(xyz > 1.5 * threshold) > 0.3
    assert np.mean((xyz > threshold / 2) & (xyz < threshold * 1.5)) < 0.2
