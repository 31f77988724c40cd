"""The tiny VLM: it overfits a few corpus questions, pretraining writes a checkpoint the reasoner
starts from, and bad input (a wrong checkpoint as --init, a wrong image size, a long question)
is a clear error."""

import json
import re

import numpy as np
import pytest
import torch
from reasoner_tiny import TINY_NET, make_folder, train_tiny

from steerlab.cli import main
from steerlab.policy import CheckpointError, trainer
from steerlab.reasoner import (
    Reasoner,
    ReasonerNet,
    ReasonerNetConfig,
    load_reasoner_checkpoint,
)
from steerlab.report import render_results
from steerlab.vlm import (
    PretrainedVLM,
    TinyVLM,
    TinyVLMConfig,
    VLMConfig,
    VLMVocab,
    build_corpus,
    greedy,
    load_vlm_checkpoint,
    pretrain_vlm,
    token_loss,
)
from steerlab.vlm.training import QuestionDataset, point_errors


@pytest.fixture(scope="module")
def vlm_path(tmp_path_factory):
    folder = tmp_path_factory.mktemp("vlm")
    config = VLMConfig(
        data=str(folder / "corpus"),
        out=str(folder / "vlm.pt"),
        scenes=3,
        steps=4,
        batch_size=8,
        warmup_steps=2,
        val_every=2,
        image_size=32,
        net=TINY_NET,
        progress=False,
        num_threads=1,
    )
    return pretrain_vlm(config)


