"""Reasoner training: the loss falls, runs are seeded, checkpoints fail loudly, the ablation has
no rationale."""

import pytest
import torch
from reasoner_tiny import make_folder, train_tiny

from steerlab.cli import build_parser
from steerlab.policy import CheckpointError, LabelsError, load_labels
from steerlab.policy.trainer import config_from
from steerlab.reasoner import ReasonerConfig, load_reasoner_checkpoint, token_loss
from steerlab.reasoner.checkpoint import FORMAT_VERSION


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return make_folder(tmp_path_factory)


@pytest.fixture(scope="module")
def ckpt_path(folder, tmp_path_factory):
    return train_tiny(folder, tmp_path_factory.mktemp("ckpt") / "r.pt")


def test_training_lowers_the_loss_and_records_history(ckpt_path):
    ckpt, net, vocab = load_reasoner_checkpoint(ckpt_path)
    curve = ckpt["history"]["train"]
    assert curve[0][0] == 1 and curve[-1][0] == 30 and curve[-1][1] < 0.7 * curve[0][1]
    assert [s for s, _ in ckpt["history"]["val"]] == [15, 30]
    assert ckpt["with_rationale"] and ckpt["info"]["train_frames"] == 9 * 8
    assert (
        ckpt["templates"].dtype == torch.int16
        and len(ckpt["templates"]) == ckpt["info"]["templates"]
    )
    assert not net.training and vocab.size == net.cfg.vocab_size


def test_same_seed_same_weights_other_seed_differs(folder, ckpt_path, tmp_path):
    again = load_reasoner_checkpoint(train_tiny(folder, tmp_path / "a.pt"))[0]["state_dict"]
    first = load_reasoner_checkpoint(ckpt_path)[0]["state_dict"]
    assert all(torch.equal(first[k], again[k]) for k in first)
    other = load_reasoner_checkpoint(train_tiny(folder, tmp_path / "b.pt", seed=1, steps=2))[0][
        "state_dict"
    ]
    assert not all(torch.equal(first[k], other[k]) for k in first)


def test_the_ablation_trains_on_commands_alone(folder, tmp_path):
    ckpt = load_reasoner_checkpoint(
        train_tiny(folder, tmp_path / "n.pt", with_rationale=False, steps=2)
    )[0]
    assert ckpt["with_rationale"] is False and ckpt["train_config"]["with_rationale"] is False


def test_coordinate_targets_are_soft():
    V = 300
    targets = torch.tensor([[0, 2 + 100, 0]])  # <pad>, coordinate 100, <pad>
    logits = torch.full((1, 3, V), -20.0)
    near, far = logits.clone(), logits.clone()
    near[0, 0, 2 + 101] = far[0, 0, 2 + 140] = 20.0
    assert token_loss(near, targets, 3.0) < token_loss(far, targets, 3.0)
    assert token_loss(near, targets, 0.0) == pytest.approx(token_loss(far, targets, 0.0))


def test_checkpoint_errors_name_the_file(ckpt_path, tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_reasoner_checkpoint(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(ckpt_path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_reasoner_checkpoint(bad)
    ckpt = torch.load(ckpt_path, weights_only=True)
    for change, match in (
        ({"format_version": FORMAT_VERSION + 1}, "format_version"),
        ({"kind": "steerlab.policy"}, "not a steerlab reasoner"),
        ({"vocab": {"kind": "nope"}}, "bad config or vocabulary"),
    ):
        path = tmp_path / "changed.pt"
        torch.save({**ckpt, **change}, path)
        with pytest.raises(CheckpointError, match=match):
            load_reasoner_checkpoint(path)
    del ckpt["templates"]
    torch.save(ckpt, tmp_path / "partial.pt")
    with pytest.raises(CheckpointError, match="templates"):
        load_reasoner_checkpoint(tmp_path / "partial.pt")


def test_labels_without_rationales_are_refused(folder, tmp_path):
    import json
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(folder, copy)
    data = json.loads((copy / "labels.json").read_text())
    first = sorted(data["episodes"])[0]
    del data["episodes"][first][0]["rationale"]
    (copy / "labels.json").write_text(json.dumps(data))
    load_labels(copy)  # structurally fine for the policy ...
    with pytest.raises(LabelsError, match=f"{first}.*rationale"):  # ... but not for the reasoner
        train_tiny(copy, tmp_path / "x.pt", steps=1)


def test_command_line_flags():
    def config(*flags):
        args = build_parser().parse_args(["train-reasoner", "--data", "d", "--out", "o.pt", *flags])
        return config_from(ReasonerConfig, vars(args))

    cfg = config("--no-rationale", "--steps", "7")
    assert cfg.with_rationale is False and cfg.steps == 7
    assert config().with_rationale is True
    with pytest.raises(ValueError, match="steps"):  # the CLI refuses it sooner (positive_int)
        config_from(ReasonerConfig, {"data": "d", "out": "o.pt", "steps": 0})
