"""Training frames: labels checking, pools, per-draw command sampling, augmentation."""

import json
from collections import Counter

import numpy as np
import pytest
import torch

from steerlab.data import load_episodes
from steerlab.policy import (
    REST_ACTION,
    ActionTokenizer,
    Augment,
    CommandTokenizer,
    FrameDataset,
    LabelsError,
    TrainConfig,
    collect_frames,
    dropped_steps,
    frame_grasp_yaw,
    frame_keypoints,
    frame_pools,
    load_labels,
    noop_steps,
    synthetic_dataset,
    synthetic_episode,
)
from steerlab.policy.frames import LABELS_FORMAT_VERSION


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return synthetic_dataset(
        tmp_path_factory.mktemp("frames"), num_episodes=3, steps=6, image_size=32
    )


def _write_labels(folder, data):
    """``data`` as labels.json, of the current format for a folder without episodes unless it
    says otherwise."""
    data = {"format_version": LABELS_FORMAT_VERSION, "episode_digests": {}, **data}
    (folder / "labels.json").write_text(json.dumps(data))


def test_labels_load_and_name_the_problem(tmp_path, folder):
    assert set(load_labels(folder)) == {"episode_0000", "episode_0001", "episode_0002"}
    with pytest.raises(LabelsError, match="does not exist"):
        load_labels(tmp_path)
    _write_labels(tmp_path, {"format_version": 9, "episodes": {}})
    with pytest.raises(LabelsError, match="format_version 9"):
        load_labels(tmp_path)
    (tmp_path / "labels.json").write_text("{not json")
    with pytest.raises(LabelsError, match="not valid JSON"):
        load_labels(tmp_path)
    bad = {"subtask": "reach", "start": 3, "end": 2, "commands": ["move left"]}
    _write_labels(tmp_path, {"episodes": {"episode_0000": [bad]}})
    with pytest.raises(
        LabelsError, match="episode 'episode_0000' segment 0: want 0 <= start < end"
    ):
        load_labels(tmp_path)
    _write_labels(tmp_path, {"episodes": {"e": [{"subtask": "x", "start": 0, "end": 1}]}})
    with pytest.raises(LabelsError, match="'commands' is missing"):
        load_labels(tmp_path)


def test_pools_add_task_and_subtask_and_fall_back_to_the_task():
    episode, _ = synthetic_episode(1, steps=6)
    segments = [
        {
            "subtask": "reach for it",
            "start": 1,
            "end": 4,
            "commands": ["move left", episode.instruction],
        }
    ]
    pools, pool_of_step = frame_pools(episode, segments)
    assert pools == [[episode.instruction], [episode.instruction, "reach for it", "move left"]]
    assert pool_of_step.tolist() == [0, 1, 1, 1, 0, 0]
    assert frame_pools(episode, None)[1].tolist() == [0] * 6
    with pytest.raises(LabelsError, match="overlaps"):
        frame_pools(
            episode, segments + [{"subtask": "b", "start": 3, "end": 5, "commands": ["up"]}]
        )
    with pytest.raises(LabelsError, match="ends at 9 > 6"):
        frame_pools(episode, [{"subtask": "b", "start": 3, "end": 9, "commands": ["up"]}])


def test_collect_frames_needs_labels_for_every_episode(folder):
    episodes = load_episodes(folder)
    table = collect_frames(episodes, load_labels(folder), image_size=16, drop_noops=False)
    assert table.images.shape == (18, 3, 16, 16) and table.images.dtype == torch.uint8
    assert (
        table.actions.shape == (18, 7)
        and table.episode_of_frame.tolist() == [0] * 6 + [1] * 6 + [2] * 6
    )
    assert table.points.shape == (18, 3, 2) and table.point_valid.shape == (18, 3)
    for e, ep in enumerate(
        episodes
    ):  # each frame's previous action: the step before, the rest action first
        rows = table.episode_of_frame == e
        np.testing.assert_array_equal(table.last_actions[rows][0], REST_ACTION)
        np.testing.assert_array_equal(table.last_actions[rows][1:], ep["actions"][:-1])
    with pytest.raises(LabelsError, match="no entry for episode 'episode_0001'"):
        collect_frames(episodes, {"episode_0000": []}, image_size=16)


