"""The steering console without a browser: pixel mapping, placeholders, bad commands, the 2 s rule,
widgets."""

import asyncio

import numpy as np
import pytest

from steerlab.control import ConsoleSession, click_to_pixel, fill_next
from steerlab.control.console_logic import mark_points
from steerlab.sim import SteerEnv, sample_task


class Recorder:
    """A policy that moves left on 'move left' and records what it was told."""

    def __init__(self):
        self.seen = []

    def act(self, image, command, state):
        self.seen.append(command)
        return np.array([0, 0.01 if command == "move left" else 0.0, 0, 0, 0, 0, 1.0])


@pytest.fixture
def session():
    task, layout = sample_task("reach", np.random.default_rng(0))
    env = SteerEnv(task, image_size=64)
    yield ConsoleSession(env, Recorder(), seed=0, layout=layout)
    env.close()


def test_click_to_pixel_maps_any_picture_size_to_0_255():
    assert click_to_pixel(0, 0, 384, 384) == (0, 0)
    assert click_to_pixel(383.9, 383.9, 384, 384) == (255, 255)
    assert click_to_pixel(192, 96, 384, 384) == (128, 64)
    assert click_to_pixel(10, 20, 128, 64) == (20, 80)  # floor(u * 256 / W) per axis
    for x, y in [(-1, 5), (5, -0.5), (384, 5), (5, 400), (float("nan"), 3)]:
        assert click_to_pixel(x, y, 384, 384) is None
    with pytest.raises(ValueError, match="positive"):
        click_to_pixel(1, 1, 0, 10)


def test_fill_next_fills_placeholders_in_order():
    text = "move from <start> to <goal>"
    once = fill_next(text, (1, 2))
    assert once == "move from [1, 2] to <goal>"
    assert fill_next(once, (3, 4)) == "move from [1, 2] to [3, 4]"
    assert fill_next("move left", (3, 4)) == "move left"


def test_clicks_fill_the_draft_and_outside_clicks_are_ignored(session):
    session.set_draft("go to the carrot at <p> then <q>")
    assert session.click(192, 96, 384, 384) == (128, 64)
    assert (
        session.draft == "go to the carrot at [128, 64] then <q>"
        and "1 placeholder" in session.message
    )
    assert session.click(400, 10, 384, 384) is None
    assert "ignored" in session.message and session.draft.endswith("<q>")
    assert not session.submit() and "fill 1 placeholder" in session.message
    assert session.command == session.env.task.instruction


def test_a_bad_command_shows_the_grammar_message_and_keeps_the_last(session):
    assert session.submit("move left")
    session.step(10)
    assert not session.submit("grasp the carrot at [300, 2]")
    assert "outside 0..255" in session.message and session.command == "move left"
    session.step(2)
    assert session.policy.seen[-2:] == ["move left", "move left"]
    assert [q.valid for q in session.queries] == [True, True, False]


def test_interventions_are_at_least_two_seconds_apart(session):
    assert session.submit("move left")
    assert session.command == "move left" and session.last_intervention == 0
    session.step(4)
    assert session.submit("move right") and session.pending == "move right"
    assert "step 10" in session.message
    session.step(6)  # steps 4..9 still move left
    assert session.command == "move left"
    session.step(1)  # step 10: the queued command takes over
    assert session.command == "move right" and session.policy.seen[-1] == "move right"
    assert [q.step for q in session.queries] == [0, 0, 10]


def test_run_to_the_end_status_and_reset(session):
    session.step(1000)
    assert session.done and session.steps == session.env.max_steps
    assert f"step {session.steps}/{session.env.max_steps}" in session.status()
    assert "episode over" in session.message
    first = session.path[0].copy()
    session.reset()
    assert session.steps == 0 and not session.done and np.allclose(session.path[0], first)
    assert session.command == session.env.task.instruction


def test_mark_points_draws_on_a_copy():
    img = np.zeros((64, 64, 3), np.uint8)
    out = mark_points(img, [(128, 64)])
    assert img.max() == 0 and tuple(out[16, 32]) == (255, 40, 40)


def test_widget_console_wires_clicks_buttons_and_status(session):
    from steerlab.control import SteeringConsole

    console = SteeringConsole(session.env, Recorder(), seed=0, layout=session.layout, size=256)
    console.text.value = "go to the carrot at <p>"
    console.on_click({"type": "click", "dataX": 64, "dataY": 32})
    assert console.text.value == "go to the carrot at [64, 32]"
    console.buttons["send"].click()
    assert console.session.command == "go to the carrot at [64, 32]" and console.text.value == ""
    console.buttons["step 2 s"].click()
    assert console.session.steps == 10 and "step 10/" in console.status.value
    console.text.value = "move [300, 2]"
    console.buttons["send"].click()
    assert "unclosed" in console.message.value or "outside" in console.message.value
    console.burst, console.interval = 3, 0.0
    asyncio.run(
        asyncio.wait_for(console.play(), timeout=60)
    )  # "run" plays bursts until the episode ends
    assert console.session.done and "episode over" in console.message.value
    console.buttons["reset"].click()
    assert console.session.steps == 0 and console.image.value[:4] == b"\x89PNG"
    console.close()
