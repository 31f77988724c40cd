"""In-context prompts: assembly, chat messages, final-command and point parsing, placeholders."""

import base64
import io

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.incontext.prompts import (
    HISTORY_LIMIT,
    MODES,
    PROMPT_NAMES,
    HistoryItem,
    VLMAnswerError,
    build_pointing_prompt,
    build_prompt,
    image_part,
    load_prompt,
    parse_final_command,
    parse_point,
)

TASK = "put the carrot on the plate"


def image(h=24, w=32, value=0):
    rng = np.random.default_rng(value)
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def decode(part):
    assert part["type"] == "image_url"
    url = part["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))))


# -- prompt texts ----------------------------------------------------------------------


@pytest.mark.parametrize("name", PROMPT_NAMES)
def test_every_prompt_loads_with_directives_expanded(name):
    text = load_prompt(name)
    assert text.strip()
    assert "@include" not in text and "@styles" not in text and "###" not in text


def test_full_prompt_explains_every_style_with_strengths_weaknesses_and_examples():
    text = load_prompt("full")
    for title in (
        "TASK:",
        "SUBTASK:",
        "ATOMIC MOTION:",
        "GRIPPER TRACE:",
        "POINT:",
        "COMBINATION:",
        "PLACEHOLDERS:",
    ):
        assert title in text
    assert text.count("Strengths:") == 6 and text.count("Weaknesses:") == 6
    assert text.count("Examples:") == 7
    assert "[0, 0] is the top-left corner" in text
    assert "column counted from the left" in text and "row counted from the top" in text
    assert "Think step by step" in text
    assert text.rstrip().endswith("COMMAND: <the command>")
    assert "{task}" in text


def test_variants_differ_where_they_should():
    full, no_reason, saycan = (load_prompt(m) for m in MODES)
    assert "Think step by step" not in no_reason and "Do not explain" in no_reason
    assert "ATOMIC MOTION:" in no_reason and "HOW TO USE THE HISTORY" in no_reason
    assert (
        "SUBTASK:" in saycan
        and "Think step by step" in saycan
        and "HOW TO USE THE HISTORY" in saycan
    )
    for other in (
        "ATOMIC MOTION:",
        "POINT:",
        "GRIPPER TRACE:",
        "COMBINATION:",
        "PLACEHOLDERS:",
        "[0, 0]",
    ):
        assert other not in saycan
    assert full != no_reason != saycan


def test_load_prompt_rejects_unknown_names():
    with pytest.raises(
        ValueError, match="unknown prompt 'fancy'.*full, no_reasoning, saycan, pointing"
    ):
        load_prompt("fancy")
    with pytest.raises(ValueError, match="unknown prompt"):
        load_prompt("_intro")  # fragments are not prompts


# -- chat messages -----------------------------------------------------------------------


def test_build_prompt_messages_carry_task_history_and_current_image():
    history = [HistoryItem(image(value=i), f"move left {i}") for i in range(3)]
    current = image(40, 50, value=99)
    messages = build_prompt(TASK, history, "full", current)
    assert [m["role"] for m in messages] == ["system", "user"]
    assert TASK in messages[0]["content"] and "{task}" not in messages[0]["content"]
    parts = messages[1]["content"]
    images = [decode(p) for p in parts if p["type"] == "image_url"]
    assert len(images) == 4
    for got, item in zip(images, history):
        np.testing.assert_array_equal(got, item.image)
    np.testing.assert_array_equal(images[-1], current)
    texts = " ".join(p["text"] for p in parts if p["type"] == "text")
    assert [texts.index(f"move left {i}") for i in range(3)] == sorted(
        texts.index(f"move left {i}") for i in range(3)
    )
    assert "last 3 commands" in texts and TASK in texts


def test_history_is_cut_to_the_most_recent_ten():
    history = [
        HistoryItem(image(8, 8, value=i), f"command number {i}") for i in range(HISTORY_LIMIT + 5)
    ]
    parts = build_prompt(TASK, history, "saycan", image())[1]["content"]
    texts = " ".join(p["text"] for p in parts if p["type"] == "text")
    assert sum(p["type"] == "image_url" for p in parts) == HISTORY_LIMIT + 1
    assert (
        "command number 4 " not in texts + " "
        and "command number 5" in texts
        and "command number 14" in texts
    )


def test_empty_history_is_said_plainly():
    parts = build_prompt(TASK, [], "no_reasoning", image())[1]["content"]
    assert "no commands have been issued yet" in parts[0]["text"]
    assert sum(p["type"] == "image_url" for p in parts) == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mode": "react"}, "unknown mode 'react'"),
        ({"task": "  "}, "task must be non-empty"),
        ({"history": "reach"}, "history must be a list"),
        ({"history": [("img", "cmd")]}, r"history\[0\] must be a HistoryItem"),
        (
            {"history": [HistoryItem(np.zeros((4, 4), np.uint8), "x")]},
            r"history\[0\]\.image must be \(H, W, 3\) uint8",
        ),
        ({"history": [HistoryItem(np.zeros((4, 4, 3), np.uint8), "")]}, r"history\[0\]\.command"),
        ({"image": np.zeros((4, 4, 3), np.float32)}, "build_prompt: image must be .* uint8"),
        ({"image": [[0]]}, "must be a numpy array"),
    ],
)
def test_build_prompt_rejects_bad_input(kwargs, match):
    args = {"task": TASK, "history": [], "mode": "full", "image": image()} | kwargs
    with pytest.raises(ValueError, match=match):
        build_prompt(**args)