def test_noops_are_dropped_but_gripper_changes_kept(folder):
    actions = np.zeros((4, 7), np.float32)
    actions[:, 6] = [1.0, 0.0, 0.0, 1.0]
    actions[3, 0] = 0.01
    states = np.zeros((4, 7), np.float32)
    states[:, 6] = [1.0, 1.0, 0.1, 0.1]  # open, open, closed, closed
    # still + open while open: no-op; close while open: kept; still + closed: no-op; moving: kept
    assert noop_steps(actions, states).tolist() == [True, False, True, False]
    assert dropped_steps(actions, states).tolist() == [True, False, True, False]
    # the final still steps (the expert is done) stay: standing still is the lesson there
    assert dropped_steps(actions[[0, 1, 2, 2]], states[[0, 1, 2, 2]]).tolist() == [
        True,
        False,
        False,
        False,
    ]
    episodes = load_episodes(folder)
    kept = collect_frames(episodes, load_labels(folder), image_size=16)
    everything = collect_frames(episodes, load_labels(folder), image_size=16, drop_noops=False)
    expected = sum(
        int((~dropped_steps(ep["actions"], ep["states"][: ep.num_steps])).sum()) for ep in episodes
    )
    assert 0 < len(kept) == expected < len(everything)


def test_keypoints_follow_the_subtask_and_the_pixels(folder):
    episode = load_episodes(folder)[0]
    points, valid = frame_keypoints(episode)
    name = episode.meta["subtasks"][0]["object"]
    i = episode.meta["object_names"].index(name)
    pixel = episode["object_pixels"][0, i].astype(np.float32)
    np.testing.assert_allclose(points[0, 1], (pixel + 0.5) / 128 - 1)
    np.testing.assert_allclose(points[:, 0], (episode["gripper_pixel"][:-1] + 0.5) / 128 - 1)
    assert valid[:, :2].all() and not valid[:, 2].any()  # the synthetic reach has no target


def test_augment_moves_points_with_the_crop():
    images = torch.zeros((1, 3, 32, 32), dtype=torch.uint8)
    images[0, :, 20, 8] = 255  # one bright pixel: column 8, row 20
    point = torch.tensor([[[(8 + 0.5) / 16 - 1, (20 + 0.5) / 16 - 1]]])
    gen = torch.Generator().manual_seed(1)
    out, moved = Augment(crop_scale=0.5, brightness=0.0, contrast=0.0, saturation=0.0)(
        images, gen, point
    )
    row, col = divmod(int(out[0, 0].argmax()), 32)
    assert (
        abs((col + 0.5) / 16 - 1 - moved[0, 0, 0]) < 0.1
        and abs((row + 0.5) / 16 - 1 - moved[0, 0, 1]) < 0.1
    )


def _dataset(folder, baseline=False, seed=0, augment=None, **kwargs):
    episodes = load_episodes(folder)
    table = collect_frames(episodes, None if baseline else load_labels(folder), image_size=16)
    tok = CommandTokenizer.from_texts(table.texts())
    return (
        FrameDataset(
            table, tok, ActionTokenizer.fit(table.actions), seed=seed, augment=augment, **kwargs
        ),
        table,
        tok,
    )


def test_keypoint_forcing_hands_the_head_true_valid_keypoints_on_its_share_of_frames(folder):
    plain, table, _ = _dataset(folder)
    assert "head_points" not in plain.__getitems__([0, 1])
    ds, table, _ = _dataset(folder, keypoint_forcing=0.5, augment=Augment())
    idx = list(range(len(table))) * 20
    batch = ds.__getitems__(idx)
    given = ~torch.isnan(batch["head_points"]).any(-1)  # (B, 3)
    assert not (given & ~batch["point_valid"]).any()  # never an invalid keypoint
    torch.testing.assert_close(
        batch["head_points"][given], batch["points"][given]
    )  # moved with the crop too
    share = given[batch["point_valid"]].float().mean().item()
    assert 0.4 < share < 0.6


def test_the_grasp_yaw_is_the_tool_yaw_at_the_next_closing_and_rides_along_forced(folder):
    ep, _ = synthetic_episode(0, steps=8)
    states, actions = ep["states"].copy(), ep["actions"].copy()
    states[:, 5] = np.linspace(0.0, 0.8, 9)  # the hand turns as it goes
    states[:, 6], actions[:, 6] = 1.0, 1.0
    actions[2, 6] = 0.0  # a grasp at step 2, the hand reopened, a second grasp at step 5
    states[3:5, 6], actions[5, 6] = 0.0, 0.0
    ep.arrays.update(states=states, actions=actions)
    np.testing.assert_allclose(
        frame_grasp_yaw(ep), [0.2] * 3 + [0.5] * 3 + [0.8] * 2, atol=1e-6
    )  # after the last grasp: the final yaw
    ds, table, _ = _dataset(folder, keypoint_forcing=0.5)
    batch = ds.__getitems__(list(range(len(table))) * 20)
    np.testing.assert_allclose(batch["grasp_axis"].norm(dim=-1), 1.0, atol=1e-6)
    forced = ~torch.isnan(batch["head_axis"]).any(-1)
    torch.testing.assert_close(batch["head_axis"][forced], batch["grasp_axis"][forced])
    assert 0.4 < forced.float().mean().item() < 0.6


