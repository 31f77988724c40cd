"""The command line's experiment subcommands end to end on tiny configurations: eval,
train-reasoner, the tour."""

import json
import shutil

import pytest
from reasoner_tiny import make_folder, train_tiny
from test_control_runner import ckpt  # noqa: F401  (a tiny untrained policy: the mechanics under test need no good one)

from steerlab import cli
from steerlab.conventions import SEEDS
from steerlab.policy import synthetic_dataset


def run(capsys, *argv) -> dict:
    """``steerlab ARGV --json`` in this process; its last stdout line parsed."""
    assert cli.main([*argv, "--json"]) == 0, capsys.readouterr().err[-2000:]
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, ckpt):  # noqa: F811
    """A folder laid out like data_samples/checkpoints: the tiny policy twice, two tiny
    reasoners."""
    folder = tmp_path_factory.mktemp("checkpoints")
    for name in ("steerable.pt", "baseline.pt"):
        shutil.copy(ckpt, folder / name)
    data = make_folder(tmp_path_factory)
    train_tiny(data, folder / "reasoner.pt", steps=3)
    train_tiny(data, folder / "reasoner_noreason.pt", steps=3, with_rationale=False)
    return folder


def test_train_reasoner_writes_a_checkpoint_and_summarises_it(capsys, tmp_path):
    data = synthetic_dataset(tmp_path / "d", num_episodes=10, steps=8, image_size=32)
    out = run(
        capsys,
        "train-reasoner",
        "--data",
        str(data),
        "--out",
        str(tmp_path / "n.pt"),
        "--steps",
        "2",
        "--no-reasoning",
    )
    assert set(out) == {"checkpoint", "with_rationale", "steps", "val_loss", "minutes"}
    assert out["with_rationale"] is False and out["steps"] == 2 and (tmp_path / "n.pt").is_file()


def test_train_reads_a_config_file_under_its_flags(capsys, tmp_path):
    data = synthetic_dataset(tmp_path / "d", num_episodes=10, steps=8, image_size=32)
    tiny = {"text_dim": 32, "text_layers": 1, "channels": [8, 16, 16], "strides": [2, 2]}
    config = {"model": tiny, "image_size": 32, "batch_size": 16, "steps": 9, "val_every": 2}
    (tmp_path / "c.json").write_text(json.dumps(config))
    argv = ["train", "--data", str(data), "--out", str(tmp_path / "p.pt"), "--baseline"]
    out = run(capsys, *argv, "--config", str(tmp_path / "c.json"), "--steps", "2", "--no-progress")
    assert set(out) == {"checkpoint", "baseline", "init", "steps", "val", "minutes"}
    assert out["baseline"] is True and out["steps"] == 2 and (tmp_path / "p.pt").is_file()
    assert set(out["val"]) == {
        "loss",
        "xyz_error_mm",
        "gripper_accuracy",
        "point_error_px",
        "grasp_axis_error_deg",
    }


def test_eval_oracle_writes_results_and_resumes(capsys, tmp_path, checkpoints):
    argv = [
        "eval",
        "--suite",
        "oracle",
        "--style",
        "task",
        "any",
        "--split",
        "spatial",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--policy",
        str(checkpoints / "steerable.pt"),
        "--out",
        str(tmp_path / "o.json"),
    ]
    out = run(capsys, *argv)
    assert set(out) == {
        "suite",
        "out",
        "seed",
        "metric",
        "episodes",
        "scores",
        "failures",
        "seconds",
    }
    assert out["episodes"] == 2 and set(out["scores"]) == {"task", "all styles"}
    assert out["seed"] == SEEDS["report"].start and set(out["failures"]) == {"task", "all styles"}
    assert (
        set(out["scores"]["all styles"]) == {"spatial"}
        and len(out["scores"]["task"]["spatial"]) == 2
    )
    assert json.loads((tmp_path / "o.json").read_text())["experiment"] == "oracle"
    rows = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(rows) == 2
    assert run(capsys, *argv)["scores"] == out["scores"]  # resumed: nothing ran again
    assert (tmp_path / "episodes.jsonl").read_text().splitlines() == rows


def test_eval_reasoner_runs_its_four_controllers(capsys, tmp_path, checkpoints):
    out = run(
        capsys,
        "eval",
        "--suite",
        "reasoner",
        "--split",
        "in_distribution",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--policy",
        str(checkpoints / "steerable.pt"),
        "--baseline",
        str(checkpoints / "baseline.pt"),
        "--reasoner",
        str(checkpoints / "reasoner.pt"),
        "--noreason",
        str(checkpoints / "reasoner_noreason.pt"),
        "--out",
        str(tmp_path / "r.json"),
    )
    assert out["suite"] == "reasoner" and out["episodes"] == 4
    assert set(out["scores"]) == {"reasoner", "no_reasoning", "standard", "steerable_task"}
    assert set(out["scores"]["reasoner"]) == {"in_distribution", "aggregate"}
    assert {p.name for p in tmp_path.iterdir()} == {
        "r.json",
        "reasoner.jsonl",
        "no_reasoning.jsonl",
        "standard.jsonl",
        "steerable_task.jsonl",
    }
    row = json.loads((tmp_path / "reasoner.jsonl").read_text().splitlines()[0])
    assert (
        row["high_level_stats"]["queries"] == len(row["timeline"]) > 0
    )  # the reasoner's fallbacks are counted