def test_pointing_prompt_states_the_image_size_and_the_description():
    messages = build_pointing_prompt("the orange carrot", image(30, 70))
    (message,) = messages
    text, picture = message["content"]
    assert (
        "the orange carrot" in text["text"]
        and "70 pixels wide" in text["text"]
        and "30 pixels tall" in text["text"]
    )
    assert '{"x": 120, "y": 85}' in text["text"]
    assert decode(picture).shape == (30, 70, 3)
    with pytest.raises(ValueError, match="description must be non-empty"):
        build_pointing_prompt("", image())


def test_image_part_round_trips_exactly():
    img = image(17, 23, value=5)
    np.testing.assert_array_equal(decode(image_part(img)), img)


# -- final command -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "answer, command",
    [
        ("1. Scene: ...\n5. Choice: motion.\nCOMMAND: move left and down", "move left and down"),
        (
            "COMMAND: reach for the carrot\nOn reflection...\nCOMMAND: grasp the object at [12, 200]  ",
            "grasp the object at [12, 200]",
        ),
        ('COMMAND: "move up"', "move up"),
        ("COMMAND: `move up`", "move up"),
        ("**COMMAND:** move right", "move right"),
        ("**COMMAND**: move right", "move right"),
        ("5. COMMAND: open the gripper", "open the gripper"),
        ("Final command: close the gripper", "close the gripper"),
        ("command: lift the eggplant", "lift the eggplant"),
        ("COMMAND:\n\n  move forward\n", "move forward"),
        ("<think>COMMAND: wrong</think>\nCOMMAND: grasp <the carrot>", "grasp <the carrot>"),
    ],
)
def test_parse_final_command_takes_the_last_command_line(answer, command):
    assert parse_final_command(answer) == command


@pytest.mark.parametrize(
    "answer, match",
    [
        ("I would move left.", "no final 'COMMAND:' line"),
        ("- Subtask command: reach for the carrot", "no final 'COMMAND:' line"),
        ("COMMAND:   \n", "empty"),
        ('COMMAND: ""', "empty"),
        ("<think>COMMAND: move left", "no final 'COMMAND:' line"),
        (None, "must be text"),
    ],
)
def test_parse_final_command_rejects_answers_without_a_command(answer, match):
    with pytest.raises(VLMAnswerError, match=match):
        parse_final_command(answer)
    assert issubclass(VLMAnswerError, ValueError)