def test_every_draw_picks_uniformly_from_the_frames_pool(folder):
    ds, table, tok = _dataset(folder)
    frame = 0
    pool = table.pools[table.pool_of_frame[frame]]
    assert len(pool) == 4  # task, subtask, motion, point
    seen = Counter()
    for _ in range(400):
        seen[tok.decode(ds.__getitems__([frame])["tokens"][0])] += 1
    assert set(seen) == {tok.decode(tok.encode(t)) for t in pool}
    assert min(seen.values()) > 60  # ~100 each if uniform


def test_task_share_draws_the_task_instruction_that_often(folder):
    ds, table, tok = _dataset(folder, task_share=0.5)
    frame = 0
    task = table.pools[table.pool_of_frame[frame]][0]
    assert table.pool_has_task.all() and task == load_episodes(folder)[0].instruction
    draws = Counter(tok.decode(ds.__getitems__([frame])["tokens"][0]) for _ in range(400))
    share = draws[tok.decode(tok.encode(task))] / 400
    assert abs(share - (0.5 + 0.5 / 4)) < 0.08  # forced half the time, else one in four
    with pytest.raises(ValueError, match="task_share"):
        TrainConfig(data="d", out="o", task_share=1.5)


def test_baseline_frames_carry_the_task_only(folder):
    ds, table, tok = _dataset(folder, baseline=True)
    batch = ds.__getitems__(list(range(len(ds))))
    for i, tokens in enumerate(batch["tokens"]):
        name = table.episode_names[table.episode_of_frame[i]]
        task = load_episodes(folder)[int(name[-4:])].instruction
        assert torch.equal(tokens, torch.as_tensor(tok.encode(task)))


def test_batches_are_seeded(folder):
    a = _dataset(folder, seed=3, augment=Augment())[0].__getitems__([0, 3, 5, 9])
    b = _dataset(folder, seed=3, augment=Augment())[0].__getitems__([0, 3, 5, 9])
    c = _dataset(folder, seed=4, augment=Augment())[0].__getitems__([0, 3, 5, 9])
    for key in a:
        assert torch.equal(a[key], b[key])
    assert not torch.equal(a["images"], c["images"])
    assert a["images"].dtype == torch.float32 and a["bins"].shape == (4, 7)


def test_augment_is_identity_at_zero_strength_and_stays_in_range():
    images = torch.randint(0, 256, (5, 3, 16, 16), dtype=torch.uint8)
    gen = torch.Generator().manual_seed(0)
    plain = Augment(crop_scale=1.0, brightness=0.0, contrast=0.0, saturation=0.0)(images, gen)
    torch.testing.assert_close(plain, images.float() / 255, atol=1e-5, rtol=0)
    strong = Augment(crop_scale=0.5, brightness=0.5, contrast=0.5, saturation=0.5)(images, gen)
    assert strong.shape == (5, 3, 16, 16) and 0 <= strong.min() and strong.max() <= 1
    assert not torch.allclose(strong, plain)


def test_a_detour_is_labelled_with_its_motion_and_hidden_from_the_baseline_and_the_reasoner(
    tmp_path,
):
    from steerlab.commands import label_dataset, parse
    from steerlab.data import record_episode
    from steerlab.reasoner.data import collect_reasoner_frames

    episode = record_episode("reach", 3, image_size=64, detour=1.0)
    detour = episode.meta["detour"]
    assert detour["start"] == 0 and detour["end"] == episode.meta["subtasks"][0]["start"] >= 3
    episode.save(tmp_path / f"{episode.name}.npz")
    label_dataset(tmp_path)
    segments = load_labels(tmp_path)[episode.name]
    first = segments[0]
    assert first["detour"] and (first["start"], first["end"]) == (0, detour["end"])
    assert set(first["styles"]) == {"motion", "trace"} and all(parse(c) for c in first["commands"])
    assert any(c.endswith(detour["direction"]) for c in first["commands"])
    pools, pool_of_step = frame_pools(episode, segments)
    assert pools[pool_of_step[0]] == first["commands"]  # neither the task nor a subtask
    assert episode.instruction in pools[pool_of_step[detour["end"]]]
    steerable, baseline = (
        collect_frames([episode], labels, 32, drop_noops=False)
        for labels in ({episode.name: segments}, None)
    )
    assert len(steerable.states) - len(baseline.states) == detour["end"]
    np.testing.assert_array_equal(baseline.states[0], episode["states"][detour["end"]])
    assert (
        not steerable.point_valid[: detour["end"], 1:].any() and steerable.point_valid[:, 0].all()
    )
    reasoner = collect_reasoner_frames([episode], {episode.name: segments}, 32)
    assert reasoner.step_of_frame.min() == detour["end"]


