"""LeRobot v3.0 export: the tree, info.json, parquet schemas, frame counts and the tasks round trip."""

import io
import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from commands_synthetic import make_episode
from PIL import Image

from steerlab.commands import label_dataset, read_labels
from steerlab.commands.lerobot_export import export_lerobot

INFO_KEYS = {
    "codebase_version",
    "robot_type",
    "fps",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "data_path",
    "video_path",
    "splits",
    "features",
}
EPISODE_COLUMNS = {
    "episode_index",
    "tasks",
    "length",
    "dataset_from_index",
    "dataset_to_index",
    "data/chunk_index",
    "data/file_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
}
STAT_KEYS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dataset")
    episodes = [make_episode(i, image_size=12) for i in range(3)]
    for ep in episodes:
        ep.save(folder / f"{ep.name}.npz")
    label_dataset(folder, seed=0)
    return folder, episodes, export_lerobot(folder, folder.parent / "lerobot", seed=0)


def test_tree_and_info(exported):
    _, episodes, out = exported
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert files == [
        "data/chunk-000/file-000.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
    ]
    info = json.loads((out / "meta/info.json").read_text())
    assert INFO_KEYS <= set(info) and info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(
        ep.num_steps for ep in episodes
    )
    assert (
        info["data_path"].format(chunk_index=0, file_index=0) == "data/chunk-000/file-000.parquet"
    )
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert info["features"][key]["shape"] == [1]
    assert info["features"]["observation.images.image"] == {
        "dtype": "image",
        "shape": [12, 12, 3],
        "names": ["height", "width", "channels"],
    }


def test_data_matches_features_and_episodes(exported):
    _, episodes, out = exported
    info = json.loads((out / "meta/info.json").read_text())
    table = pq.read_table(out / "data/chunk-000/file-000.parquet")
    assert set(table.column_names) == set(info["features"])
    assert table.num_rows == info["total_frames"]
    image = table.schema.field("observation.images.image").type
    assert [image.field(i).name for i in range(image.num_fields)] == ["bytes", "path"]
    for key in ("observation.state", "action"):
        assert table.schema.field(key).type.list_size == info["features"][key]["shape"][0]
    df = table.to_pandas()
    eps = pd.read_parquet(out / "meta/episodes/chunk-000/file-000.parquet")
    assert set(eps.columns) == EPISODE_COLUMNS
    assert (eps["dataset_to_index"] - eps["dataset_from_index"] == eps["length"]).all()
    assert list(eps["length"]) == [ep.num_steps for ep in episodes]
    assert list(df["index"]) == list(range(len(df)))
    for row, ep in zip(eps.itertuples(), episodes):
        frames = df.iloc[row.dataset_from_index : row.dataset_to_index]
        assert (frames["episode_index"] == row.episode_index).all()
        assert list(frames["frame_index"]) == list(range(ep.num_steps))
        np.testing.assert_allclose(np.stack(frames["action"]), ep["actions"])
        np.testing.assert_allclose(np.stack(frames["observation.state"]), ep["states"][:-1])
        first = Image.open(io.BytesIO(frames.iloc[0]["observation.images.image"]["bytes"]))
        np.testing.assert_array_equal(np.asarray(first), ep["images"][0])


def test_tasks_round_trip_to_the_segment_pools(exported):
    folder, episodes, out = exported
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == list(range(len(tasks)))
    text_of = {int(i): t for t, i in tasks["task_index"].items()}
    assert all(tasks.loc[t, "task_index"] == i for i, t in text_of.items())
    df = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pandas()
    labels = read_labels(folder)["episodes"]
    eps = pd.read_parquet(out / "meta/episodes/chunk-000/file-000.parquet")
    for ep, row in zip(episodes, eps.itertuples()):
        frames = df[df["episode_index"] == row.episode_index]
        texts = [text_of[i] for i in frames["task_index"]]
        assert list(row.tasks) == list(dict.fromkeys(texts))
        for seg in labels[ep.name]:
            assert set(texts[seg["start"] : seg["end"]]) <= set(seg["commands"])
    assert len(set(text_of.values())) > 3 * len(episodes)  # frames really carry varied commands


def test_stats_cover_every_feature(exported):
    _, _, out = exported
    stats = json.loads((out / "meta/stats.json").read_text())
    info = json.loads((out / "meta/info.json").read_text())
    assert set(stats) == set(info["features"])
    for key, s in stats.items():
        assert STAT_KEYS <= set(s), key
    assert np.asarray(stats["observation.images.image"]["mean"]).shape == (3, 1, 1)
    assert len(stats["action"]["q99"]) == 7


def test_export_refuses_an_existing_target_and_unlabelled_data(exported, tmp_path):
    folder, _, out = exported
    with pytest.raises(FileExistsError):
        export_lerobot(folder, out)
    make_episode(9).save(tmp_path / "episode_000009.npz")
    with pytest.raises(FileNotFoundError, match="label_dataset"):
        export_lerobot(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()
