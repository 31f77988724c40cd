"""Checkpoints: round trip, and clear failures for missing, corrupt, other-version, misfit files."""

import numpy as np
import pytest
import torch

from steerlab.policy import (
    ActionTokenizer,
    CheckpointError,
    CommandTokenizer,
    ModelConfig,
    SteerablePolicyNet,
    load_checkpoint,
    load_policy,
    save_checkpoint,
)

IMAGE = np.random.default_rng(2).integers(0, 256, size=(32, 32, 3), dtype=np.uint8)


@pytest.fixture()
def ckpt(tmp_path):
    torch.manual_seed(0)
    tok = CommandTokenizer.from_texts(["move left", "reach the red block"])
    model = SteerablePolicyNet(
        ModelConfig(
            vocab_size=tok.vocab_size,
            max_len=tok.max_len,
            image_size=32,
            use_state=False,
            use_camera=False,
            use_grasp_axis=False,
        )
    )
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, size=(50, 7))
    path = save_checkpoint(
        tmp_path / "p.pt", model, tok, ActionTokenizer.fit(actions), {"steps": 1}, {"train": []}, {}
    )
    return path, model


def test_round_trip_gives_the_same_actions(ckpt):
    path, model = ckpt
    policy = load_policy(path, parse=lambda s: s)
    assert load_checkpoint(path)["train_config"] == {"steps": 1}
    for key, value in model.state_dict().items():
        assert torch.equal(policy.model.state_dict()[key], value)
    assert policy.act(IMAGE, "move left").shape == (7,)
    assert not list(path.parent.glob(".*.tmp"))  # the atomic write left no temp file


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_policy(tmp_path / "nope.pt")


def test_corrupt_file_names_the_path(ckpt):
    path, _ = ckpt
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(CheckpointError, match=r"p\.pt.*corrupt"):
        load_policy(path)


def _tamper(path, **changes):
    data = torch.load(path, weights_only=True)
    data.update(changes)
    torch.save(data, path)


def test_a_checkpoint_from_before_the_grasp_axis_loads_as_the_network_without_it(ckpt):
    path, model = ckpt
    data = torch.load(path, weights_only=True)
    del data["model_config"]["use_grasp_axis"]  # as written before the field existed
    _tamper(path, model_config=data["model_config"])
    policy = load_policy(path, parse=lambda s: s)
    assert policy.model.cfg.use_grasp_axis is False
    assert policy.model.state_dict().keys() == model.state_dict().keys()


def test_other_format_version_is_refused(ckpt):
    path, _ = ckpt
    _tamper(path, format_version=99)
    with pytest.raises(CheckpointError, match="format_version 99"):
        load_policy(path)


def test_not_a_policy_checkpoint(ckpt):
    path, _ = ckpt
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(CheckpointError, match="not a steerlab policy checkpoint"):
        load_policy(path)


def test_shape_mismatch_is_reported(ckpt):
    path, model = ckpt
    state = {k: v.clone() for k, v in model.state_dict().items()}
    state["head.0.weight"] = torch.zeros(3, 3)
    _tamper(path, state_dict=state)
    with pytest.raises(
        CheckpointError, match=r"(?s)does not fit its model config.*head\.0\.weight"
    ):
        load_policy(path)


def test_config_and_tokenizer_must_agree(ckpt):
    path, model = ckpt
    cfg = model.cfg.to_dict()
    cfg["max_len"] += 1
    _tamper(path, model_config=cfg)
    with pytest.raises(CheckpointError, match="disagree"):
        load_policy(path)
    del cfg["max_len"]
    _tamper(path, model_config=cfg)
    with pytest.raises(CheckpointError, match="bad config"):
        load_policy(path)