def test_a_held_detour_moves_the_lifted_object_and_belongs_to_no_subtask(tmp_path):
    from steerlab.commands import label_dataset
    from steerlab.data import record_episode
    from steerlab.reasoner.data import collect_reasoner_frames

    plain = record_episode("put", 4, image_size=64)
    episode = record_episode("put", 4, image_size=64, held_detour=1.0)
    np.testing.assert_array_equal(
        record_episode("put", 4, image_size=64, held_detour=0.0)["actions"], plain["actions"]
    )
    assert plain.detours == [] and [d["start"] for d in episode.detours] == [
        episode.meta["held_detour"]["start"]
    ]
    held = episode.meta["held_detour"]
    lift, move = (
        next(s for s in episode.meta["subtasks"] if s["name"] == n) for n in ("lift", "move")
    )
    assert lift["end"] == held["start"] < held["end"] == move["start"]
    assert episode["grasped"][held["start"] : held["end"] + 1].any(axis=1).all()
    episode.save(tmp_path / f"{episode.name}.npz")
    label_dataset(tmp_path)
    segments = load_labels(tmp_path)[episode.name]
    detours = [s for s in segments if s.get("detour")]
    assert [(d["start"], d["end"]) for d in detours] == [(held["start"], held["end"])]
    assert any(c.endswith(held["direction"]) for c in detours[0]["commands"])
    covered = [range(s["start"], s["end"]) for s in segments if not s.get("detour")]
    assert not any(t in r for r in covered for t in range(held["start"], held["end"]))
    steerable, baseline = (
        collect_frames([episode], labels, 32, drop_noops=False)
        for labels in ({episode.name: segments}, None)
    )
    assert len(steerable.states) - len(baseline.states) == held["end"] - held["start"]
    reasoner = collect_reasoner_frames([episode], {episode.name: segments}, 32)
    assert not set(range(held["start"], held["end"])) & set(reasoner.step_of_frame.tolist())


def test_a_visit_carries_the_held_object_above_another_and_a_still_stop_follows(tmp_path):
    from steerlab.commands import label_dataset, parse
    from steerlab.data import record_episode

    plain = record_episode("put", 4, image_size=64, held_detour=1.0)
    episode = record_episode("put", 4, image_size=64, held_detour=1.0, visit=1.0, detour_stop=3)
    np.testing.assert_array_equal(
        record_episode("put", 4, image_size=64, held_detour=1.0, visit=0.0)["actions"],
        plain["actions"],
    )  # the visit draws from its own stream
    visit, (stop,) = episode.meta["held_detour"], episode.meta["stops"]
    names, task = episode.meta["object_names"], episode.meta["task"]
    assert visit["direction"] is None
    assert visit["object"] not in (task["objects"][0], task["target"])
    i, j = names.index(task["objects"][0]), names.index(visit["object"])
    end = episode["object_pos"][visit["end"]]
    assert np.linalg.norm(end[i, :2] - end[j, :2]) < 0.015  # carried above the visited object
    assert (stop["start"], stop["end"]) == (visit["end"], visit["end"] + 3)
    assert (episode["actions"][stop["start"] : stop["end"], :6] == 0).all()
    assert episode["grasped"][visit["start"] : stop["end"] + 1, i].all()  # held all along
    assert episode.detours == [visit, stop] and episode.meta["success"]["success"]
    episode.save(tmp_path / f"{episode.name}.npz")
    label_dataset(tmp_path)
    segments = load_labels(tmp_path)[episode.name]
    detours = [s for s in segments if s.get("detour")]
    assert [(d["start"], d["end"]) for d in detours] == [
        (visit["start"], visit["end"]),
        (stop["start"], stop["end"]),
    ]
    phrase = visit["object"].replace("_", " ")
    points = [c for c, s in zip(detours[0]["commands"], detours[0]["styles"]) if s == "point"]
    assert points and all(phrase in c and parse(c) for c in points)
    assert set(detours[1]["styles"]) == {"motion"}
    assert all(not parse(c).directions for c in detours[1]["commands"])  # "stop" alone
    covered = [range(s["start"], s["end"]) for s in segments if not s.get("detour")]
    assert not any(t in r for r in covered for t in range(visit["start"], stop["end"]))
    steerable, baseline = (
        collect_frames([episode], labels, 32) for labels in ({episode.name: segments}, None)
    )
    stop_states = episode["states"][stop["start"] : stop["end"]]
    assert all((steerable.states == s).all(1).any() for s in stop_states)  # still, yet kept
    assert not any((baseline.states == s).all(1).any() for s in stop_states)


