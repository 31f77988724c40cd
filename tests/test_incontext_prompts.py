"""In-context prompts: assembly, chat messages (with images or text-only), points in the
model's convention, final-command and point parsing, placeholders."""

import base64
import io

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.incontext.points import POINT_CONVENTIONS, point_convention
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
    scene_text,
)
from steerlab.incontext.scene_parse import parse_scene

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


SCENE = parse_scene(
    np.array([[0, 0, -1, -1], [-1, -1, 1, 1], [-1, -1, 1, 1], [-1, -1, -1, -1]]),
    ["carrot", "plate"],
    gripper=(10, 250),
    opening=1.0,
    height=0.0712,
)


def test_scene_text_names_objects_points_and_the_gripper():
    assert scene_text(SCENE) == (
        "the carrot at [32, 32]; the plate at [160, 96]; the gripper at [10, 250], open, "
        "7 cm above the table"
    )
    assert scene_text(parse_scene(-np.ones((4, 4), int), [])) == "nothing is visible"


def test_text_only_messages_carry_the_scene_as_text_in_the_models_convention():
    history = [HistoryItem(image(value=1), "grasp the carrot at [64, 32]", scene_text(SCENE))]
    gemini = point_convention("gemini")
    system, user = build_prompt(TASK, history, "full", scene=scene_text(SCENE), points=gemini)
    assert isinstance(system["content"], str) and isinstance(user["content"], str)
    assert "NO IMAGES" in system["content"] and gemini.describe() in system["content"]
    text = user["content"]
    assert "Step 1: the robot saw the carrot at [127, 127]; the plate at [377, 627]" in text
    assert "and was given the command: grasp the carrot at [127, 252]" in text  # [y, x]
    assert "Current scene: the carrot at [127, 127]" in text and "[64, 32]" not in text
    assert text.endswith(f"Task: {TASK}\nWhat should the robot's next command be?")
    assert "NO IMAGES" not in build_prompt(TASK, [], "full", image())[0]["content"]


def test_image_messages_show_past_commands_in_the_models_convention():
    history = [HistoryItem(image(value=1), "grasp the carrot at [64, 32]")]
    parts = build_prompt(TASK, history, "full", image(), points=point_convention("qwen3"))[1]
    texts = " ".join(p["text"] for p in parts["content"] if p["type"] == "text")
    assert "grasp the carrot at [252, 127]" in texts and "[64, 32]" not in texts


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({}, "give the current image or, text-only, the scene text"),
        ({"image": image(), "scene": "the carrot at [1, 2]"}, "give the current image or"),
        ({"scene": "  "}, "scene must be non-empty text"),
        (
            {"scene": "the carrot", "history": [HistoryItem(image(), "move left")]},
            r"history\[0\]\.scene must be scene text",
        ),
    ],
)
def test_text_only_prompts_reject_bad_input(kwargs, match):
    args = {"task": TASK, "history": [], "mode": "full"} | kwargs
    with pytest.raises(ValueError, match=match):
        build_prompt(**args)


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


def test_pointing_prompt_states_the_image_size_the_description_and_the_convention():
    messages = build_pointing_prompt("the orange carrot", image(30, 70))
    (message,) = messages
    text, picture = message["content"]
    assert (
        "the orange carrot" in text["text"]
        and "70 pixels wide" in text["text"]
        and "30 pixels tall" in text["text"]
    )
    assert "two integers from 0 to 255" in text["text"] and text["text"].endswith("\n[120, 85]\n")
    assert decode(picture).shape == (30, 70, 3)
    pixels = build_pointing_prompt("the carrot", image(30, 70), point_convention("pixels", 70, 30))
    assert "x from 0 to 70 and y from 0 to 30" in pixels[0]["content"][0]["text"]
    gemini = build_pointing_prompt("the carrot", image(30, 70), point_convention("gemini"))
    assert gemini[0]["content"][0]["text"].endswith("\n[334, 471]\n")  # (120, 85) as [y, x]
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
            "COMMAND: reach for the carrot\nOn reflection...\n"
            "COMMAND: grasp the object at [12, 200]  ",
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


