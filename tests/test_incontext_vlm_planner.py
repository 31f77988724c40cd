"""The VLM planner end to end: a real short hierarchical episode against a loopback server
playing back answers, with images, text-only, and in other point conventions."""

import logging
import re
from types import SimpleNamespace

import numpy as np
import pytest
from test_incontext_vlm import (  # the loopback server of the client's tests
    KEY,
    Reply,
    Server,
    answer,
)

from steerlab.control import make_high_level, run_hierarchical
from steerlab.incontext import VLMPlanner
from steerlab.incontext.vlm import VLMClient
from steerlab.sim import SteerEnv, make_task, sample_layout


class LogPolicy:
    """Stays put and logs the command it was given at each step."""

    def __init__(self):
        self.seen = []

    def act(self, image, command, state):
        self.seen.append(command)
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


def episode(server, script, queries=4, mode="full", **client):
    server.script = list(script)
    task = make_task("put", ["carrot", "corn"], "plate")
    env = SteerEnv(task, image_size=64, max_steps=20 * queries)
    client = VLMClient(
        server.url,
        "test-vlm",
        KEY,
        timeout=2.0,
        max_retries=1,
        backoff=0.01,
        sleep=lambda s: None,
        **client,
    )
    planner, policy = VLMPlanner(client, mode=mode), LogPolicy()
    try:
        rollout = run_hierarchical(
            env,
            policy,
            planner,
            seed=0,
            layout=sample_layout(task, np.random.default_rng(0)),
            query_every=20,
        )
    finally:
        env.close()
    return planner, policy, rollout


def user_images(request) -> int:
    return sum(p["type"] == "image_url" for p in request["body"]["messages"][1]["content"])


def user_text(request) -> str:
    content = request["body"]["messages"][1]["content"]
    return content if isinstance(content, str) else ""


def test_episode_with_pointing_garbage_errors_and_history(server):
    script = [
        answer(
            "1. Scene: a carrot on the left.\n5. Choice: point.\n"
            "COMMAND: grasp the carrot at <the orange carrot>"
        ),
        answer('{"x": 16, "y": 40}'),  # the pointing query, in the 64 px image
        answer("Je pense que le robot doit bouger."),  # no command line, then a bad one: fall back
        answer("COMMAND: fly to the moon"),
        Reply({"error": {"message": "overloaded"}}, status=503),  # retried once, then falls back
        Reply({"error": {"message": "overloaded"}}, status=503),
        Reply("not json at all"),  # a body that is not JSON: asked again
        answer("**COMMAND:** move left and close the gripper"),
    ]
    planner, policy, rollout = episode(server, script, points="pixels")
    assert [q.text for q in rollout.queries] == [
        "grasp the carrot at [64, 160]",
        "grasp the carrot at [64, 160]",
        "grasp the carrot at [64, 160]",
        "move left and close the gripper",
    ]
    assert all(q.valid for q in rollout.queries) and rollout.refused == 0 and rollout.steps == 80
    assert policy.seen[0] == policy.seen[59] == "grasp the carrot at [64, 160]"
    assert policy.seen[60] == "move left and close the gripper"
    assert [t.result.fallback_used for t in planner.trace] == [False, True, True, False]
    assert [q.fallback for q in rollout.queries] == [False, True, True, False]
    assert [t["fallback"] for t in rollout.timeline()] == [False, True, True, False]
    assert rollout.queries[1].error.startswith("no usable VLM answer: VLMAnswerError")
    assert "HTTP 503" in rollout.queries[2].error and rollout.queries[3].error == ""
    assert planner.stats == {
        "queries": 4,
        "requests": 8,
        "retries": 1,
        "timeouts": 0,
        "connection_errors": 0,
        "http_errors": 2,
        "bad_bodies": 1,
        "bad_answers": 2,
        "fallbacks": 2,
        "images_refused": 0,
    }
    stats = planner.client.stats
    assert (
        stats.fallbacks == 2
        and stats.bad_answers == 2
        and stats.http_errors == 2
        and stats.bad_bodies == 1
    )
    # history: each command request shows the earlier (image, command) pairs plus the current image
    commands = [r for r in server.requests if r["body"]["messages"][0]["role"] == "system"]
    assert user_images(commands[0]) == 1 and len(commands) == 7
    last = commands[-1]
    texts = [p["text"] for p in last["body"]["messages"][1]["content"] if p["type"] == "text"]
    shown = "grasp the carrot at [16.1, 40.1]"  # [64, 160] in the 64 px image's pixels
    assert user_images(last) == 4 and sum(shown in t for t in texts) == 3
    assert "put the carrot on the plate" in last["body"]["messages"][0]["content"]
    assert all(KEY not in repr(t) for t in planner.trace)


