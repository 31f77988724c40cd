"""The VLM client against a real HTTP server on loopback that records requests and plays back
a script."""

import base64
import io
import json
import logging
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from PIL import Image

from steerlab.incontext.prompts import HistoryItem, build_prompt
from steerlab.incontext.vlm import (
    AskResult,
    VLMClient,
    VLMImagesRefused,
    VLMResponseError,
    VLMTransportError,
)

KEY = "sk-test-5ecret-DO-NOT-LEAK-0123456789"
TASK = "put the carrot on the plate"


@dataclass
class Reply:
    """One scripted response: status, body (dict -> JSON), extra headers, seconds to wait first."""

    body: object = None
    status: int = 200
    headers: dict = field(default_factory=dict)
    delay: float = 0.0


def answer(text):
    return Reply(
        {
            "id": "x",
            "object": "chat.completion",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}}],
        }
    )


class Server:
    """A ThreadingHTTPServer on 127.0.0.1 that pops one scripted `Reply` per request."""

    def __init__(self):
        self.script: list[Reply] = []
        self.requests: list[dict] = []
        self.stop = threading.Event()
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                length = int(self.headers.get("Content-Length", 0))
                raw = self.rfile.read(length)
                owner.requests.append(
                    {"path": self.path, "headers": dict(self.headers), "body": json.loads(raw)}
                )
                reply = (
                    owner.script.pop(0) if owner.script else Reply("script exhausted", status=418)
                )
                if reply.delay and owner.stop.wait(reply.delay):
                    return
                body = (
                    reply.body if isinstance(reply.body, (bytes, str)) else json.dumps(reply.body)
                )
                body = body.encode() if isinstance(body, str) else body
                try:
                    self.send_response(reply.status)
                    for k, v in reply.headers.items():
                        self.send_header(k, v)
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
                    pass

            def log_message(self, *args):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self.thread.start()

    def close(self):
        self.stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


@pytest.fixture
def sleeps():
    return []


@pytest.fixture
def client(server, sleeps):
    return VLMClient(
        server.url,
        "test-vlm",
        KEY,
        timeout=2.0,
        max_retries=2,
        backoff=0.5,
        seed=0,
        sleep=sleeps.append,
    )


def image(h=20, w=30, value=0):
    return np.random.default_rng(value).integers(0, 256, (h, w, 3), dtype=np.uint8)


def messages():
    return build_prompt(
        TASK, [HistoryItem(image(value=1), "reach for the carrot")], "full", image(48, 64)
    )


def accept(command):
    if "banana" in command:
        raise ValueError(f"unknown word 'banana' in {command!r}")


# -- requests -----------------------------------------------------------------------------


def test_request_has_bearer_auth_json_model_and_png_images(server, client):
    server.script = [answer("1. Scene: a carrot.\nCOMMAND: reach for the carrot")]
    assert client.complete(messages()) == "1. Scene: a carrot.\nCOMMAND: reach for the carrot"
    (req,) = server.requests
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["Authorization"] == f"Bearer {KEY}"
    assert req["headers"]["Content-Type"] == "application/json"
    body = req["body"]
    assert body["model"] == "test-vlm" and body["stream"] is False and body["temperature"] == 0.0
    assert [m["role"] for m in body["messages"]] == ["system", "user"]
    urls = [
        p["image_url"]["url"] for p in body["messages"][1]["content"] if p["type"] == "image_url"
    ]
    sizes = [
        Image.open(io.BytesIO(base64.b64decode(u.removeprefix("data:image/png;base64,")))).size
        for u in urls
    ]
    assert sizes == [(30, 20), (64, 48)]  # PIL sizes are (width, height)
    assert client.stats.requests == 1 and client.stats.retries == 0