def test_the_hold_after_the_expert_is_done_is_kept_and_carries_the_task_alone(tmp_path):
    from steerlab.commands import label_dataset
    from steerlab.data import record_episode
    from steerlab.reasoner.data import collect_reasoner_frames

    episode = record_episode("reach", 3, image_size=64, hold=3)
    hold, T = episode.meta["hold"], episode.num_steps
    assert (hold["start"], hold["end"]) == (episode.meta["subtasks"][-1]["end"], T) and T - hold[
        "start"
    ] == 3
    np.testing.assert_array_equal(
        episode["actions"][hold["start"] :], np.tile(REST_ACTION, (3, 1))
    )  # still, hand open
    assert episode.meta["success"]["success"]
    episode.save(tmp_path / f"{episode.name}.npz")
    label_dataset(tmp_path)
    segments = load_labels(tmp_path)[episode.name]
    assert max(s["end"] for s in segments) == hold["start"]  # no subtask claims the hold
    pools, pool_of_step = frame_pools(episode, segments)
    assert all(pools[p] == [episode.instruction] for p in pool_of_step[hold["start"] :])
    assert not dropped_steps(episode["actions"], episode["states"][:T])[
        hold["start"] :
    ].any()  # training keeps it
    reasoner = collect_reasoner_frames([episode], {episode.name: segments}, 32)
    assert reasoner.step_of_frame.max() < hold["start"]
    assert record_episode("reach", 3, image_size=64).meta["hold"] is None


def test_the_target_point_is_the_target_for_put_and_the_spot_left_beside_it_for_move_near():
    from steerlab.data import record_episode

    for family in ("put", "move_near"):
        episode = record_episode(family, 1, image_size=64)
        assert episode.meta["success"]["success"]
        points, valid = frame_keypoints(episode)
        names, carry = episode.meta["object_names"], episode.meta["subtasks"][0]
        goal = carry["object"] if family == "move_near" else carry["target"]
        at = (
            -1 if family == "move_near" else 0
        )  # move_near: where the object was left, at the last frame
        pixel = episode["object_pixels"][at, names.index(goal)].astype(np.float32)
        np.testing.assert_allclose(points[0, 2], (pixel + 0.5) / 128 - 1)
        assert valid[:, 2].all()
        if family == "move_near":  # one spot for the whole episode, away from the target object
            assert len({tuple(p) for p in points[:, 2]}) == 1
            target = episode["object_pixels"][-1, names.index(carry["target"])].astype(np.float32)
            assert np.linalg.norm(pixel - target) > 5


def test_a_point_commands_pixel_is_the_keypoint_it_names_at_the_segments_start():
    from steerlab.commands import label_episode, parse
    from steerlab.data import record_episode
    from steerlab.policy.frames import command_keypoints

    for family in ("put", "move_near"):
        episode = record_episode(family, 1, image_size=64)
        segments, _ = label_episode(episode, np.random.default_rng(0))
        points = frame_keypoints(episode)[0]
        pointed = [
            (command_keypoints(parse(c)), s["start"]) for s in segments for c in s["commands"]
        ]
        named = [(k, start) for k, start in pointed if not np.isnan(k).all()]
        assert len(named) >= 4, family  # reach and carry points, not the lift's or "next to"
        for k, start in named:
            slot = np.flatnonzero(~np.isnan(k[:, 0]))
            assert len(slot) == 1 and slot[0] in (1, 2)
            np.testing.assert_allclose(k[slot], points[start, slot], atol=0.5 / 128)