def test_saycan_mode_uses_the_subtask_prompt_and_history_is_capped(server):
    planner, _, rollout = episode(
        server, [answer("COMMAND: reach for the carrot")] * 12, queries=12, mode="saycan"
    )
    system = server.requests[0]["body"]["messages"][0]["content"]
    assert "ATOMIC MOTION" not in system and "SUBTASK" in system
    assert user_images(server.requests[-1]) == 11  # 10 history images + the current one
    assert {q.text for q in rollout.queries} == {"reach for the carrot"}
    assert planner.stats["queries"] == 12 and planner.stats["requests"] == 12
    before = planner.client.stats.requests
    planner.reset(SimpleNamespace(task=SimpleNamespace(instruction="reach for the corn")))
    assert planner.stats["requests"] == 0 and planner.client.stats.requests == before


def test_vlm_planner_from_the_factory_reads_the_environment(server, monkeypatch):
    monkeypatch.setenv("STEERLAB_VLM_BASE_URL", server.url)
    monkeypatch.setenv("STEERLAB_VLM_MODEL", "env-model")
    planner = make_high_level("incontext:vlm-no-reasoning")
    assert (
        isinstance(planner, VLMPlanner)
        and planner.mode == "no_reasoning"
        and planner.client.model == "env-model"
    )
    with pytest.raises(ValueError, match="history_limit"):
        VLMPlanner(planner.client, history_limit=11)
    with pytest.raises(ValueError, match="unknown mode"):
        VLMPlanner(planner.client, mode="chatty")


def test_a_text_only_episode_sends_the_scene_as_text_and_points_offline(server):
    script = [answer("COMMAND: grasp the carrot at <the carrot>"), answer("COMMAND: lift it")]
    planner, policy, rollout = episode(server, script, queries=2, images=False)
    first, second = server.requests
    assert all(
        isinstance(m["content"], str) for r in server.requests for m in r["body"]["messages"]
    )
    assert "NO IMAGES" in first["body"]["messages"][0]["content"]
    scene = re.search(r"Current scene: the carrot at \[(\d+), (\d+)\]", user_text(first))
    assert (
        scene
        and "the gripper at [" in user_text(first)
        and "cm above the table" in user_text(first)
    )
    carrot = f"[{scene.group(1)}, {scene.group(2)}]"
    assert rollout.queries[0].text == f"grasp the carrot at {carrot}"  # resolved from the scene
    assert f"and was given the command: grasp the carrot at {carrot}" in user_text(second)
    assert "Step 1: the robot saw the carrot at [" in user_text(second)
    assert planner.stats["requests"] == 2 and planner.stats["fallbacks"] == 0


def test_a_server_refusing_images_turns_the_episode_text_only_once(server, caplog):
    refusal = Reply({"error": {"message": 'can only concatenate str (not "list") to str'}}, 500)
    script = [refusal, answer("COMMAND: reach for the carrot"), answer("COMMAND: move left")]
    with caplog.at_level(logging.WARNING, logger="steerlab.vlm"):
        planner, _, rollout = episode(server, script, queries=2)
    assert [q.text for q in rollout.queries] == ["reach for the carrot", "move left"]
    assert not any(q.fallback for q in rollout.queries)
    assert [isinstance(r["body"]["messages"][1]["content"], str) for r in server.requests] == [
        False,
        True,
        True,
    ]
    assert planner.stats["images_refused"] == 1 and planner.stats["http_errors"] == 1
    assert planner.stats["fallbacks"] == 0 and planner.client.images is False
    assert sum("continuing text-only" in r.getMessage() for r in caplog.records) == 1


def test_points_go_out_and_come_back_in_the_models_convention(server):
    script = [answer("COMMAND: grasp the carrot at [250, 500]"), answer("COMMAND: move up")]
    planner, _, rollout = episode(server, script, queries=2, points="gemini")
    assert rollout.queries[0].text == "grasp the carrot at [128, 64]"  # [y, x] in 0..1000
    shown = [p.get("text") for p in server.requests[1]["body"]["messages"][1]["content"]]
    assert "and was given the command: grasp the carrot at [252, 502]" in shown  # its centre
    system = server.requests[0]["body"]["messages"][0]["content"]
    assert "points are written [y, x] with two integers from 0 to 1000" in system