def test_settings_come_from_the_environment(server, monkeypatch):
    monkeypatch.setenv("STEERLAB_VLM_BASE_URL", server.url + "/")
    monkeypatch.setenv("STEERLAB_VLM_MODEL", "env-model")
    monkeypatch.delenv("STEERLAB_VLM_API_KEY", raising=False)
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    server.script = [answer("COMMAND: move left")]
    client = VLMClient(timeout=2.0)
    assert client.complete(messages()) == "COMMAND: move left"
    req = server.requests[0]
    assert (
        req["body"]["model"] == "env-model" and req["headers"]["Authorization"] == f"Bearer {KEY}"
    )


def test_timeout_and_retries_come_from_the_environment(monkeypatch):
    monkeypatch.setenv("STEERLAB_VLM_TIMEOUT", "0.25")
    monkeypatch.setenv("STEERLAB_VLM_MAX_RETRIES", "0")
    client = VLMClient("http://127.0.0.1:9/v1", "m")
    assert client.timeout == 0.25 and client.max_retries == 0
    assert VLMClient("http://127.0.0.1:9/v1", "m", timeout=3, max_retries=2).max_retries == 2
    monkeypatch.setenv("STEERLAB_VLM_TIMEOUT", "soon")
    with pytest.raises(ValueError, match="STEERLAB_VLM_TIMEOUT must be a number, got 'soon'"):
        VLMClient("http://127.0.0.1:9/v1", "m")
    monkeypatch.setenv("STEERLAB_VLM_TIMEOUT", "-1")
    with pytest.raises(ValueError, match="timeout must be > 0 seconds, got -1.0"):
        VLMClient("http://127.0.0.1:9/v1", "m")
    monkeypatch.delenv("STEERLAB_VLM_TIMEOUT")
    monkeypatch.setenv("STEERLAB_VLM_MAX_RETRIES", "2.5")
    with pytest.raises(ValueError, match="STEERLAB_VLM_MAX_RETRIES must be an integer, got '2.5'"):
        VLMClient("http://127.0.0.1:9/v1", "m")


def test_no_key_sends_no_authorization(server):
    server.script = [answer("COMMAND: move left")]
    VLMClient(server.url, "m", api_key="", timeout=2.0).complete(messages())
    assert "Authorization" not in server.requests[0]["headers"]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"base_url": None}, "no base URL"),
        ({"base_url": "localhost:11434/v1"}, "must start with http"),
        ({"model": None}, "no model"),
        ({"timeout": 0}, "timeout must be > 0"),
        ({"max_retries": -1}, "max_retries must be an integer"),
    ],
)
def test_bad_settings_are_refused(monkeypatch, kwargs, match):
    for name in ("STEERLAB_VLM_BASE_URL", "OPENAI_BASE_URL", "STEERLAB_VLM_MODEL"):
        monkeypatch.delenv(name, raising=False)
    args = {"base_url": "http://127.0.0.1:9/v1", "model": "m"} | kwargs
    with pytest.raises(ValueError, match=match):
        VLMClient(**args)


# -- retries ------------------------------------------------------------------------------------


def test_429_honours_retry_after_capped(server, sleeps):
    client = VLMClient(server.url, "m", KEY, timeout=2.0, max_retry_after=5.0, sleep=sleeps.append)
    server.script = [
        Reply({"error": {"message": "slow down"}}, 429, {"Retry-After": "2"}),
        Reply({"error": {"message": "slow down"}}, 429, {"Retry-After": "3600"}),
        answer("COMMAND: move up"),
    ]
    assert client.complete(messages()) == "COMMAND: move up"
    assert sleeps == [2.0, 5.0]
    assert (client.stats.requests, client.stats.retries, client.stats.http_errors) == (3, 2, 2)


