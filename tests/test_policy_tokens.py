"""Command and action tokenizers: coordinates, unknown words, lengths, bins, round trips."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from steerlab.policy import ActionTokenizer, CommandTokenizer, normalize_command, split_command
from steerlab.policy.tokens import COORD_OFFSET, NUM_BINS

POOL = [
    "put the carrot in the pot",
    "grasp the object at [144, 123]",
    "move left and close the gripper",
]


def test_split_and_normalize():
    assert normalize_command("  Move LEFT.  ") == "move left"
    assert split_command("move along [82, 78], [97, 97] toward the drawer's handle") == [
        "move",
        "along",
        "[",
        "82",
        ",",
        "78",
        "]",
        ",",
        "[",
        "97",
        ",",
        "97",
        "]",
        "toward",
        "the",
        "drawer's",
        "handle",
    ]
    with pytest.raises(ValueError, match="must be a str"):
        normalize_command(None)


def test_coordinates_get_one_token_per_value():
    tok = CommandTokenizer.from_texts(POOL)
    ids = tok.encode("grasp the object at [144, 123]")
    pieces = split_command("grasp the object at [144, 123]")
    assert ids[pieces.index("144")] == COORD_OFFSET + 144
    assert ids[pieces.index("123")] == COORD_OFFSET + 123
    assert (
        tok.encode("[0, 255]")[1] == COORD_OFFSET
        and tok.encode("[0, 255]")[3] == COORD_OFFSET + 255
    )
    assert tok.encode("[300, 1]")[1] == 1  # out of range -> <unk>
    assert ids[len(pieces) :].tolist() == [0] * (tok.max_len - len(pieces))
    assert ids.dtype == np.int64 and ids.shape == (tok.max_len,)


def test_unknown_words_map_to_unk_not_a_crash():
    tok = CommandTokenizer.from_texts(POOL)
    ids = tok.encode("put the eggplant in the pot")
    assert ids[2] == 1
    assert ids[0] == tok.token_id("put") and ids[0] > COORD_OFFSET + 255
    assert "<unk>" in tok.decode(ids)


def test_length_limits_and_empty():
    tok = CommandTokenizer.from_texts(POOL, max_len=12)
    with pytest.raises(ValueError, match="max_len 12"):
        tok.encode("move " * 13)
    with pytest.raises(ValueError, match="empty"):
        tok.encode("   ")
    with pytest.raises(ValueError, match="max_len 2"):
        CommandTokenizer.from_texts(POOL, max_len=2)


def test_state_is_json_and_round_trips():
    tok = CommandTokenizer.from_texts(POOL)
    state = json.loads(json.dumps(tok.state_dict()))
    again = CommandTokenizer.from_state(state)
    assert again.vocab_size == tok.vocab_size
    for text in POOL + ["stack the zucchini on [3, 4]"]:
        np.testing.assert_array_equal(again.encode(text), tok.encode(text))
    with pytest.raises(ValueError, match="not a CommandTokenizer"):
        CommandTokenizer.from_state({"kind": "ActionTokenizer"})


def _actions(n=500, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(0, 0.02, size=(n, 7))
    a[:, 6] = rng.integers(0, 2, n)
    a[:, 5] = 0.0  # a constant dimension
    return a


def test_action_tokenizer_fits_q01_q99():
    a = _actions()
    tok = ActionTokenizer.fit(a)
    np.testing.assert_allclose(tok.q01, np.quantile(a[:, :6], 0.01, axis=0))
    np.testing.assert_allclose(tok.q99, np.quantile(a[:, :6], 0.99, axis=0))
    bins = tok.encode(a)
    assert bins.dtype == np.int64 and bins.min() >= 0 and bins.max() < NUM_BINS
    assert set(np.unique(bins[:, 6])) <= {0, 255}
    np.testing.assert_array_equal(tok.decode(bins)[:, 6], a[:, 6])
    np.testing.assert_allclose(tok.decode(bins)[:, 5], 0.0)  # constant dim decodes to itself


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6))
def test_action_round_trip_within_half_a_bin(values):
    tok = ActionTokenizer(q01=[-0.05] * 6, q99=[0.05] * 6)
    action = np.array(values + [1.0])
    back = tok.decode(tok.encode(action))
    assert np.all(np.abs(back[:6] - action[:6]) <= 0.1 / NUM_BINS / 2 + 1e-7)
    assert back[6] == 1.0


def test_actions_outside_the_quantiles_clip_to_the_end_bins():
    tok = ActionTokenizer(q01=[-0.05] * 6, q99=[0.05] * 6)
    bins = tok.encode(np.array([[1.0, -1.0, 0.05, -0.05, 0.0, 0.0, 0.0]]))
    assert bins[0, :4].tolist() == [255, 0, 255, 0]


def test_action_tokenizer_bad_input():
    tok = ActionTokenizer.fit(_actions())
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 7\)"):
        tok.encode(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="NaN"):
        tok.encode(np.full((1, 7), np.nan))
    with pytest.raises(ValueError, match="0..255"):
        tok.decode(np.full((1, 7), 256))
    with pytest.raises(ValueError, match="integer bins"):
        tok.decode(np.zeros((1, 7)))
    with pytest.raises(ValueError, match="q99 >= q01"):
        ActionTokenizer(q01=[1.0] * 6, q99=[0.0] * 6)
    assert (
        ActionTokenizer.from_state(json.loads(json.dumps(tok.state_dict()))).q99.tolist()
        == tok.q99.tolist()
    )