def test_eval_incontext_runs_one_planner(capsys, tmp_path, checkpoints):
    out = run(
        capsys,
        "eval",
        "--suite",
        "incontext",
        "--planner",
        "saycan",
        "--task",
        "spatial",
        "--queries",
        "2",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--policy",
        str(checkpoints / "steerable.pt"),
        "--out",
        str(tmp_path / "ic.json"),
    )
    assert out["metric"] == "progress %" and out["episodes"] == 1 and out["perception"] == "vlm"
    assert set(out["scores"]) == {"saycan"} and set(out["scores"]["saycan"]) == {
        "spatial",
        "aggregate",
    }
    row = json.loads((tmp_path / "incontext.jsonl").read_text().splitlines()[0])
    assert (
        json.loads(row["controller"])["high_level"] == "incontext:saycan:vlm"
        and len(row["timeline"]) == 2
    )


def test_tour_runs_every_stage(capsys, tmp_path, checkpoints):
    argv = ["tour", "--out", str(tmp_path / "tour"), "--checkpoints", str(checkpoints)]
    assert cli.main([*argv, "--workers", "1", "--train-steps", "2", "--json"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    out = json.loads(printed[-1])
    said = [line.strip() for line in printed[:-1] if line.strip()]
    assert len(said) == len(set(said)), "the tour prints a line twice"
    assert "jupyter lab notebooks/" in "\n".join(said) and "shipped run (" in "\n".join(said)
    stages = ["collect", "label", "train", "eval_policy", "oracle", "reasoner", "incontext"]
    assert set(out["seconds_per_stage"]) == set(stages) and out["fast"] is True
    assert out["collect"]["episodes"] == 4 and out["train"]["steps"] == 2
    assert set(out["eval_policy"]) >= {"task_success", "motion_agreement", "point_reaching"}
    assert (
        set(out["oracle"]["scores"]) == {"task", "all styles"} and out["incontext"]["episodes"] == 4
    )
    assert (tmp_path / "tour" / "steerable.pt").is_file()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["eval"], "--suite"),
        (["eval", "--suite", "moon"], "invalid choice: 'moon'"),
        (["eval", "--suite", "oracle", "--style", "nonsense"], "invalid choice: 'nonsense'"),
        (["eval", "--suite", "incontext", "--planner", "telepathy"], "invalid choice: 'telepathy'"),
        (["eval", "--suite", "oracle", "--episodes", "0"], "--episodes: must be >= 1"),
        (["train-reasoner", "--data", "d"], "--out"),
        (["tour", "--workers", "two"], "--workers"),
        (["collect", "--out", "d", "--bogus"], "unrecognized arguments: --bogus"),
        (["collect", "--out", "d", "--resume", "--overwrite"], "not allowed with argument"),
        (["collect", "--out", "d", "--episodes", "0"], "--episodes: must be >= 1"),
        (["eval-policy", "--policy", "p.pt", "--steer-seeds", "-2"], "--steer-seeds: must be >= 1"),
        (["learn-affordances", "--states", "many"], "--states"),
    ],
)
def test_bad_flags_are_argparse_errors(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["eval", "--suite", "incontext", "--style", "motion"],
            "--style is for --suite oracle, not --suite incontext",
        ),
        (
            ["eval", "--suite", "incontext", "--own-keypoints"],
            "--own-keypoints is for --suite oracle or reasoner, not --suite incontext",
        ),
        (
            ["eval", "--suite", "oracle", "--planner", "saycan"],
            "--planner is for --suite incontext",
        ),
        (["eval", "--suite", "oracle", "--split", "moon"], "unknown split 'moon'"),
        (["eval", "--suite", "oracle", "--policy", "missing.pt"], "missing.pt"),
        (["tour", "--checkpoints", "nowhere"], "nowhere/steerable.pt"),
        (
            ["eval", "--suite", "oracle", "--chooser", "nowhere.json"],
            "--chooser 'nowhere.json': no such file",
        ),
        (["eval", "--suite", "reasoner", "--chooser", "c.json"], "--chooser is for --suite oracle"),
    ],
)
def test_bad_values_fail_with_a_clear_message(capsys, tmp_path, checkpoints, argv, message):
    argv = [*argv, "--out", str(tmp_path / "x.json" if argv[0] == "eval" else tmp_path)]
    if "--policy" not in argv and argv[0] == "eval":
        argv += ["--policy", str(checkpoints / "steerable.pt")]
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err


def test_bad_input_is_one_line_and_a_bug_keeps_its_traceback(capsys, monkeypatch):
    def bad_input(args):
        raise FileExistsError("first line\n  second line")

    monkeypatch.setattr(cli, "cmd_label", bad_input)
    assert cli.main(["label", "d"]) == 2
    assert capsys.readouterr().err == "steerlab label: error: first line; second line\n"

    def bug(args):
        raise RuntimeError("a bug, not bad input")

    monkeypatch.setattr(cli, "cmd_label", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["label", "d"])


def test_eval_policy_keys_its_results_by_temperature_and_arm_decoding(capsys, tmp_path, ckpt):  # noqa: F811
    argv = [
        "eval-policy",
        "--policy",
        str(ckpt),
        "--episodes",
        "1",
        "--families",
        "reach",
        "--workers",
        "1",
        "--no-steerability",
        "--results",
        str(tmp_path / "r.jsonl"),
    ]
    default = run(capsys, *argv)
    greedy = run(capsys, *argv, "--temperature", "0")
    drawn = run(capsys, *argv, "--arm", "draw")
    own = run(capsys, *argv, "--own-keypoints")
    assert default["temperature"] == 1.0 and greedy["temperature"] == 0.0
    assert default["arm"] == "mean" and drawn["arm"] == "draw"
    assert default["ground_points"] is True and own["ground_points"] is False
    rows = [json.loads(line) for line in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert (
        len(rows) == 4 and len({r["controller"] for r in rows}) == 4
    )  # no run reused another's row