@given(
    reasoning=st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=200),
    command=st.from_regex(r"[a-z][a-z ,\[\]0-9]{0,40}[a-z\]]", fullmatch=True),
)
def test_parse_final_command_recovers_any_command_after_any_reasoning(reasoning, command):
    assert parse_final_command(f"{reasoning}\nCOMMAND: {command}") == command


# -- points --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "answer, size, point",
    [
        ('{"x": 120, "y": 85}', (256, 256), (120, 85)),
        ('{"x": 100, "y": 50}', (512, 128), (50, 100)),
        ('```json\n{"x": 639.9, "y": 0}\n```', (640, 480), (255, 0)),
        ('{"x": 1, "y": 1} no wait {"x": 3, "y": 2}', (4, 4), (192, 128)),
        ('The point: {"label": "carrot", "x": 0.5, "y": 480}', (640, 480), (0, 255)),
    ],
)
def test_parse_point_maps_image_pixels_to_0_255(answer, size, point):
    assert parse_point(answer, *size) == point


@pytest.mark.parametrize(
    "answer, match",
    [
        ("at the carrot", "no JSON"),
        ('{"x": 10}', "no JSON"),
        ('{"x": "ten", "y": 3}', "'x' is not a number"),
        ('{"x": true, "y": 3}', "'x' is not a number"),
        ('{"x": 10, "y": 300}', "y=300 is outside the image"),
        ('{"x": -1, "y": 3}', "x=-1 is outside the image"),
        ('{"x": NaN, "y": 3}', "not a number"),
    ],
)
def test_parse_point_rejects_garbage(answer, match):
    with pytest.raises(VLMAnswerError, match=match):
        parse_point(answer, 256, 256)


def test_parse_point_checks_the_image_size():
    with pytest.raises(ValueError, match="width must be a positive integer"):
        parse_point('{"x": 1, "y": 1}', 0, 10)


@given(st.integers(1, 2000), st.integers(1, 2000), st.floats(0, 1), st.floats(0, 1))
def test_parse_point_always_lands_in_0_255(w, h, fx, fy):
    x, y = parse_point(f'{{"x": {fx * w}, "y": {fy * h}}}', w, h)
    assert 0 <= x <= 255 and 0 <= y <= 255


# -- placeholders --------------------------------------------------------------------------


def test_placeholders_are_found_and_filled_in_order():
    command = "move <the carrot on the left> to < the plate >"
    assert find_placeholders(command) == ["the carrot on the left", "the plate"]
    assert fill_placeholders(command, [(10, 20), (200, 30)]) == "move [10, 20] to [200, 30]"
    assert (
        find_placeholders("move left") == [] and fill_placeholders("move left", []) == "move left"
    )


def test_fill_placeholders_rejects_wrong_points():
    with pytest.raises(ValueError, match="1 placeholders .* but 2 points"):
        fill_placeholders("grasp <the carrot>", [(1, 2), (3, 4)])
    with pytest.raises(ValueError, match=r"points\[0\] = \(256, 2\)"):
        fill_placeholders("grasp <the carrot>", [(256, 2)])


@pytest.mark.parametrize("mode", MODES)
def test_every_example_in_the_prompts_parses_with_the_command_grammar(mode):
    from steerlab.commands import parse, style_of

    examples = [
        ex
        for line in load_prompt(mode).splitlines()
        if line.startswith("Examples:")
        for ex in line.split('"')[1::2]
    ]
    assert len(examples) >= 5
    styles = {
        style_of(parse(fill_placeholders(ex, [(128, 128)] * len(find_placeholders(ex)))))
        for ex in examples
    }
    assert styles == (
        {"subtask"} if mode == "saycan" else {"subtask", "motion", "trace", "point", "combination"}
    )