@pytest.fixture
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_a_tiny_vlm_overfits_a_few_corpus_questions(one_thread):
    corpus = build_corpus([5], image_size=32)
    vocab = VLMVocab.from_texts(corpus.texts())
    rows = [int(i) for i in np.flatnonzero(np.array(corpus.kinds) != "list")[:6]]
    torch.manual_seed(0)
    net = TinyVLM(TinyVLMConfig(vocab.size, vocab.max_len, 20, 32, **{**TINY_NET, "dropout": 0.0}))
    data = QuestionDataset(corpus, vocab, 20, seed=0)
    batch = data.batch(rows)
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3)
    for _ in range(200):
        loss = token_loss(
            net(batch["images"], batch["tasks"], batch["targets"]), batch["targets"], 1.0
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    said = [vocab.text(r) for r in greedy(net, vocab, batch["images"], batch["tasks"])]
    assert said == [corpus.answers[r] for r in rows]


def test_point_errors_read_the_teacher_forced_coordinates():
    targets = torch.tensor([[299, 300, 10, 301, 30, 302], [299, 400, 303, 0, 0, 0]])
    logits = torch.zeros(2, 6, 600)
    logits[0, 1, 2 + 11], logits[0, 3, 2 + 24] = 5.0, 5.0  # [8, 28] read as [11, 24]
    assert point_errors(logits, targets).tolist() == [5.0]


def test_pretraining_writes_a_checkpoint_that_answers(vlm_path):
    ckpt, net, vocab = load_vlm_checkpoint(vlm_path)
    assert ckpt["kind"] == "steerlab.vlm" and [s for s, _ in ckpt["history"]["val"]] == [2, 4]
    assert [s for s, _ in ckpt["history"]["val_point_px"]] == [2, 4]
    assert ckpt["corpus"]["scenes"] == 3 and ckpt["corpus"]["render_size"] == 128
    assert {"hammer", "watermelon", "toothbrush", "screw", "<command>"} <= set(vocab.words)
    vlm = PretrainedVLM.load(vlm_path)
    image = np.zeros((128, 128, 3), np.uint8)
    x, y = vlm.point(image, "hammer")
    assert 0 <= x <= 255 and 0 <= y <= 255
    assert isinstance(vlm.ask(np.zeros((32, 32, 3), np.uint8), "how many apples are there?"), str)


def test_an_image_of_the_wrong_size_is_refused(vlm_path):
    vlm = PretrainedVLM.load(vlm_path)
    with pytest.raises(ValueError, match=r"\(128, 128, 3\) uint8 .* or \(32, 32, 3\)"):
        vlm.ask(np.zeros((100, 100, 3), np.uint8), "how many apples are there?")
    with pytest.raises(ValueError, match="uint8"):
        vlm.ask(np.zeros((128, 128, 3), np.float32), "how many apples are there?")


def test_a_question_longer_than_the_context_is_refused(vlm_path):
    vlm = PretrainedVLM.load(vlm_path)
    limit = vlm.net.cfg.task_len
    with pytest.raises(ValueError, match=f"reads at most {limit}"):
        vlm.ask(np.zeros((128, 128, 3), np.uint8), "is the apple " + "very " * limit + "red?")


def test_the_reasoner_starts_as_the_vlm():
    vlm = TinyVLM(TinyVLMConfig(300, 12, 10, 32, **TINY_NET)).eval()
    cfg = ReasonerNetConfig(305, 20, 10, 32, **TINY_NET, ground=True)  # 5 more words, longer
    net = ReasonerNet(cfg).eval()
    partial = net.load_pretrained(vlm.state_dict(), vlm.cfg)
    assert {"embed.weight", "head.weight", "pos", "cond.0.weight"} <= set(partial)
    images, tasks = torch.rand(2, 3, 32, 32), torch.randint(258, 300, (2, 10))
    tokens, states = torch.randint(2, 300, (2, 12)), torch.randn(2, 7)
    same = net(images, tasks, tokens, states)[..., :300] - vlm(images, tasks, tokens)
    assert same.abs().max() < 1e-5
    with pytest.raises(ValueError, match=r"dim 32 \(expected 64\)"):
        ReasonerNet(ReasonerNetConfig(305, 20, 10, 32, **{**TINY_NET, "dim": 64})).load_pretrained(
            vlm.state_dict(), vlm.cfg
        )


def test_the_reasoner_fine_tunes_from_the_vlm(vlm_path, tmp_path_factory):
    folder = make_folder(tmp_path_factory)
    out = train_tiny(folder, tmp_path_factory.mktemp("ft") / "r.pt", init=str(vlm_path), steps=4)
    ckpt, _, vocab = load_reasoner_checkpoint(out)
    base = load_vlm_checkpoint(vlm_path)[2]
    assert vocab.tokenizer.words[: len(base.words)] == base.words
    assert all(vocab.tokenizer.token_id(w) == base.tokenizer.token_id(w) for w in base.words)
    assert ckpt["info"]["init"]["path"] == str(vlm_path) and ckpt["train_config"]["init"]
    assert vocab.ids("reach for the hammer")[-1] == base.tokenizer.token_id("hammer")  # known now
    answer = Reasoner.load(out).answer(
        np.zeros((32, 32, 3), np.uint8), "reach for the hammer", np.zeros(7, np.float32)
    )
    assert answer.command
    with pytest.raises(ValueError, match="dim must be 32, got 64"):
        train_tiny(
            folder,
            tmp_path_factory.mktemp("x") / "r.pt",
            init=str(vlm_path),
            net={**TINY_NET, "dim": 64},
        )


@pytest.mark.parametrize(
    "kind, version, message",
    [
        (
            "steerlab.reasoner",
            1,
            "holds a steerlab reasoner checkpoint.*expected kind 'steerlab.vlm'",
        ),
        ("steerlab.vlm", 99, "has format_version 99; this steerlab reads 1"),
    ],
)
def test_init_with_a_wrong_checkpoint_is_a_clear_error(tmp_path, capsys, kind, version, message):
    bad = trainer.write_checkpoint(tmp_path / "bad.pt", kind, version, {"state_dict": {}})
    out = tmp_path / "r.pt"
    argv = ["train-reasoner", "--data", str(tmp_path), "--out", str(out), "--init", str(bad)]
    assert main(argv) == 2 and not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("steerlab train-reasoner: error:") and re.search(message, err)
    with pytest.raises(CheckpointError, match=message):
        load_vlm_checkpoint(bad)


def test_eval_vlm_writes_its_results(vlm_path, tmp_path, capsys):
    out = tmp_path / "vlm.json"
    argv = ["eval-vlm", "--vlm", str(vlm_path), "--scenes", "2", "--corpus", str(tmp_path)]
    assert main([*argv, "--out", str(out), "--json"]) == 0
    result = json.loads(out.read_text())
    assert set(result["pointing"]["by_name"]) == {"train", "held_out", "web"}
    assert result["seeds"] == [50_000, 50_001] and result["checkpoints"]["vlm"]["digest"]
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["results"] == str(out)
    page = render_results(tmp_path)  # the results page's section
    assert "## The tiny VLM" in page and "| held-out kinds | " in page
    assert f"- checkpoints: vlm `{vlm_path}`" in page
