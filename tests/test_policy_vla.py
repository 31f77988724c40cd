"""The VLA recipe: a task-only policy whose image trunk and text encoder start from the tiny VLM
(``steerlab train --init``): the weights really are the VLM's, the checkpoint records the VLM,
and a wrong --init is one clear error with nothing written."""

import json
import re

import pytest
import torch
from reasoner_tiny import TINY_NET

from steerlab.cli import main
from steerlab.policy import (
    CheckpointError,
    CommandTokenizer,
    ModelConfig,
    SteerablePolicyNet,
    load_checkpoint,
    synthetic_dataset,
    trainer,
)
from steerlab.vlm import TinyVLM, TinyVLMConfig, VLMVocab, save_vlm
from steerlab.vlm.vla import VLAStart


@pytest.fixture(scope="module")
def vlm_path(tmp_path_factory):
    """A tiny untrained VLM (random weights are as good as any for copying) on 32 px images."""
    vocab = VLMVocab.from_texts(["point at the red block", "is the carrot on the plate"])
    torch.manual_seed(3)
    net = TinyVLM(TinyVLMConfig(vocab.size, vocab.max_len, 6, 32, **TINY_NET))
    path = tmp_path_factory.mktemp("vlm") / "vlm.pt"
    return save_vlm(path, net, vocab, {}, {}, {}, {})


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("d"), num_episodes=6, steps=6, image_size=32)


def test_the_copy_puts_the_vlm_trunk_and_text_encoder_into_the_policy(vlm_path):
    start = VLAStart(vlm_path)
    words = CommandTokenizer(["the", "block", "red", "stack"], 12)
    torch.manual_seed(0)
    net = SteerablePolicyNet(ModelConfig(words.vocab_size, 12, 32, hidden=64, **start.model_fields))
    info = start(net, words)
    mine, theirs = net.state_dict(), start.vlm.state_dict()
    for name in ("stem.conv.weight", "blocks.0.film.weight", "blocks.0.conv.weight"):
        assert torch.equal(mine[name], theirs[name])
    assert torch.equal(
        mine["text.encoder.layers.0.linear1.weight"], theirs["task.encoder.layers.0.linear1.weight"]
    )
    embed, source = mine["text.embed.weight"], theirs["task.embed.weight"]
    assert torch.equal(embed[: 2 + 256], source[: 2 + 256])  # padding, <unk>, coordinates
    vocab = start.vocab.tokenizer
    assert torch.equal(embed[words.token_id("red")], source[vocab.token_id("red")])
    assert words.token_id("red") != vocab.token_id("red")  # copied by word, not by id
    assert torch.equal(mine["text.pos"][:6], theirs["task.pos"]) and info["position_rows"] == 6
    assert info["fresh_words"] == ["stack"] and info["kind"] == "steerlab.vlm"
    assert info["digest"] == start.digest and info["path"] == str(vlm_path)
    bare = SteerablePolicyNet(ModelConfig(words.vocab_size, 12, 32, hidden=64))
    with pytest.raises(ValueError, match="build the policy with vla_model_fields"):
        start(bare, words)


def test_steerlab_train_init_records_the_vlm(vlm_path, folder, tmp_path, capsys):
    out = tmp_path / "b.pt"
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"model": {"hidden": 64}, "warmup_steps": 1, "val_every": 2}))
    argv = ["train", "--data", str(folder), "--out", str(out), "--baseline", "--steps", "2"]
    argv += ["--batch-size", "8", "--image-size", "32", "--config", str(config), "--threads", "1"]
    assert main([*argv, "--init", str(vlm_path), "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    ckpt = load_checkpoint(out)
    assert summary["init"] == str(vlm_path) == ckpt["train_config"]["init"]
    assert ckpt["info"]["init"]["digest"] == VLAStart(vlm_path).digest
    assert ckpt["model_config"]["channels"] == [8, 16, 128, 128]
    assert ckpt["model_config"]["text_dim"] == 32 and ckpt["model_config"]["hidden"] == 64
    words = ckpt["command_tokenizer"]["words"]
    assert "carrot" in words and "<bos>" not in words  # the VLM's words, its markers not


def test_a_wrong_init_is_one_clear_error_and_nothing_written(vlm_path, folder, tmp_path, capsys):
    out = tmp_path / "b.pt"
    argv = ["train", "--data", str(folder), "--out", str(out), "--baseline", "--image-size", "32"]
    cases = [
        (
            trainer.write_checkpoint(tmp_path / "p.pt", "steerlab.policy", 3, {"state_dict": {}}),
            "holds a steerlab policy checkpoint.*expected kind 'steerlab.vlm'",
        ),
        (
            trainer.write_checkpoint(tmp_path / "v.pt", "steerlab.vlm", 99, {"state_dict": {}}),
            "has format_version 99; this steerlab reads 1",
        ),
        (vlm_path, "the VLM fixes image_size to 32 \\(got 64\\)"),
    ]
    for i, (bad, message) in enumerate(cases):
        given = argv[:-2] if i == 2 else argv  # the last: the VLM's 32 px against 64
        assert main([*given, "--init", str(bad)]) == 2 and not out.exists()
        err = capsys.readouterr().err
        assert err.startswith("steerlab train: error:") and re.search(message, err)
        assert len(err.strip().splitlines()) == 1
    with pytest.raises(CheckpointError, match="expected kind 'steerlab.vlm'"):
        VLAStart(cases[0][0])