# -- points ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "answer, size, point",
    [
        ('{"x": 120, "y": 85}', (256, 256), (120, 85)),
        ('{"x": 100, "y": 50}', (512, 128), (50, 100)),
        ('```json\n{"x": 639.9, "y": 0}\n```', (640, 480), (255, 0)),
        ('{"x": 1, "y": 1} no wait {"x": 3, "y": 2}', (4, 4), (192, 128)),
        ('The point: {"label": "carrot", "x": 0.5, "y": 480}', (640, 480), (0, 255)),
        ("<think>[1, 1]</think> It is at [320, 240].", (640, 480), (128, 128)),
    ],
)
def test_parse_point_maps_image_pixels_to_0_255(answer, size, point):
    assert parse_point(answer, point_convention("pixels", *size)) == point


@pytest.mark.parametrize(
    "answer, match",
    [
        ("at the carrot", "no point"),
        ('{"x": 10}', "no point"),
        ('{"x": "ten", "y": 3}', "is not a number"),
        ('{"x": true, "y": 3}', "is not a number"),
        ('{"x": 10, "y": 300}', "y = 300 is outside 0..256"),
        ('{"x": -1, "y": 3}', "x = -1 is outside"),
        ('{"x": NaN, "y": 3}', "not a number"),
        (None, "must be text"),
    ],
)
def test_parse_point_rejects_garbage(answer, match):
    with pytest.raises(VLMAnswerError, match=match):
        parse_point(answer, point_convention("pixels", 256, 256))


def test_parse_point_reads_the_convention_it_is_given():
    assert parse_point("[250, 500]", point_convention("gemini")) == (128, 64)
    assert parse_point("[250, 500]", point_convention("qwen3")) == (64, 128)
    assert parse_point("[250, 100]", point_convention("steerlab")) == (250, 100)


@given(st.integers(1, 2000), st.integers(1, 2000), st.floats(0, 1), st.floats(0, 1))
def test_parse_point_always_lands_in_0_255(w, h, fx, fy):
    points = point_convention("pixels", w, h)
    x, y = parse_point(f'{{"x": {fx * w:.6f}, "y": {fy * h:.6f}}}', points)
    assert 0 <= x <= 255 and 0 <= y <= 255


def test_final_commands_are_read_in_the_convention_given():
    answer = "5. Choice: point.\nCOMMAND: move along [250, 500], [500, 1000]"
    assert parse_final_command(answer) == "move along [250, 500], [500, 1000]"
    assert parse_final_command(answer, point_convention("gemini")) == (
        "move along [128, 64], [255, 128]"
    )
    paligemma = point_convention("paligemma")
    assert parse_final_command("COMMAND: grasp it at <loc0256><loc0512>", paligemma) == (
        "grasp it at [128, 64]"
    )
    with pytest.raises(VLMAnswerError, match="x = 1200 is outside 0..1000"):
        parse_final_command("COMMAND: grasp it at [10, 1200]", point_convention("gemini"))
    with pytest.raises(VLMAnswerError, match="x = 300 is outside 0..255"):
        parse_final_command("COMMAND: grasp it at [300, 1]", point_convention("steerlab"))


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


def examples(text):
    return [
        ex
        for line in text.splitlines()
        if line.startswith("Examples:")
        for ex in line.split('"')[1::2]
    ]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", POINT_CONVENTIONS)
def test_the_prompts_show_their_points_in_the_models_convention(mode, name):
    points = point_convention(name, 128, 128)
    ours, theirs = load_prompt(mode), load_prompt(mode, points)
    assert [points.to_steerlab(ex) for ex in examples(theirs)] == examples(ours)
    assert "{points}" not in theirs
    if mode != "saycan":  # saycan shows no points
        assert points.describe() in theirs
        if name in ("qwen3", "gemini", "paligemma"):
            assert "[144, 123]" in ours and "[144, 123]" not in theirs


@pytest.mark.parametrize("mode", MODES)
def test_every_example_in_the_prompts_parses_with_the_command_grammar(mode):
    from steerlab.commands import parse, style_of

    found = examples(load_prompt(mode))
    assert len(found) >= 5
    styles = {
        style_of(parse(fill_placeholders(ex, [(128, 128)] * len(find_placeholders(ex)))))
        for ex in found
    }
    assert styles == (
        {"subtask"} if mode == "saycan" else {"subtask", "motion", "trace", "point", "combination"}
    )
