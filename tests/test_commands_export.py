"""LeRobot v3.0 export, read by its real clients: HF ``datasets`` (images as images, the dataset
card's config), LeRobot's own ``LeRobotDataset`` where its wheel is installed, and LeRobot's
language-column rules checked row by row; the commands read back match the labels."""

import importlib
import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from commands_synthetic import make_episode
from PIL import Image

from steerlab.commands import label_dataset, parse, read_labels, style_of
from steerlab.commands.lerobot_export import export_lerobot, read_lerobot_commands
from steerlab.commands.lerobot_language import language_rows

datasets = pytest.importorskip(
    "datasets", reason="HF datasets is in .[test]: pip install -e .[test]"
)

IMAGE_KEY = "observation.images.image"
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
LANGUAGE = ("language_persistent", "language_events")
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
# LeRobot's language rules, as lerobot/datasets/language.py states them (written out here, not
# imported from steerlab, so a wrong registry there fails this test); point and combination are
# the project styles steerlab registers as view-dependent events
PERSISTENT_STYLES = {"subtask", "plan", "memory", "motion", "task_aug"}
EVENT_STYLES = {"interjection", "vqa", "trace", "point", "combination"}
VIEW_DEPENDENT = {"vqa", "trace", "point", "combination"}
ROLES = {"user", "assistant", "system", "tool"}
PERSISTENT_FIELDS = ["role", "content", "style", "timestamp", "camera", "tool_calls"]
EVENT_FIELDS = ["role", "content", "style", "camera", "tool_calls"]
OURS = {"task_aug": "task", "subtask": "subtask", "motion": "motion", "trace": "trace"}
OURS |= {"point": "point", "combination": "combination"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dataset")
    episodes = [make_episode(i, image_size=12) for i in range(4)]
    for ep in episodes:
        ep.save(folder / f"{ep.name}.npz")
    label_dataset(folder, seed=0)
    return folder, episodes, export_lerobot(folder, folder.parent / "lerobot", seed=0)


@pytest.fixture(scope="module")
def plain(exported):
    """The same episodes exported without the language columns (for LeRobot 0.4 readers)."""
    folder = exported[0]
    return export_lerobot(folder, folder.parent / "lerobot_plain", seed=0, language=False)


def info_of(out):
    return json.loads((out / "meta/info.json").read_text())


def test_tree_and_info(exported):
    _, episodes, out = exported
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert files == [
        "README.md",
        "data/chunk-000/file-000.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
    ]
    info = info_of(out)
    assert INFO_KEYS <= set(info) and info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 4 and info["total_frames"] == sum(
        ep.num_steps for ep in episodes
    )
    assert info["data_path"].format(chunk_index=0, file_index=0) == DATA
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert info["features"][key]["shape"] == [1]
    assert info["features"][IMAGE_KEY] == {
        "dtype": "image",
        "shape": [12, 12, 3],
        "names": ["height", "width", "channels"],
        "fps": 5,
    }
    assert all(ft["fps"] == info["fps"] for ft in info["features"].values())
    for key in LANGUAGE:
        assert {k: v for k, v in info["features"][key].items() if k != "fps"} == {
            "dtype": "language",
            "shape": [1],
            "names": None,
        }


def test_parquet_columns_follow_info_and_carry_hf_features(exported):
    _, _, out = exported
    info = info_of(out)
    schema = pq.read_schema(out / DATA)
    assert schema.names == list(info["features"])  # LeRobot casts to info's order
    hf = json.loads(schema.metadata[b"huggingface"])["info"]["features"]
    assert list(hf) == schema.names and hf[IMAGE_KEY] == {"_type": "Image"}
    assert pq.read_schema(out / EPISODES).metadata[b"huggingface"]


def test_hf_datasets_decodes_images_and_frames_match_the_episodes(exported):
    _, episodes, out = exported
    ds = datasets.load_dataset(str(out), split="train")  # the card's config: data/*/*.parquet
    assert len(ds) == info_of(out)["total_frames"]
    assert isinstance(ds.features[IMAGE_KEY], datasets.Image)
    eps = datasets.Dataset.from_parquet(str(out / EPISODES))
    assert EPISODE_COLUMNS <= set(eps.column_names)
    assert list(eps["length"]) == [ep.num_steps for ep in episodes]
    assert list(ds["index"]) == list(range(len(ds)))
    for row, ep in zip(eps, episodes):
        assert row["dataset_to_index"] - row["dataset_from_index"] == row["length"]
        frames = ds.select(range(row["dataset_from_index"], row["dataset_to_index"]))
        assert set(frames["episode_index"]) == {row["episode_index"]}
        assert list(frames["frame_index"]) == list(range(ep.num_steps))
        np.testing.assert_allclose(np.stack(frames["action"]), ep["actions"], rtol=1e-6)
        np.testing.assert_allclose(np.stack(frames["observation.state"]), ep["states"][:-1], 1e-6)
        for t in (0, ep.num_steps - 1):
            image = frames[t][IMAGE_KEY]
            assert isinstance(image, Image.Image)
            np.testing.assert_array_equal(np.asarray(image), ep["images"][t])


def test_every_language_row_follows_lerobots_rules(exported):
    _, _, out = exported
    ds = datasets.Dataset.from_parquet(str(out / DATA))
    info = info_of(out)
    cameras = {k for k, v in info["features"].items() if v["dtype"] == "image"}
    by_episode: dict[int, list] = {}
    for row in ds.remove_columns([IMAGE_KEY]):
        by_episode.setdefault(row["episode_index"], []).append(row)
    n_rows = 0
    for ep, frames in by_episode.items():
        persistent = frames[0]["language_persistent"]
        times = {f["timestamp"] for f in frames}
        assert all(f["language_persistent"] == persistent for f in frames), ep  # broadcast
        assert persistent == sorted(
            persistent, key=lambda r: (r["timestamp"], r["style"], r["role"])
        )
        ties = [(r["style"], r["role"], r["timestamp"]) for r in persistent]
        assert all(ties.count(k) == 1 for k in ties if k[0] != "task_aug"), ep
        for r in persistent:
            assert list(r) == PERSISTENT_FIELDS and r["style"] in PERSISTENT_STYLES, r
            assert r["timestamp"] in times and r["camera"] is None, r
        for f in frames:
            keys = [(r["style"], r["role"], r["camera"]) for r in f["language_events"]]
            assert len(set(keys)) == len(keys), f["language_events"]  # emitted_at is unambiguous
            for r in f["language_events"]:
                assert list(r) == EVENT_FIELDS and r["style"] in EVENT_STYLES, r
                assert (r["camera"] in cameras) == (r["style"] in VIEW_DEPENDENT), r
                assert r["camera"] is None or r["style"] in VIEW_DEPENDENT, r
        for r in persistent + [r for f in frames for r in f["language_events"]]:
            assert r["role"] in ROLES and r["content"] and r["tool_calls"] is None, r
            assert r["role"] == ("user" if r["style"] == "task_aug" else "assistant"), r
            assert r["style"] == "task_aug" or style_of(parse(r["content"])) == OURS[r["style"]]
            n_rows += 1
    assert n_rows > 100


def test_commands_read_back_are_the_labelled_pools(exported):
    folder, episodes, out = exported
    labels = read_labels(folder)["episodes"]
    commands = read_lerobot_commands(out)
    assert sorted(commands) == list(range(len(episodes)))
    styles_seen = set()
    for e, ep in enumerate(episodes):
        frames = commands[e]
        assert len(frames) == ep.num_steps
        tasks = [t for t, s in frames[0] if s == "task"]
        assert tasks[0] == ep.instruction
        assert all([t for t, s in f if s == "task"] == tasks for f in frames)
        for seg in labels[ep.name]:
            length = seg["end"] - seg["start"]
            got = {(t, s) for f in frames[seg["start"] : seg["end"]] for t, s in f if s != "task"}
            want = set()
            for style in {s for s in seg["styles"] if s != "task"}:
                texts = [t for t, s in zip(seg["commands"], seg["styles"]) if s == style]
                want |= {(t, style) for t in texts[:length]}  # at most one per frame
            assert got == want, (ep.name, seg["start"])
            assert {t for t, s in zip(seg["commands"], seg["styles"]) if s == "task"} <= set(tasks)
            styles_seen |= {s for _, s in got}
        for t, frame in enumerate(frames):
            for text, style in frame:
                assert style_of(parse(text)) == style or style == "task", (t, text)
    assert styles_seen == {"subtask", "motion", "trace", "point", "combination"}


def test_tasks_round_trip_to_the_segment_pools(exported):
    folder, episodes, out = exported
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == list(range(len(tasks)))
    text_of = {int(i): t for t, i in tasks["task_index"].items()}
    assert all(tasks.loc[t, "task_index"] == i for i, t in text_of.items())
    df = pq.read_table(out / DATA, columns=["episode_index", "task_index"]).to_pandas()
    labels = read_labels(folder)["episodes"]
    eps = pd.read_parquet(out / EPISODES)
    for ep, row in zip(episodes, eps.itertuples()):
        frames = df[df["episode_index"] == row.episode_index]
        texts = [text_of[i] for i in frames["task_index"]]
        assert list(row.tasks) == list(dict.fromkeys(texts))
        for seg in labels[ep.name]:
            assert set(texts[seg["start"] : seg["end"]]) <= set(seg["commands"])
    assert len(set(text_of.values())) > 3 * len(episodes)  # frames really carry varied commands


def test_stats_cover_every_feature_and_every_episode(exported):
    _, episodes, out = exported
    stats = json.loads((out / "meta/stats.json").read_text())
    info = info_of(out)
    numeric = [k for k, v in info["features"].items() if v["dtype"] != "language"]
    assert set(stats) == set(numeric)
    for key, s in stats.items():
        assert STAT_KEYS <= set(s), key
    assert np.asarray(stats[IMAGE_KEY]["mean"]).shape == (3, 1, 1)
    assert len(stats["action"]["q99"]) == 7
    eps = pd.read_parquet(out / EPISODES)
    assert {f"stats/{k}/{s}" for k in numeric for s in STAT_KEYS} <= set(eps.columns)
    for row, ep in zip(eps.to_dict("records"), episodes):
        assert list(row["stats/action/count"]) == [ep.num_steps]
        np.testing.assert_allclose(row["stats/action/min"], ep["actions"].min(0), rtol=1e-6)
        np.testing.assert_allclose(row["stats/action/max"], ep["actions"].max(0), rtol=1e-6)
        assert row["stats/frame_index/max"][0] == ep.num_steps - 1
        pixels = ep["images"][: ep.num_steps].reshape(-1, 3) / 255.0  # every frame: T < 500
        want = {"min": pixels.min(0), "max": pixels.max(0), "mean": pixels.mean(0)}
        want |= {"std": pixels.std(0), "q01": np.quantile(pixels, 0.01, axis=0)}
        want |= {"q50": np.quantile(pixels, 0.5, axis=0), "q99": np.quantile(pixels, 0.99, axis=0)}
        for stat, value in want.items():
            got = np.stack([np.stack(c) for c in row[f"stats/{IMAGE_KEY}/{stat}"]])
            assert got.shape == (3, 1, 1)
            np.testing.assert_allclose(got.ravel(), value, atol=1e-12, err_msg=stat)


def test_dataset_card_has_lerobots_front_matter(exported):
    _, _, out = exported
    card = pytest.importorskip("huggingface_hub").DatasetCard.load(out / "README.md")
    data = card.data.to_dict()
    assert "LeRobot" in data["tags"] and data["task_categories"] == ["robotics"]
    assert data["configs"] == [{"config_name": "default", "data_files": "data/*/*.parquet"}]
    assert '"codebase_version": "v3.0"' in card.text


def test_language_false_leaves_the_columns_out(exported, plain):
    _, _, out = exported
    info = info_of(plain)
    assert not set(LANGUAGE) & set(info["features"])
    assert pq.read_schema(plain / DATA).names == list(info["features"])
    a = pq.read_table(out / DATA, columns=["action", "task_index"])
    assert a.equals(pq.read_table(plain / DATA, columns=["action", "task_index"]))
    with pytest.raises(ValueError, match="language_persistent.*language=False"):
        read_lerobot_commands(plain)
    with pytest.raises(FileNotFoundError, match="not a LeRobot"):
        read_lerobot_commands(plain / "meta")


def _lerobot_main_features(info: dict):
    """The HF features LeRobot's main branch builds from info.json (its
    ``get_hf_features_from_features`` with the language columns; tool calls as ``Json`` where
    ``datasets`` has it)."""
    json_ = datasets.Json() if hasattr(datasets, "Json") else datasets.Value("string")
    row = {k: datasets.Value("string") for k in ("role", "content", "style")}
    row_end = {"camera": datasets.Value("string"), "tool_calls": datasets.List(json_)}
    out = {}
    for key, ft in info["features"].items():
        if key == "language_persistent":
            out[key] = datasets.List({**row, "timestamp": datasets.Value("float32"), **row_end})
        elif key == "language_events":
            out[key] = datasets.List({**row, **row_end})
        elif ft["dtype"] == "image":
            out[key] = datasets.Image()
        elif ft["shape"] == [1]:
            out[key] = datasets.Value(ft["dtype"])
        else:
            out[key] = datasets.List(datasets.Value(ft["dtype"]), length=ft["shape"][0])
    return datasets.Features(out)


def test_the_export_casts_to_the_features_lerobot_main_builds(exported):
    """LeRobot loads the whole set with ``from_parquet(features=...)`` and an episode subset by a
    pyarrow filter and ``table.cast(features.arrow_schema)``: both need names, order and types."""
    pa_ds = pytest.importorskip("pyarrow.dataset")
    _, episodes, out = exported
    features = _lerobot_main_features(info_of(out))
    whole = datasets.Dataset.from_parquet(str(out / DATA), features=features)
    assert len(whole) == sum(ep.num_steps for ep in episodes)
    table = pa_ds.dataset([out / DATA], format="parquet").to_table(
        filter=pa_ds.field("episode_index").isin([1, 3])
    )
    subset = datasets.Dataset(table.cast(features.arrow_schema))
    assert len(subset) == episodes[1].num_steps + episodes[3].num_steps
    row = subset[0]
    assert isinstance(row[IMAGE_KEY], Image.Image) and row["language_persistent"]
    assert row["language_persistent"] == whole[row["index"]]["language_persistent"]


def _lerobot_dataset():
    """LeRobot's ``LeRobotDataset`` class and whether it reads language columns, or a skip."""
    for package in ("lerobot", "ledataset"):  # ledataset: the lerobot-dataset wheel
        try:
            module = importlib.import_module(f"{package}.datasets.lerobot_dataset")
        except ImportError as exc:
            reason = f"{package}: {exc}"
            continue
        language = importlib.util.find_spec(f"{package}.datasets.language") is not None
        return module.LeRobotDataset, language
    pytest.skip(
        f"LeRobot is not installed ({reason}); the lerobot-dataset 0.4.4 wheel needs a torchvision "
        "that matches the CPU torch, which PyPI does not have"
    )


@pytest.mark.parametrize("episodes", [None, [1, 3]])
def test_lerobot_dataset_loads_the_export_whole_and_by_episode(exported, plain, episodes):
    LeRobotDataset, reads_language = _lerobot_dataset()
    _, eps, out = exported
    roots = [plain, out] if reads_language else [plain]  # LeRobot 0.4 refuses dtype "language"
    for root in roots:
        ds = LeRobotDataset("steerlab/export-test", root=root, episodes=episodes)
        chosen = [eps[i] for i in episodes or range(len(eps))]
        assert ds.num_episodes == len(chosen) and len(ds) == sum(ep.num_steps for ep in chosen)
        first = 0
        for e, ep in zip(episodes or range(len(eps)), chosen):
            for t in (0, ep.num_steps - 1):
                item = ds[first + t]
                assert int(item["episode_index"]) == e and int(item["frame_index"]) == t
                np.testing.assert_allclose(item["action"].numpy(), ep["actions"][t], rtol=1e-6)
                image = (item[IMAGE_KEY].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                np.testing.assert_array_equal(image, ep["images"][t])
                assert item["task"]
            first += ep.num_steps


def test_overlapping_segments_are_refused_not_written_as_ambiguous_rows():
    segments = [
        {"start": 0, "end": 3, "commands": ["move left", "shift down"], "styles": ["motion"] * 2},
        {"start": 1, "end": 4, "commands": ["move up"], "styles": ["motion"]},
    ]
    with pytest.raises(ValueError, match=r"segments overlap.*'motion', 'assistant', 0.2"):
        language_rows(segments, "reach for the carrot", [0.0, 0.2, 0.4, 0.6], IMAGE_KEY)


def test_export_refuses_an_existing_target_and_unlabelled_data(exported, tmp_path):
    folder, _, out = exported
    with pytest.raises(FileExistsError):
        export_lerobot(folder, out)
    make_episode(9).save(tmp_path / "episode_000009.npz")
    with pytest.raises(FileNotFoundError, match="label"):
        export_lerobot(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_export_folder_has_the_umasks_mode(exported):
    _, _, out = exported
    assert out.stat().st_mode == (out / "data").stat().st_mode  # not mkdtemp's 0700