def test_500_then_success_backs_off_with_seeded_jitter(server, sleeps):
    def run(seed):
        waits = []
        c = VLMClient(server.url, "m", KEY, timeout=2.0, backoff=0.5, seed=seed, sleep=waits.append)
        server.script = [Reply("boom", 500), Reply("bad gateway", 502), answer("COMMAND: move up")]
        assert c.complete(messages()) == "COMMAND: move up"
        return waits

    first, again = run(7), run(7)
    assert first == again  # same seed, same waits
    assert 0.25 <= first[0] < 0.5 and 0.5 <= first[1] < 1.0  # 0.5 * 2**i, jitter factor in [0.5, 1)


def test_retries_give_up_after_max_retries(server, client, sleeps):
    server.script = [Reply("busy", 503)] * 3
    with pytest.raises(VLMTransportError, match="HTTP 503") as info:
        client.complete(messages())
    assert info.value.status == 503 and len(server.requests) == 3 and len(sleeps) == 2


def test_client_errors_are_not_retried(server, client):
    server.script = [Reply({"error": {"message": "model 'test-vlm' not found"}}, 404)]
    with pytest.raises(VLMTransportError, match="HTTP 404 .*model 'test-vlm' not found"):
        client.complete(messages())
    assert client.stats.requests == 1 and client.stats.retries == 0


def test_a_slow_server_times_out_and_is_retried(server, sleeps):
    client = VLMClient(server.url, "m", KEY, timeout=0.2, max_retries=1, sleep=sleeps.append)
    server.script = [Reply(answer("COMMAND: too late").body, delay=2.0), answer("COMMAND: move up")]
    assert client.complete(messages()) == "COMMAND: move up"
    assert client.stats.timeouts == 1 and client.stats.retries == 1


def test_connection_refused_is_a_transport_error(sleeps):
    probe = ThreadingHTTPServer(("127.0.0.1", 0), BaseHTTPRequestHandler)
    port = probe.server_address[1]
    probe.server_close()  # nothing listens on this port now
    client = VLMClient(
        f"http://127.0.0.1:{port}/v1", "m", KEY, timeout=1.0, max_retries=1, sleep=sleeps.append
    )
    with pytest.raises(VLMTransportError, match="cannot reach"):
        client.complete(messages())
    assert client.stats.connection_errors == 2 and len(sleeps) == 1


@pytest.mark.parametrize(
    "reply, why",
    [
        (Reply("<html>gateway</html>"), "not JSON"),
        (Reply({"choices": []}), "no choices"),
        (Reply({"choices": [{"message": {"role": "assistant"}}]}), "no message.content"),
        (Reply({"choices": [{"message": {"content": "   "}}]}), "no message.content"),
        (Reply([1, 2]), "not a JSON object"),
    ],
)
def test_unusable_bodies_raise_response_errors(server, client, reply, why):
    server.script = [reply]
    with pytest.raises(VLMResponseError, match=why):
        client.complete(messages())
    assert client.stats.bad_bodies == 1


def test_content_parts_are_joined(server, client):
    server.script = [
        Reply(
            {
                "choices": [
                    {
                        "message": {
                            "content": [
                                {"type": "text", "text": "COMMAND: "},
                                {"type": "text", "text": "move up"},
                            ]
                        }
                    }
                ]
            }
        )
    ]
    assert client.complete(messages()) == "COMMAND: move up"


# -- ask_command ----------------------------------------------------------------------------------


def test_ask_command_returns_a_good_answer(server, client):
    server.script = [answer("Scene: carrot.\nCOMMAND: reach for the carrot")]
    result = client.ask_command(messages(), accept, fallback=TASK)
    assert result == AskResult(
        "reach for the carrot", "Scene: carrot.\nCOMMAND: reach for the carrot", False, []
    )


def test_missing_command_is_asked_again_with_a_correction(server, client):
    server.script = [answer("I think the robot should go left."), answer("COMMAND: move left")]
    result = client.ask_command(messages(), accept, fallback=TASK)
    assert result.command == "move left" and not result.fallback_used
    assert len(result.errors) == 1 and "no final 'COMMAND:' line" in result.errors[0]
    second = server.requests[1]["body"]["messages"]
    assert second[-2] == {"role": "assistant", "content": "I think the robot should go left."}
    assert second[-1]["role"] == "user" and "COMMAND: <command>" in second[-1]["content"]
    assert client.stats.bad_answers == 1 and client.stats.fallbacks == 0


