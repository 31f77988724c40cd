"""Training: the loss falls, runs are seeded, the baseline needs no labels, DDP matches one
process."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from steerlab.cli import build_parser
from steerlab.data import load_episodes
from steerlab.policy import (
    TRAIN_PRESETS,
    LabelsError,
    TrainConfig,
    dropped_steps,
    load_checkpoint,
    load_policy,
    preset_fields,
    split_episodes,
    synthetic_dataset,
    train,
)
from steerlab.policy.trainer import config_from

TINY_MODEL = {
    "text_dim": 32,
    "text_layers": 1,
    "channels": [8, 16, 16],
    "strides": [2, 2],
    "hidden": 64,
}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return synthetic_dataset(
        tmp_path_factory.mktemp("train"), num_episodes=10, steps=8, image_size=32
    )


def tiny(folder, out, **kw):
    fields = dict(
        data=str(folder),
        out=str(out),
        steps=40,
        batch_size=16,
        image_size=32,
        lr=3e-3,
        warmup_steps=5,
        val_every=20,
        log_every=5,
        model=TINY_MODEL,
        device="cpu",
        progress=False,
        num_threads=1,
    )
    fields.update(kw)
    return TrainConfig(**fields)


def test_training_lowers_the_loss_and_records_history(folder, tmp_path):
    path = train(tiny(folder, tmp_path / "s.pt"))
    ckpt = load_checkpoint(path)
    train_curve, val_curve = ckpt["history"]["train"], ckpt["history"]["val"]
    assert train_curve[0][0] == 1 and train_curve[-1][0] == 40
    assert train_curve[-1][1] < 0.6 * train_curve[0][1]
    assert [s for s, _ in val_curve] == [20, 40]
    info = ckpt["info"]
    train_eps = [ep for ep in load_episodes(folder) if ep.name in info["train_episodes"]]
    kept = sum(int((~dropped_steps(ep["actions"], ep["states"][:-1])).sum()) for ep in train_eps)
    assert (
        len(train_eps) == 9 and info["train_frames"] == kept < 9 * 8
    )  # the no-op steps are left out
    assert info["val_episodes"] and info["world_size"] == 1
    assert set(info["train_episodes"]).isdisjoint(info["val_episodes"])
    assert ckpt["train_config"]["model"] == TINY_MODEL
    assert load_policy(path, parse=lambda s: s).act(
        torch.zeros(32, 32, 3, dtype=torch.uint8).numpy(), "move left", np.zeros(7)
    ).shape == (7,)


def test_a_grasp_axis_network_learns_the_axis_and_reports_its_error(folder, tmp_path):
    model = {**TINY_MODEL, "use_grasp_axis": True}
    ckpt = load_checkpoint(train(tiny(folder, tmp_path / "axis.pt", model=model)))
    (_, first), (_, last) = ckpt["history"]["val_metrics"]
    assert last["grasp_axis_error_deg"] < first["grasp_axis_error_deg"]
    plain = tiny(folder, tmp_path / "plain.pt", steps=6, model={**model, "use_grasp_axis": False})
    assert (
        "grasp_axis_error_deg" not in load_checkpoint(train(plain))["history"]["val_metrics"][0][1]
    )


def test_same_seed_same_weights(folder, tmp_path):
    a = load_checkpoint(train(tiny(folder, tmp_path / "a.pt", steps=6)))
    b = load_checkpoint(train(tiny(folder, tmp_path / "b.pt", steps=6)))
    c = load_checkpoint(train(tiny(folder, tmp_path / "c.pt", steps=6, seed=1)))
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert a["history"] == b["history"]
    assert not all(torch.equal(a["state_dict"][k], c["state_dict"][k]) for k in a["state_dict"])


def test_baseline_trains_on_the_task_only_without_labels(folder, tmp_path):
    (tmp_path / "data").mkdir()
    for p in folder.glob("episode_*.npz"):
        (tmp_path / "data" / p.name).write_bytes(p.read_bytes())
    with pytest.raises(LabelsError, match="labels.json"):
        train(tiny(tmp_path / "data", tmp_path / "s.pt"))
    ckpt = load_checkpoint(
        train(tiny(tmp_path / "data", tmp_path / "b.pt", baseline=True, steps=4))
    )
    assert "move" not in ckpt["command_tokenizer"]["words"]  # only task words in the vocabulary
    assert "reach" in ckpt["command_tokenizer"]["words"]


def test_split_holds_out_whole_episodes():
    train_idx, val_idx = split_episodes([f"e{i}" for i in range(10)], 0.2, seed=0)
    assert len(val_idx) == 2 and sorted(train_idx + val_idx) == list(range(10))
    assert split_episodes(["only"], 0.5, seed=0) == ([0], [])
    assert split_episodes(["a", "b"], 0.01, seed=0)[1] != []


def test_config_errors_are_clear(folder, tmp_path):
    with pytest.raises(ValueError, match="steps must be a positive int"):
        tiny(folder, tmp_path / "x.pt", steps=0)
    with pytest.raises(ValueError, match="CUDA is not available|'tpu'"):
        train(
            tiny(folder, tmp_path / "x.pt", device="tpu" if torch.cuda.is_available() else "cuda")
        )
    with pytest.raises(ValueError, match="fewer than one batch"):
        train(tiny(folder, tmp_path / "x.pt", batch_size=4096))


def test_command_line_config_file_and_flags(folder, tmp_path):
    (tmp_path / "c.json").write_text(json.dumps({"model": TINY_MODEL, "steps": 3, "lr": 0.5}))
    args = build_parser().parse_args(
        [
            "train",
            "--data",
            str(folder),
            "--out",
            "o.pt",
            "--config",
            str(tmp_path / "c.json"),
            "--steps",
            "7",
            "--baseline",
        ]
    )
    cfg = config_from(TrainConfig, vars(args))
    assert (cfg.steps, cfg.lr, cfg.baseline, cfg.model) == (7, 0.5, True, TINY_MODEL)
    (tmp_path / "c.json").write_text(json.dumps({"stepz": 3}))
    with pytest.raises(ValueError, match=r"unknown TrainConfig fields \['stepz'\]"):
        config_from(TrainConfig, vars(args))


def test_presets_resolve_and_the_file_and_flags_override_them(tmp_path):
    """lesson = TrainConfig's defaults; full pins every recipe field; --config, then flags, win."""
    argv = ["train", "--data", "d", "--out", "o.pt"]
    lesson = config_from(
        TrainConfig, vars(build_parser().parse_args(argv)), preset_fields("lesson")
    )
    assert lesson == TrainConfig(data="d", out="o.pt")
    args = build_parser().parse_args([*argv, "--preset", "full", "--steps", "7"])
    full = config_from(TrainConfig, vars(args), preset_fields(args.preset))
    assert (full.steps, full.device, full.lr) == (7, "cpu", 3e-3)
    (tmp_path / "c.json").write_text(json.dumps({"lr": 0.5, "device": "auto"}))
    args = build_parser().parse_args(
        [*argv, "--preset", "full", "--config", str(tmp_path / "c.json"), "--device", "cuda"]
    )
    cfg = config_from(TrainConfig, vars(args), preset_fields(args.preset))
    assert (cfg.steps, cfg.lr, cfg.device) == (3000, 0.5, "cuda")
    preset_fields("full")["model"]["x"] = 1  # a caller's edit does not reach the table
    assert TRAIN_PRESETS["full"]["model"] == {"use_grasp_axis": True}
    with pytest.raises(ValueError, match="--preset 'fast': choose one of lesson, full"):
        preset_fields("fast")


