"""Episode schema, atomic writes and lazy loading."""

import json
import os
import zipfile

import numpy as np
import pytest

from steerlab.data import (
    DATASET_FILES,
    FORMAT_VERSION,
    Episode,
    EpisodeError,
    episode_paths,
    load_episodes,
    stale_temp_files,
)
from steerlab.io import atomic_write, write_json


def make_episode(T=4, N=2, H=16, W=16):
    rng = np.random.default_rng(0)
    arrays = {
        "images": rng.integers(0, 255, (T + 1, H, W, 3), dtype=np.uint8),
        "states": rng.normal(size=(T + 1, 7)).astype(np.float32),
        "actions": rng.normal(size=(T, 7)).astype(np.float32),
        "object_pos": np.zeros((T + 1, N, 3), np.float32),
        "object_quat": np.zeros((T + 1, N, 4), np.float32),
        "object_pixels": np.zeros((T + 1, N, 2), np.int16),
        "object_visible": np.ones((T + 1, N), bool),
        "object_boxes": np.zeros((T + 1, N, 4), np.int16),
        "gripper_pixel": np.zeros((T + 1, 2), np.int16),
        "grasped": np.zeros((T + 1, N), bool),
        "subtask_index": np.zeros((T,), np.int16),
        "qpos": np.zeros((T + 1, 9), np.float32),
    }
    meta = {
        "format_version": FORMAT_VERSION,
        "task": {
            "family": "put",
            "objects": ["carrot"],
            "target": "plate",
            "instruction": "put the carrot on the plate",
        },
        "object_names": ["carrot", "plate"],
        "subtasks": [{"name": "reach", "object": "carrot", "target": None, "start": 0, "end": T}],
        "seed": 0,
        "success": {"success": True},
        "image_size": H,
    }
    return Episode(arrays, meta, name="episode_00000")


def test_round_trip_is_lazy_and_exact(tmp_path):
    ep = make_episode()
    path = ep.save(tmp_path / "episode_00000.npz")
    loaded = Episode.load(path)
    assert dict.__len__(loaded.arrays) == 0  # nothing decompressed yet
    np.testing.assert_array_equal(loaded["images"], ep["images"])
    assert loaded.meta == ep.meta
    assert loaded.num_steps == 4
    loaded.validate()
    assert [e.name for e in load_episodes(tmp_path)] == ["episode_00000"]


def test_missing_field_names_episode_and_field():
    ep = make_episode()
    del ep.arrays["grasped"]
    with pytest.raises(EpisodeError, match=r"episode_00000.*'grasped'"):
        ep.validate()


def test_inconsistent_lengths_rejected():
    ep = make_episode()
    ep.arrays["actions"] = ep.arrays["actions"][:-1]
    with pytest.raises(EpisodeError, match="actions|subtask_index"):
        ep.validate()


def test_crash_mid_write_leaves_old_file_intact(tmp_path):
    path = tmp_path / "x.json"
    write_json(path, {"a": 1})

    def boom(f):
        f.write(b'{"half": ')
        raise RuntimeError("crash")

    with pytest.raises(RuntimeError):
        atomic_write(path, boom)
    assert json.loads(path.read_text()) == {"a": 1}
    assert os.listdir(tmp_path) == ["x.json"]  # no temp file left behind


def test_corrupt_and_missing_files_are_named(tmp_path):
    bad = tmp_path / "episode_00001.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(EpisodeError, match="episode_00001.npz"):
        Episode.load(bad)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        Episode.load(tmp_path / "nowhere.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="holds no episode"):
        episode_paths(tmp_path / "empty")


def test_a_damaged_array_names_the_file_and_the_field(tmp_path):
    path = make_episode().save(tmp_path / "episode_00000.npz")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("actions.npy")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF  # the zip's directory stays intact
    path.write_bytes(bytes(data))
    episode = Episode.load(path)  # opening reads the directory and meta only
    np.testing.assert_array_equal(episode["images"], make_episode()["images"])
    with pytest.raises(EpisodeError, match=f"{path.name}.*field 'actions' is unreadable"):
        episode["actions"]


def test_stale_temp_files_are_steerlabs_own_only(tmp_path):
    from steerlab.commands import LABELS_FILE

    assert LABELS_FILE in DATASET_FILES
    ours = [".collection.json.c.tmp", ".episode_00003.npz.a1b2.tmp", ".labels.json.x.tmp"]
    for name in [*ours, ".notes.txt.z.tmp", "episode_00003.npz", ".episode_00003.npz"]:
        (tmp_path / name).write_text("")
    assert [p.name for p in stale_temp_files(tmp_path)] == ours


def test_detours_go_their_way_and_stay_inside_the_workspace():
    from steerlab.commands.grammar import AXES
    from steerlab.data import DETOUR_FLOOR, DETOUR_STEPS, detour_actions

    seen = set()
    for seed in range(40):
        start = np.array([0.29, 0.0, 0.07 if seed % 2 else 0.15, 0, 0, 0, 1.0])
        word, actions = detour_actions(start, np.random.default_rng(seed))
        seen.add(word)
        assert DETOUR_STEPS[0] <= len(actions) <= DETOUR_STEPS[1] and actions.shape[1] == 7
        travel = actions[:, :3].sum(0)
        assert travel @ np.asarray(AXES[word]) > 0.8 * np.linalg.norm(travel)
        assert (start[:3] + travel)[2] >= DETOUR_FLOOR - 0.01  # a millimetre of noise per step
        assert (actions[:, 3:6] == 0).all() and (actions[:, 6] == 1.0).all()
    assert seen == set(AXES)
