"""The faults of issue 22, caused as a hostile user would, each through the real command line.

Every bad input ends in one line ``steerlab <cmd>: error: ...`` naming the file or the value, exit
code 2 and no traceback; what was on disk before is there after, byte for byte, and nothing half
written or mixed is left. `cli.main` runs in this process; the killed collection runs the venv's
``steerlab`` console script.
"""

import json
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from commands_synthetic import make_episode
from test_control_runner import ckpt  # noqa: F401  (a tiny untrained policy)

from steerlab import cli
from steerlab.data import Episode, load_episodes
from steerlab.io import file_digest
from steerlab.policy import load_policy
from steerlab.sim import SteerEnv, sample_task

STEERLAB = Path(sys.executable).with_name("steerlab")  # this venv's console script
SHIPPED = Path(__file__).parents[1] / "data_samples" / "checkpoints"
#: a quick run: two short reach episodes, one process (episode i has seed 5 + i)
RUN = ["collect", "--episodes", "2", "--workers", "1", "--families", "reach", "--seed", "5"]


def snapshot(folder: Path) -> dict[str, str]:
    """``{path under folder: digest}`` of every file there, hidden ones too."""
    return {
        str(p.relative_to(folder)): file_digest(p) for p in sorted(folder.rglob("*")) if p.is_file()
    }


