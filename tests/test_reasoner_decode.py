"""Constrained decoding: every command follows a training template and parses; sampling is
seeded."""

import numpy as np
import pytest
import torch
from reasoner_tiny import make_folder, train_tiny

from steerlab.commands import parse
from steerlab.policy import synthetic_episode
from steerlab.reasoner import CommandTrie, Reasoner, ReasonerVocab, command_templates, split_output
from steerlab.reasoner.decode import WILDCARD


@pytest.fixture(scope="module")
def reasoners(tmp_path_factory):
    folder = make_folder(tmp_path_factory)
    out = tmp_path_factory.mktemp("ckpt")
    return Reasoner.load(train_tiny(folder, out / "r.pt")), Reasoner.load(
        train_tiny(folder, out / "n.pt", with_rationale=False)
    )


@pytest.fixture(scope="module")
def frame():
    episode, _ = synthetic_episode(seed=12345, steps=8, image_size=32)
    return episode["images"][0], episode.instruction, episode["states"][0]


def test_templates_make_coordinates_wildcards():
    vocab = ReasonerVocab.from_texts(
        ["move to the red block at [3, 4]", "move to the red block at [9, 250]", "move left"], []
    )
    templates = command_templates(
        ["move to the red block at [3, 4]", "move to the red block at [9, 250]", "move left"], vocab
    )
    assert len(templates) == 2 and (templates == WILDCARD).sum() == 2
    trie = CommandTrie(templates, vocab.eos)
    node = trie.root
    for piece in "move to the red block at [".split():
        node = trie.step(node, vocab.tokenizer.token_id(piece))
    assert len(trie.allowed(node)) == 256  # any coordinate value
    node = trie.step(node, vocab.tokenizer.token_id("77"))
    assert trie.allowed(node) == [vocab.tokenizer.token_id(",")]
    with pytest.raises(ValueError, match="not allowed"):
        trie.step(node, vocab.tokenizer.token_id("left"))
    with pytest.raises(ValueError, match="eos"):
        CommandTrie(templates[:, :3], vocab.eos)


def test_constrained_answers_always_parse(reasoners, frame):
    image, task, state = frame
    for reasoner in reasoners:
        generator = torch.Generator().manual_seed(0)
        for k in range(12):
            answer = reasoner.answer(
                image, task, state, None if k == 0 else generator, temperature=2.0
            )
            rationale, command = split_output(answer.text)
            assert command == answer.command
            parse(command)
            assert (rationale is None) == (not reasoner.with_rationale)


def test_greedy_is_deterministic_and_sampling_is_seeded(reasoners, frame):
    image, task, state = frame
    reasoner = reasoners[0]
    assert reasoner.answer(image, task, state).text == reasoner.answer(image, task, state).text
    draw = lambda seed: [
        reasoner.answer(image, task, state, g, 2.0).text
        for g in [torch.Generator().manual_seed(seed)]
        for _ in range(4)
    ]  # noqa: E731
    assert draw(3) == draw(3)


def test_free_decoding_is_not_guaranteed_to_parse(reasoners, frame):
    """Without the constraint a hot sample soon writes text the grammar (or the format) refuses."""
    image, task, state = frame
    generator = torch.Generator().manual_seed(0)
    bad = 0
    for _ in range(10):
        answer = reasoners[0].answer(
            image, task, state, generator, temperature=5.0, constrained=False
        )
        try:
            parse(split_output(answer.text)[1])
        except ValueError:
            bad += 1
    assert bad > 0


def test_bad_inputs_raise(reasoners, frame):
    image, task, state = frame
    with pytest.raises(ValueError, match="image"):
        reasoners[0].answer(image[0], task, state)
    with pytest.raises(ValueError, match="temperature"):
        reasoners[0].answer(image, task, state, torch.Generator(), temperature=0.0)
    with pytest.raises(ValueError, match="uint8"):
        reasoners[0].answer(image.astype(np.float32), task, state)
    assert reasoners[0].uses_state
    with pytest.raises(ValueError, match="7-D state"):
        reasoners[0].answer(image, task)


def test_an_answer_decodes_on_one_thread_and_leaves_the_count_as_it_was(
    reasoners, frame, monkeypatch
):
    seen = []
    real = torch.set_num_threads
    monkeypatch.setattr(torch, "set_num_threads", lambda n: (seen.append(n), real(n))[1])
    before = torch.get_num_threads()
    try:
        real(2)
        one = reasoners[0].answer(*frame).tokens
        assert torch.get_num_threads() == 2 and seen == [1, 2]
        real(1)
        assert reasoners[0].answer(*frame).tokens == one
    finally:
        real(before)
