"""Pictures of reasoner answers: the pixels an answer points at, extra marks, held-out scenes."""

import numpy as np
import pytest

from steerlab.reasoner import Decoded, answers_figure, held_out_scene, pointed_pixels
from steerlab.sim import HELD_OUT_NAMES


def test_pointed_pixels_read_the_command_and_the_grounding():
    point = Decoded("move to the carrot at [12, 34]", None, "", grounded=np.array([5, 6]))
    trace = Decoded("follow [1, 2], [3, 4]", "why", "")
    found = pointed_pixels(point)
    assert found["command"].tolist() == [12, 34] and found["grounded"].tolist() == [5, 6]
    assert pointed_pixels(trace)["command"].tolist() == [1, 2]
    assert pointed_pixels(Decoded("move left", None, "")) == {"command": None, "grounded": None}
    assert pointed_pixels(Decoded("not a command", None, ""))["command"] is None


def test_answers_figure_draws_extra_marks_and_checks_their_count():
    image = np.zeros((64, 64, 3), np.uint8)
    answers = [Decoded("move to the carrot at [12, 34]", "r", ""), Decoded("[3, 4]", None, "")]
    marks = [{"points": [[100, 100]], "labels": ["carrot"]}, None]
    fig = answers_figure([image, image], answers, marks=marks, ncols=2)
    assert len(fig.axes) == 2
    with pytest.raises(ValueError, match="1 marks for 2 answers"):
        answers_figure([image, image], answers, marks=marks[:1])


def test_a_held_out_scene_shows_a_held_out_kind():
    scene = held_out_scene("reach", 0)
    assert scene["name"] in HELD_OUT_NAMES and scene["name"] in scene["task"]
    assert scene["image"].shape == (128, 128, 3) and scene["state"].shape == (7,)
    assert ((0 <= scene["centre"]) & (scene["centre"] <= 255)).all()
