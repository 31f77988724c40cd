"""Reasoner text: the RATIONALE/COMMAND format, detokenisation and the target layout."""

import pytest

from steerlab.commands import parse
from steerlab.policy import split_command
from steerlab.reasoner import (
    ReasonerOutputError,
    ReasonerVocab,
    detokenize,
    format_output,
    split_output,
)

COMMANDS = [
    "move along [117, 50], [187, 58], [214, 88] to the green block",
    "pick up the green block located at [208, 127] and close the gripper",
    "shift right and down",
    "put the carrot on the plate",
]


def test_format_and_split_round_trip():
    text = format_output("reach for the carrot", "The carrot is ahead.")
    assert text == "RATIONALE: The carrot is ahead.\nCOMMAND: reach for the carrot"
    assert split_output(text) == ("The carrot is ahead.", "reach for the carrot")
    assert split_output(format_output("close the gripper")) == (None, "close the gripper")


def test_split_takes_the_last_command_line_in_any_case():
    assert split_output("rationale: a\ncommand: move left\nCOMMAND: move right")[1] == "move right"


@pytest.mark.parametrize(
    "text", ["RATIONALE: just thinking", "", "COMMAND:   ", "the carrot: [1, 2]", 7]
)
def test_text_without_a_command_line_is_refused(text):
    with pytest.raises(ReasonerOutputError, match="COMMAND|str"):
        split_output(text)


@pytest.mark.parametrize("command", COMMANDS)
def test_detokenize_inverts_the_word_pieces(command):
    assert detokenize(split_command(command)) == command
    parse(detokenize(split_command(command)))


def test_vocab_encodes_targets_with_markers_and_decodes_them():
    vocab = ReasonerVocab.from_texts(COMMANDS, ["The block lies ahead; go there."])
    ids = vocab.encode_target(COMMANDS[0], "The block lies ahead; go there.")
    seq = [i for i in ids.tolist() if i]
    assert seq[0] == vocab.bos and seq[1] == vocab.rationale and seq[-1] == vocab.eos
    marker = seq.index(vocab.command)
    assert (
        vocab.text(seq[2:marker]) == "the block lies ahead; go there"
    )  # normalised: lowercase, no final period
    assert vocab.text(seq[marker + 1 :]) == COMMANDS[0]
    bare = [i for i in vocab.encode_target(COMMANDS[2], None).tolist() if i]
    assert bare[:2] == [vocab.bos, vocab.command] and vocab.rationale not in bare
    again = ReasonerVocab.from_state(vocab.state_dict())
    assert (
        again.size == vocab.size
        and (again.encode_target(COMMANDS[1], None) == vocab.encode_target(COMMANDS[1], None)).all()
    )


def test_unknown_words_are_unk_and_overlong_targets_raise():
    vocab = ReasonerVocab.from_texts(COMMANDS[2:], [], margin=0)
    assert vocab.ids("put the watermelon on the plate")[2] == 1
    with pytest.raises(ValueError, match="max_len"):
        vocab.encode_target(COMMANDS[0], "a long rationale " * 5)
    with pytest.raises(ValueError, match="ReasonerVocab"):
        ReasonerVocab.from_state({"kind": "CommandTokenizer"})