def refused(capsys, argv: list[str], *needles: str) -> str:
    """Run ``steerlab ARGV``: exit code 2, one error line holding every needle, no traceback."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [line for line in re.split(r"[\r\n]", err) if "error:" in line]
    assert len(lines) == 1 and lines[0].startswith(f"steerlab {argv[0]}: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def same_episode(x: Episode, y: Episode) -> None:
    """Same name, meta and arrays."""
    assert x.name == y.name and x.meta == y.meta
    assert sorted(x.arrays.keys()) == sorted(y.arrays.keys())
    for key in x.arrays.keys():
        np.testing.assert_array_equal(x[key], y[key], err_msg=f"{x.name}: {key}")


def same_episodes(a: Path, b: Path) -> None:
    """The two folders hold the same episodes."""
    left, right = load_episodes(a), load_episodes(b)
    assert [e.name for e in left] == [e.name for e in right]
    for x, y in zip(left, right):
        same_episode(x, y)


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """`RUN` collected without interruption."""
    out = tmp_path_factory.mktemp("whole") / "data"
    assert cli.main([*RUN, "--out", str(out)]) == 0
    return out


def test_a_killed_collection_resumes_to_the_run_it_would_have_been(capsys, tmp_path, whole):
    assert STEERLAB.is_file(), f"no console script at {STEERLAB}: pip install -e ."
    out = tmp_path / "data"
    proc = subprocess.Popen(
        [str(STEERLAB), *RUN, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while not (out / "episode_00005.npz").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "collect ended early"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert [p.name for p in out.glob("episode_*.npz")] == ["episode_00005.npz"]  # cut short
    for episode in load_episodes(out):  # what the kill left is whole
        episode.validate()
    (out / ".episode_00006.npz.k1ll3d.tmp").write_bytes(b"PK\x03\x04 half an episode")
    assert cli.main(["label", str(out)]) == 0  # labels of the half run: stale once it completes
    capsys.readouterr()
    before = snapshot(out)

    refused(capsys, [*RUN, "--out", str(out)], f"{str(out)!r} is not empty", "--resume")
    other = [*RUN[:-1], "6", "--out", str(out), "--resume"]
    refused(capsys, other, "cannot resume", "seed=5", "seed=6")
    assert snapshot(out) == before  # refusals touch nothing

    assert cli.main([*RUN, "--out", str(out), "--resume", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["resumed"] == 1
    assert not list(out.glob(".*tmp"))  # the stale temp file is gone
    assert file_digest(out / "episode_00005.npz") == before["episode_00005.npz"]  # kept as it was
    same_episodes(out, whole)

    stale = "episode_00006.npz is not in it"
    relabel = f"relabel with `steerlab label {out}`"
    train = ["--data", str(out), "--out", str(tmp_path / "p.pt"), "--steps", "1"]
    refused(capsys, ["train", *train], stale, relabel)
    refused(capsys, ["train", *train, "--baseline"], stale, relabel)
    refused(capsys, ["train-reasoner", *train], stale, relabel)
    refused(capsys, ["export-lerobot", str(out), str(tmp_path / "lerobot")], stale, relabel)
    assert [p.name for p in tmp_path.iterdir()] == ["data"]  # no checkpoint, no export


def test_a_run_recorded_before_the_later_options_resumes_as_one_without_them(
    capsys, tmp_path, whole
):
    from steerlab.data import LATER_OPTIONS

    out = tmp_path / "data"
    out.mkdir()
    for p in whole.iterdir():
        (out / p.name).write_bytes(p.read_bytes())
    record = json.loads((out / "collection.json").read_text())
    for key in LATER_OPTIONS:
        del record["settings"][key]
    (out / "collection.json").write_text(json.dumps(record))
    assert cli.main([*RUN, "--out", str(out), "--resume", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["resumed"] == summary["episodes"]
    refused(capsys, [*RUN, "--out", str(out), "--resume", "--visit", "0.5"], "visit=0.0")


def test_overwrite_replaces_only_steerlabs_own_files(capsys, tmp_path, whole):
    out = tmp_path / "data"
    out.mkdir()
    for p in whole.iterdir():
        (out / p.name).write_bytes(p.read_bytes())
    (out / "labels.json").write_text("{}")
    (out / ".labels.json.x.tmp").write_text("{")
    (out / "notes.txt").write_text("mine")
    argv = [*RUN[:2], "1", *RUN[3:], "--out", str(out)]
    assert cli.main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "collection.json",
        "episode_00005.npz",
        "notes.txt",
    ]
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "collection.json").read_text())["settings"]["episodes"] == 1
    same_episode(Episode.load(out / "episode_00005.npz"), Episode.load(whole / "episode_00005.npz"))


@pytest.fixture
def labelled(tmp_path):
    """Four labelled synthetic put episodes (`steerlab label`)."""
    folder = tmp_path / "data"
    for k in range(4):
        make_episode(k, name=f"episode_{k:05d}", image_size=16).save(
            folder / f"episode_{k:05d}.npz"
        )
    assert cli.main(["label", str(folder)]) == 0
    return folder


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def flip_a_byte(path: Path) -> None:
    """Damage the compressed states inside the zip (the labeller reads them); its directory stays
    intact, so only reading that array fails (a bad CRC or deflate stream)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("states.npy")
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage, why",
    [
        (truncate, "is unreadable: File is not a zip file"),
        (flip_a_byte, "field 'states' is unreadable"),
    ],
)
def test_damaged_episodes_are_named_and_nothing_is_written(capsys, tmp_path, labelled, damage, why):
    victim = labelled / "episode_00002.npz"
    damage(victim)
    before = snapshot(labelled)
    name = str(victim)
    refused(capsys, ["label", str(labelled)], name, why)
    refused(capsys, ["export-lerobot", str(labelled), str(tmp_path / "x")], victim.name)
    train = ["--data", str(labelled), "--out", str(tmp_path / "p.pt"), "--steps", "1"]
    refused(capsys, ["train", *train], victim.name)
    assert snapshot(labelled) == before  # labels.json is the old one, unchanged
    (labelled / "labels.json").unlink()
    refused(capsys, ["train", *train, "--baseline"], name, why)  # no labels: the episode itself
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_changed_episodes_and_an_existing_export_target_are_refused(capsys, tmp_path, labelled):
    first = labelled / "episode_00000.npz"
    first.write_bytes((labelled / "episode_00001.npz").read_bytes())  # another episode's bytes
    before = snapshot(labelled)
    changed = "episode_00000.npz changed since it was labelled"
    refused(capsys, ["export-lerobot", str(labelled), str(tmp_path / "x")], changed)
    train = ["--data", str(labelled), "--out", str(tmp_path / "r.pt"), "--steps", "1"]
    refused(capsys, ["train-reasoner", *train], changed, "steerlab label")
    assert cli.main(["label", str(labelled)]) == 0  # the fix the message names
    target = tmp_path / "x"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    refused(capsys, ["export-lerobot", str(labelled), str(target)], f"{str(target)!r}", "exists")
    assert snapshot(target) == {"keep.txt": file_digest(target / "keep.txt")}
    assert snapshot(labelled).keys() == before.keys()