def test_rejected_twice_falls_back_and_logs(server, client, caplog):
    server.script = [answer("COMMAND: grasp the banana"), answer("COMMAND: reach for the banana")]
    with caplog.at_level(logging.INFO, logger="steerlab.vlm"):
        result = client.ask_command(messages(), accept, fallback="move left")
    assert result.command == "move left" and result.fallback_used
    assert result.raw_answer == "COMMAND: reach for the banana"
    assert [("banana" in e and "ValueError" in e) for e in result.errors] == [True, True]
    assert "unknown word 'banana'" in server.requests[1]["body"]["messages"][-1]["content"]
    assert client.stats.bad_answers == 2 and client.stats.fallbacks == 1
    assert any(
        r.levelno == logging.WARNING and "falling back to 'move left'" in r.getMessage()
        for r in caplog.records
    )


@pytest.mark.parametrize(
    "script",
    [
        [Reply("not json at all"), Reply({"choices": []})],
        [Reply("busy", 503)] * 3,
        [Reply(delay=2.0), Reply(delay=2.0)],
    ],
    ids=["bad bodies", "server down", "timeouts"],
)
def test_network_and_body_trouble_never_raise_out_of_ask_command(server, sleeps, script):
    client = VLMClient(
        server.url, "m", KEY, timeout=0.2, max_retries=1, backoff=0.01, sleep=sleeps.append
    )
    server.script = list(script)
    result = client.ask_command(messages(), accept, fallback=TASK)
    assert result.command == TASK and result.fallback_used and result.errors
    assert client.stats.fallbacks == 1
    assert len(server.requests) <= 4  # bounded: at most 2 tries x 2 requests


def test_placeholders_are_resolved_by_pointing_queries(server, sleeps):
    client = VLMClient(server.url, "m", KEY, timeout=2.0, points="pixels", sleep=sleeps.append)
    server.script = [
        answer("COMMAND: move <the carrot> to <the plate>"),
        answer('{"x": 32, "y": 24}'),
        answer('Sure: {"x": 63, "y": 0}'),
    ]
    current = image(48, 64)
    result = client.ask_command(messages(), accept, fallback=TASK, image=current)
    assert result.command == "move [128, 128] to [252, 0]" and not result.fallback_used
    pointing = server.requests[1]["body"]["messages"][0]["content"]
    assert "the carrot" in pointing[0]["text"] and "64 pixels wide" in pointing[0]["text"]
    assert "the plate" in server.requests[2]["body"]["messages"][0]["content"][0]["text"]


def test_a_bad_point_counts_as_a_bad_answer(server, client):
    server.script = [
        answer("COMMAND: grasp <the carrot>"),
        answer("it is on the left"),
        answer("COMMAND: move left"),
    ]
    result = client.ask_command(messages(), accept, fallback=TASK, image=image())
    assert result.command == "move left" and "no point written [x, y]" in result.errors[0]
    assert client.stats.bad_answers == 1


# -- the key stays secret ----------------------------------------------------------------------


