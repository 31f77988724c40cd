"""The point conventions of real VLMs: anchors from each convention's definition, exact round
trips on the whole 0..255 grid, and refusals of out-of-range and malformed points."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from steerlab.incontext.points import (
    POINT_CONVENTIONS,
    PointError,
    point_convention,
    qwen25_size,
)

SIZES = [(1, 1), (64, 48), (128, 128), (256, 256), (640, 480), (1999, 37)]
pixel = st.integers(0, 255)
size = st.integers(1, 4000)


def conventions(width=128, height=128):
    return [point_convention(name, width, height) for name in POINT_CONVENTIONS]


# -- what each convention means: fixed points, worked out by hand ---------------------------


@pytest.mark.parametrize(
    "name, size, answer, ours",
    [
        ("steerlab", None, "[128, 64]", (128, 64)),
        ("molmoact", None, "[255, 0]", (255, 0)),
        ("pixels", (640, 480), "[320, 120]", (128, 64)),
        ("pixels", (640, 480), "[640, 480]", (255, 255)),  # the far edge is the last pixel
        ("qwen25", (128, 128), "[70, 35]", (128, 64)),  # Qwen2.5-VL sees 128 px as 140
        ("qwen3", None, "[500, 250]", (128, 64)),
        ("glm", None, "[1000, 0]", (255, 0)),
        ("gemini", None, "[250, 500]", (128, 64)),  # y first
        ("moondream", None, "[0.5, 0.25]", (128, 64)),
        ("molmo", None, "[50, 25]", (128, 64)),
        ("molmo", None, '<point x="50.0" y="25.0" alt="carrot">carrot</point>', (128, 64)),
        ("paligemma", None, "<loc0256><loc0512>", (128, 64)),  # y first, 1024 bins
        ("paligemma", None, "<loc1023><loc0000>", (0, 255)),
    ],
)
def test_each_convention_reads_its_own_points(name, size, answer, ours):
    points = point_convention(name, *(size or ()))
    assert points.parse(answer) == ours
    assert points.parse(f"Sure. The carrot is at {answer}.") == ours


def test_json_points_name_their_axes_in_every_convention():
    assert point_convention("gemini").parse('{"x": 500, "y": 250}') == (128, 64)
    assert point_convention("pixels", 64, 48).parse('```json\n{"x": 32, "y": 24}\n```') == (
        128,
        128,
    )


def test_qwen25_size_is_qwen_smart_resize():
    assert qwen25_size(128, 128) == (140, 140)
    assert qwen25_size(640, 480) == (644, 476)  # each side rounded to a multiple of 28
    assert qwen25_size(20, 20) == (56, 56)  # scaled up to the 56 x 56 minimum
    w, h = qwen25_size(8000, 6000)  # scaled down under 16384 x 28 x 28 pixels
    assert w * h <= 16384 * 28 * 28 and w % 28 == h % 28 == 0 and abs(w / h - 4 / 3) < 0.01


def test_describe_states_form_values_and_corners():
    assert point_convention("steerlab").describe() == (
        "points are written [x, y] with two integers from 0 to 255, whatever the real image "
        "size: x is the column counted from the left edge, y is the row counted from the top "
        "edge, so [0, 0] is the top-left corner and [255, 255] the bottom-right corner."
    )
    gemini = point_convention("gemini").describe()
    assert "written [y, x]" in gemini and "[1000, 1000] the bottom-right" in gemini
    assert "y is the row counted from the top edge, x is the column" in gemini
    assert "<loc1023><loc1023> the bottom-right" in point_convention("paligemma").describe()
    assert "of the 140 x 140 image" in point_convention("qwen25", 128, 128).describe()


def test_unknown_conventions_and_missing_sizes_are_clear_errors():
    with pytest.raises(ValueError, match="unknown point convention 'qwen9'; the conventions are "):
        point_convention("qwen9")
    with pytest.raises(ValueError) as caught:
        point_convention("Gemini")
    assert all(name in str(caught.value) for name in POINT_CONVENTIONS)
    with pytest.raises(ValueError, match="'pixels' needs the image's width"):
        point_convention("pixels")
    with pytest.raises(ValueError, match="needs the image's height"):
        point_convention("qwen25", 128, 0)


# -- round trips: ours -> the model's -> ours, exactly -----------------------------------


@pytest.mark.parametrize("width, height", SIZES)
def test_every_convention_round_trips_the_whole_grid(width, height):
    for points in conventions(width, height):
        for i in range(256):
            p = (i, 255 - i)
            assert points.parse(points.format(p)) == p, (points.name, p, points.format(p))


@given(x=pixel, y=pixel, width=size, height=size, name=st.sampled_from(POINT_CONVENTIONS))
def test_commands_round_trip_through_any_convention(x, y, width, height, name):
    points = point_convention(name, width, height)
    ours = f"move along [{x}, {y}], [{y}, {x}] to the plate at [{x}, {x}]"
    theirs = points.from_steerlab(ours)
    assert points.to_steerlab(theirs) == ours
    assert points.parse(points.format((x, y))) == (x, y)


@given(x=pixel, y=pixel)
def test_ours_is_the_identity(x, y):
    for name in ("steerlab", "molmoact"):
        assert point_convention(name).format((x, y)) == f"[{x}, {y}]"


# -- refusals ----------------------------------------------------------------------------


@given(
    name=st.sampled_from([n for n in POINT_CONVENTIONS if n != "paligemma"]),
    over=st.one_of(st.integers(1, 10**6), st.floats(0.01, 1e6)),
    negative=st.booleans(),
    axis=st.integers(0, 1),
)
def test_out_of_range_answers_are_refused(name, over, negative, axis):
    points = point_convention(name, 128, 96)
    top = points.scale[axis] - 1 if points.grid else points.scale[axis]
    bad = -over if negative else top + over
    text = f"{bad:.2f}" if isinstance(bad, float) else str(bad)
    values = ["1", "1"]
    values[axis] = text
    answer = f"[{values[0]}, {values[1]}]"
    with pytest.raises(PointError, match="is outside 0.."):
        points.parse(answer)
    with pytest.raises(PointError, match="is outside 0.."):
        points.to_steerlab(f"grasp the carrot at {answer}")


@given(over=st.integers(1024, 9999), axis=st.integers(0, 1))
def test_paligemma_bins_past_1023_are_refused(over, axis):
    tokens = ["<loc0010>", "<loc0010>"]
    tokens[axis] = f"<loc{over:04d}>"
    with pytest.raises(PointError, match=r"is outside 0..1023"):
        point_convention("paligemma").parse("".join(tokens))


@given(
    name=st.sampled_from(["steerlab", "molmoact"]),
    whole=st.integers(0, 254),
    frac=st.integers(1, 99),
)
def test_grid_conventions_refuse_fractions(name, whole, frac):
    with pytest.raises(PointError, match="is not an integer"):
        point_convention(name).parse(f"[{whole}.{frac:02d}, 3]")


@pytest.mark.parametrize(
    "name, command, match",
    [
        ("qwen3", "grasp the carrot at [500, ]", "malformed point"),
        ("qwen3", "grasp the carrot at [five, 3]", "malformed point"),
        ("gemini", "move along [1, 2, 3]", "malformed point"),
        ("steerlab", "grasp it at [12.5.1, 3]", "malformed point"),
        ("paligemma", "grasp it at [120, 85]", "paligemma points are written <locYYYY><locXXXX>"),
        ("paligemma", "grasp it at <loc0120>", "two four-digit tokens"),
        ("paligemma", "grasp it at <loc0120><loc12>", "two four-digit tokens"),
        ("paligemma", "move along <loc0001><loc0002><loc0003>", "two four-digit tokens"),
    ],
)
def test_malformed_points_in_commands_are_refused(name, command, match):
    with pytest.raises(PointError, match=match):
        point_convention(name).to_steerlab(command)


@pytest.mark.parametrize(
    "name, answer, match",
    [
        ("steerlab", "it is on the left", r"no point written \[x, y\]"),
        ("gemini", "the carrot", r"no point written \[y, x\]"),
        ("qwen3", '{"x": 10}', "no point"),
        ("qwen3", '{"x": "ten", "y": 3}', "x = '\"ten\"' is not a number"),
        ("qwen3", '{"x": true, "y": 3}', "x = 'true' is not a number"),
        ("qwen3", '{"x": NaN, "y": 3}', "not a number"),
        ("molmo", '<point x="" y="20">', "x = '' is not a number"),
        ("paligemma", "<loc0001> and <loc0002>", "two four-digit tokens"),
    ],
)
def test_answers_without_a_usable_point_are_refused(name, answer, match):
    with pytest.raises(PointError, match=match):
        point_convention(name).parse(answer)


def test_text_without_points_is_left_alone():
    for points in conventions():
        assert points.to_steerlab("reach for the carrot") == "reach for the carrot"
        assert points.to_steerlab("grasp <the carrot>") == "grasp <the carrot>"
        assert points.from_steerlab("use [x, y] points") == "use [x, y] points"


def test_our_points_must_be_valid_to_go_out():
    for bad in ("[256, 3]", "[1.5, 3]", "[-1, 3]"):
        with pytest.raises(ValueError, match="integers 0..255"):
            point_convention("qwen3").from_steerlab(f"grasp it at {bad}")
    with pytest.raises(ValueError, match="integers 0..255"):
        point_convention("qwen3").format((True, 3))