@pytest.mark.parametrize(
    "make, why",
    [
        (lambda p, good: p.write_text("hello, I am a text file\n"), "a text file"),
        (lambda p, good: p.write_bytes(good.read_bytes()[:4000]), "truncated or damaged zip"),
        (
            lambda p, good: p.write_bytes((SHIPPED / "reasoner.pt").read_bytes()),
            "it holds a steerlab reasoner checkpoint",
        ),
    ],
)
def test_bad_policy_checkpoints_fail_before_any_results_file(capsys, tmp_path, ckpt, make, why):  # noqa: F811
    bad = tmp_path / "bad.pt"
    make(bad, ckpt)
    results = tmp_path / "runs" / "r.jsonl"
    argv = ["eval-policy", "--policy", str(bad), "--results", str(results), "--episodes", "1"]
    refused(capsys, [*argv, "--families", "reach", "--workers", "1"], f"{str(bad)!r}", why)
    assert not (tmp_path / "runs").exists()


def test_a_policy_given_as_reasoner_fails_before_any_results_file(capsys, tmp_path, ckpt):  # noqa: F811
    out = tmp_path / "runs" / "r.json"
    argv = ["eval", "--suite", "reasoner", "--split", "in_distribution", "--episodes", "1"]
    argv += ["--policy", str(ckpt), "--baseline", str(ckpt), "--reasoner", str(ckpt)]
    refused(
        capsys,
        [*argv, "--workers", "1", "--out", str(out)],
        "is not a steerlab reasoner checkpoint",
        "it holds a steerlab policy checkpoint",
    )
    assert not (tmp_path / "runs").exists()


def test_negative_steering_seeds_are_an_argparse_error(capsys, tmp_path, ckpt):  # noqa: F811
    results = tmp_path / "r.jsonl"
    with pytest.raises(SystemExit) as exc:
        cli.main(
            ["eval-policy", "--policy", str(ckpt), "--steer-seeds", "-2", "--results", str(results)]
        )
    assert exc.value.code == 2 and "--steer-seeds: must be >= 1, got -2" in capsys.readouterr().err
    assert not results.exists()


def test_complex_and_nan_actions_are_refused_before_anything_moves():
    task, layout = sample_task("reach", np.random.default_rng(0))
    env = SteerEnv(task, image_size=32)
    try:
        env.reset(seed=0, options={"layout": layout})
        qpos, target = env.data.qpos.copy(), env.target_pose[0]
        for bad, why in (
            (np.array([0.01j, 0, 0, 0, 0, 0, 1]), "dtype complex128"),
            ([0, 0, 0, 0, 0, 0, complex(1, 0)], "dtype complex128"),
            ([0, np.nan, 0, 0, 0, 0, 1], "non-finite"),
        ):
            with pytest.raises(ValueError, match=why):
                env.step(bad)
        assert np.array_equal(env.data.qpos, qpos) and env.steps == 0
        assert np.array_equal(env.target_pose[0], target)
    finally:
        env.close()


def test_bad_states_and_images_are_refused_before_the_network_runs(ckpt):  # noqa: F811
    policy = load_policy(ckpt)

    def network(*args, **kwargs):
        raise AssertionError("the network ran")

    policy.model.sample = network
    image = np.zeros((32, 32, 3), np.uint8)
    state = np.zeros(7, np.float32)
    for kwargs, why in (
        ({"state": np.full(7, np.nan)}, r"state must be finite.*non-finite entries at indices"),
        ({"state": np.r_[state[:6], np.inf]}, r"non-finite entries at indices \[6\]"),
        ({"state": state + 1j}, "dtype complex"),
        ({"state": state[:6]}, r"shape \(6,\)"),
        ({"state": state, "image": image.astype(np.float32)}, "dtype float32"),
        ({"state": state, "image": image[None]}, r"shape \(1, 32, 32, 3\)"),
    ):
        with pytest.raises(ValueError, match=why):
            policy.act(kwargs.get("image", image), "move left", kwargs["state"])


def test_bad_collection_settings_write_nothing(capsys, tmp_path):
    out = tmp_path / "data"
    refused(capsys, [*RUN, "--out", str(out), "--detour", "2"], "detour=2.0")
    refused(capsys, [*RUN, "--out", str(out), "--visit", "-0.5"], "visit=-0.5")
    refused(capsys, [*RUN, "--out", str(out), "--detour-stop", "-1"], "detour_stop=-1")
    refused(capsys, [*RUN[:6], "juggle", "--out", str(out)], "'juggle'")
    assert not out.exists()