def test_the_api_key_never_appears_in_logs_reprs_or_errors(server, sleeps, caplog):
    client = VLMClient(
        server.url, "m", KEY, timeout=0.2, max_retries=1, backoff=0.01, sleep=sleeps.append
    )
    server.script = [
        Reply({"error": {"message": f"invalid api key {KEY}"}}, 401),  # server echoes the key
        Reply(f"<html>{KEY}</html>", 500),
        Reply(f"oops {KEY}"),  # retry, then bad body
        answer(f"COMMAND: grasp the banana {KEY}"),  # rejected: fallback
        answer("no command here"),
        answer(f"still none {KEY}"),  # missing twice: fallback
    ]
    seen = [repr(client), str(client), repr(vars(client)), repr(client.stats)]
    with caplog.at_level(logging.DEBUG, logger="steerlab.vlm"):
        with pytest.raises(VLMTransportError) as info:
            client.complete(messages())
        seen += [str(info.value), repr(info.value)]
        for _ in range(2):
            result = client.ask_command(messages(), accept, fallback=TASK)
            seen += [repr(result), *result.errors]
    seen += [caplog.text, *(r.getMessage() for r in caplog.records)]
    assert client.stats.fallbacks == 2 and caplog.records
    assert "api_key=set" in repr(client)
    for text in seen:
        assert KEY not in text


def test_ask_command_with_the_grammar_as_validator(server):
    from steerlab.commands import Point, parse

    client = VLMClient(server.url, "m", KEY, timeout=2.0, points="pixels")
    server.script = [
        answer("COMMAND: grasp the carrot at <the carrot>"),
        answer('{"x": 16, "y": 36}'),
        answer("COMMAND: grasp the carrot at [300, 1]"),
        answer("COMMAND: move left"),
    ]
    first = client.ask_command(messages(), parse, fallback=TASK, image=image(48, 64))
    assert first.command == "grasp the carrot at [64, 192]" and isinstance(
        parse(first.command), Point
    )
    second = client.ask_command(messages(), parse, fallback=first.command, image=image(48, 64))
    assert second.command == "move left"
    assert "x = 300 is outside 0..64, the range of pixels points" in second.errors[0]


# -- point conventions ---------------------------------------------------------------------


def test_conventions_and_images_come_from_the_environment(monkeypatch):
    monkeypatch.setenv("STEERLAB_VLM_POINTS", "gemini")
    monkeypatch.setenv("STEERLAB_VLM_IMAGES", "0")
    client = VLMClient("http://127.0.0.1:9/v1", "m")
    assert client.points == "gemini" and client.images is False
    assert "points='gemini', images=False" in repr(client)
    assert VLMClient("http://127.0.0.1:9/v1", "m", points="qwen3", images=True).images is True
    monkeypatch.setenv("STEERLAB_VLM_POINTS", "qwen9")
    with pytest.raises(ValueError, match="unknown point convention 'qwen9'.*steerlab, molmoact"):
        VLMClient("http://127.0.0.1:9/v1", "m")
    monkeypatch.delenv("STEERLAB_VLM_POINTS")
    monkeypatch.setenv("STEERLAB_VLM_IMAGES", "maybe")
    with pytest.raises(ValueError, match="STEERLAB_VLM_IMAGES must be 1 or 0"):
        VLMClient("http://127.0.0.1:9/v1", "m")


def test_answers_are_read_in_the_models_convention(server):
    client = VLMClient(server.url, "m", KEY, timeout=2.0, points="gemini")
    server.script = [
        answer("COMMAND: grasp the carrot at [250, 1200]"),  # out of range: asked again
        answer("COMMAND: grasp the carrot at [250, 500]"),  # [y, x] in 0..1000
    ]
    result = client.ask_command(messages(), accept, fallback=TASK)
    assert result.command == "grasp the carrot at [128, 64]" and not result.fallback_used
    assert "x = 1200 is outside 0..1000" in result.errors[0] and client.stats.bad_answers == 1
    correction = server.requests[1]["body"]["messages"][-1]["content"]
    assert "x = 1200 is outside 0..1000, the range of gemini points" in correction


def test_a_pointing_query_asks_and_reads_the_models_convention(server):
    client = VLMClient(server.url, "m", KEY, timeout=2.0, points="paligemma")
    server.script = [answer("COMMAND: grasp <the carrot>"), answer("<loc0512><loc0256>")]
    result = client.ask_command(messages(), accept, fallback=TASK, image=image(48, 64))
    assert result.command == "grasp [64, 128]"
    pointing = server.requests[1]["body"]["messages"][0]["content"][0]["text"]
    assert "<locYYYY><locXXXX>" in pointing and pointing.endswith("<loc0342><loc0482>\n")