def test_an_unknown_preset_is_one_error_line_and_exit_2(tmp_path, capsys):
    from steerlab import cli

    code = cli.main(
        ["train", "--data", str(tmp_path), "--out", str(tmp_path / "o.pt"), "--preset", "fast"]
    )
    assert code == 2 and "choose one of lesson, full" in capsys.readouterr().err
    assert not (tmp_path / "o.pt").exists()


@pytest.mark.parametrize("name", ["steerable", "baseline"])
def test_the_full_preset_is_the_shipped_checkpoints_recipe(name):
    """Every field `full` pins is what the shipped checkpoint's stored train_config says."""
    path = Path(__file__).resolve().parents[1] / "data_samples" / "checkpoints" / f"{name}.pt"
    stored = torch.load(path, map_location="cpu", weights_only=True)["train_config"]
    pinned = {k: v for k, v in preset_fields("full").items() if k in stored}
    assert pinned == {k: stored[k] for k in pinned}
    assert set(preset_fields("full")) - set(stored) <= {"task_share"}  # the baseline has none
    assert set(preset_fields("full")) <= set(TrainConfig.__dataclass_fields__)


def test_torchrun_two_processes_match_one_process_in_expectation(folder, tmp_path):
    """DDP (gloo, 2 CPU processes) via torchrun on ``steerlab train`` vs a single process."""
    steps = 40
    config = tmp_path / "tiny.json"
    config.write_text(
        json.dumps(
            {
                "model": TINY_MODEL,
                "image_size": 32,
                "batch_size": 16,
                "lr": 3e-3,
                "warmup_steps": 5,
                "log_every": 5,
                "val_every": steps,
                "device": "cpu",
            }
        )
    )
    common = [
        "--data",
        str(folder),
        "--config",
        str(config),
        "--steps",
        str(steps),
        "--no-progress",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    launch = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "steerlab.cli",
        "train",
        "--out",
        str(tmp_path / "ddp.pt"),
        *common,
    ]
    result = subprocess.run(launch, capture_output=True, text=True, env=env, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    ddp = load_checkpoint(tmp_path / "ddp.pt")
    args = build_parser().parse_args(["train", *common, "--out", str(tmp_path / "one.pt")])
    single = load_checkpoint(train(config_from(TrainConfig, {**vars(args), "num_threads": 1})))
    assert ddp["info"]["world_size"] == 2 and single["info"]["world_size"] == 1
    first_ddp, first_one = ddp["history"]["train"][0][1], single["history"]["train"][0][1]
    assert abs(first_ddp - first_one) < 0.1  # same initial weights; both near ln(256)
    last_ddp, last_one = ddp["history"]["train"][-1][1], single["history"]["train"][-1][1]
    assert last_ddp < 0.6 * first_ddp and last_one < 0.6 * first_one
    assert abs(last_ddp - last_one) < 0.25 * max(last_ddp, last_one) + 0.1
    val_ddp, val_one = ddp["history"]["val"][-1][1], single["history"]["val"][-1][1]
    assert abs(val_ddp - val_one) < 0.25 * max(val_ddp, val_one) + 0.1


def test_bench_train_times_the_pipeline_against_the_raw_ceiling():
    from steerlab.bench.policy import bench_train

    out = bench_train(steps=1, rounds=1, threads=1, batch_size=8, image_size=32, model=TINY_MODEL)
    assert (
        out["train_samples_per_s"] > 0
        and out["raw_samples_per_s"] > 0
        and out["pipeline_vs_raw"] > 0
    )


def test_bench_infer_times_act_beside_the_raw_network():
    from steerlab.bench.policy import bench_infer

    out = bench_infer(steps=3, busy=False)
    assert out["infer_ms_median"] > 0 and out["raw_ms_median"] > 0
    assert out["act_vs_raw"] == round(out["infer_ms_median"] / out["raw_ms_median"], 3)
    assert "busy_infer_ms_median" not in out
    assert bench_infer(steps=2)["busy_infer_ms_median"] > 0
