"""A notebook knob out of range stops the Configuration cell with the valid range named."""

import pytest

from steerlab import knobs


def test_values_in_range_pass():
    knobs.check(
        N=(3, 1, 10),
        RATE=(0.5, 0.0, 1.0),
        SEED=(7, 0, None),
        FAMILY=("put", ("put", "stack")),
        SEEDS=(range(2, 4), range(0, 10)),
        FLAG=(True, (True, False)),
        QUERIES=(None, [None, *range(1, 51)]),
    )


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"N_EPISODES": (0, 1, 1000)}, "N_EPISODES = 0 is out of range: valid 1..1000"),
        ({"N_EPISODES": (2.5, 1, 1000)}, "N_EPISODES = 2.5 must be an integer in 1..1000"),
        ({"SEED": (-1, 0, None)}, "SEED = -1 is out of range: valid >= 0"),
        ({"RATE": ("high", 0.0, 1.0)}, "RATE = 'high' must be a number in 0.0..1.0"),
        ({"FLAG": (True, 0, 1)}, "FLAG = True must be an integer in 0..1"),
        ({"FAMILY": ("juggle", ("put", "stack"))}, "FAMILY = 'juggle' not allowed"),
        ({"TASKS": (("put", "moon"), ("put", "stack"))}, "TASKS items 'moon' not allowed"),
        ({"TASKS": ((), ("put",))}, "TASKS is empty"),
        ({"QUERIES": (0, [None, *range(1, 51)])}, "QUERIES = 0 not allowed: valid None or 1..50"),
        ({"SEEDS": (range(5, 12), range(10))}, "SEEDS items 10, 11 not allowed: valid 0..9"),
    ],
)
def test_a_knob_out_of_range_names_its_range(spec, message):
    with pytest.raises(ValueError, match="Configuration cell") as err:
        knobs.check(**spec)
    assert message in str(err.value)


def test_every_bad_knob_is_named_at_once():
    with pytest.raises(ValueError) as err:
        knobs.check(A=(0, 1, 2), B=(9, 1, 2), C=(1, 1, 2))
    assert "A = 0" in str(err.value) and "B = 9" in str(err.value) and "C =" not in str(err.value)


def test_a_malformed_spec_is_a_type_error():
    with pytest.raises(TypeError, match="wants"):
        knobs.check(N=3)
    with pytest.raises(TypeError, match="wants"):
        knobs.check(N=(3, 1))