# -- servers that cannot take images ---------------------------------------------------------

LLAMA_CPP_PYTHON = {"error": {"message": 'can only concatenate str (not "list") to str'}}
VLLM = {"object": "error", "message": "opt-125m is not a multimodal model None", "code": 400}


def text_messages(images):
    if images:
        return messages()
    return [{"role": "system", "content": "plan"}, {"role": "user", "content": "the carrot"}]


@pytest.mark.parametrize(
    "refusal",
    [
        Reply(LLAMA_CPP_PYTHON, 500),
        Reply({"error": {"message": "image input is not supported - hint: mmproj"}}, 500),
        Reply(VLLM, 400),
    ],
    ids=["llama-cpp-python", "llama.cpp", "vllm"],
)
def test_a_server_refusing_images_makes_the_client_text_only(server, client, caplog, refusal):
    server.script = [refusal, answer("COMMAND: move left"), answer("COMMAND: move up")]
    with caplog.at_level(logging.WARNING, logger="steerlab.vlm"):
        first = client.ask_command(text_messages, accept, fallback=TASK)
        second = client.ask_command(text_messages, accept, fallback=TASK)
    assert (first.command, second.command) == ("move left", "move up")
    assert not first.fallback_used and "HTTP" in first.errors[0]
    assert [type(r["body"]["messages"][1]["content"]) for r in server.requests] == [
        list,
        str,
        str,
    ]
    assert client.images is False and client.stats.images_refused == 1
    assert client.stats.retries == 0 and client.stats.fallbacks == 0
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "continuing text-only" in warnings[0]
    assert "STEERLAB_VLM_IMAGES=0" in warnings[0]


def test_a_refusal_of_fixed_messages_falls_back_and_is_not_retried(server, client):
    server.script = [Reply(LLAMA_CPP_PYTHON, 500)]
    with pytest.raises(VLMImagesRefused, match="HTTP 500 .*can only concatenate"):
        client.complete(messages())
    assert client.stats.requests == 1 and client.stats.retries == 0
    server.script = [Reply(LLAMA_CPP_PYTHON, 500)]
    result = client.ask_command(messages(), accept, fallback=TASK)
    assert result.fallback_used and client.images is False and client.stats.images_refused == 1


@pytest.mark.parametrize(
    "request_messages, reply",
    [
        (text_messages(False), Reply(LLAMA_CPP_PYTHON, 500)),  # no image parts were sent
        (messages(), Reply({"error": {"message": "out of memory"}}, 500)),  # another failure
    ],
    ids=["text request", "other error"],
)
def test_other_errors_are_not_taken_for_refused_images(server, client, request_messages, reply):
    server.script = [reply, answer("COMMAND: move left")]
    assert client.complete(request_messages) == "COMMAND: move left"
    assert client.stats.retries == 1 and client.images is True
    assert client.stats.images_refused == 0


def test_text_only_placeholders_are_resolved_by_the_callers_pointer(server):
    client = VLMClient(server.url, "m", KEY, timeout=2.0, images=False)
    server.script = [answer("COMMAND: grasp the carrot at <the carrot>"), answer("COMMAND: x")]
    seen = []

    def pointer(description):
        seen.append(description)
        return (10, 20)

    result = client.ask_command(text_messages, accept, TASK, image=image(), point=pointer)
    assert result.command == "grasp the carrot at [10, 20]" and seen == ["the carrot"]
    assert len(server.requests) == 1  # no pointing query: the client sends no images
    server.script = [answer("COMMAND: grasp <the carrot>"), answer("COMMAND: move left")]
    result = client.ask_command(text_messages, accept, fallback=TASK)
    assert result.command == "move left" and "<the carrot> cannot be resolved" in result.errors[0]
