"""The VLM path attacked: redirects that would carry the API key to another origin, and servers
that answer 500s, garbage or nothing, against the client, an episode, the experiment and the CLI.

Every server here is a real HTTP server on 127.0.0.1 (an ephemeral port) in a thread.
"""

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from test_control_runner import ckpt  # noqa: F401  (a tiny untrained policy)

from steerlab import cli
from steerlab.conventions import SEEDS
from steerlab.incontext import (
    RubricSpec,
    VLMClient,
    VLMRunError,
    VLMTransportError,
    format_vlm,
    run_rubric_episode,
    summarize_rubrics,
)

KEY = "sk-faults-5ecret-NEVER-ELSEWHERE-9876"
GOOD = {"choices": [{"message": {"role": "assistant", "content": "COMMAND: move left"}}]}


class Loopback:
    """A ThreadingHTTPServer on 127.0.0.1 that records every request (any method) and answers
    each with ``respond(n) -> (status, headers, body, delay_s)``, ``n`` counting from 0."""

    def __init__(self, respond):
        self.requests: list[dict] = []
        self.stop = threading.Event()
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def handle_any(self):
                length = int(self.headers.get("Content-Length", 0) or 0)
                body = self.rfile.read(length) if length else b""
                n = len(owner.requests)
                owner.requests.append(
                    {"method": self.command, "path": self.path, "headers": dict(self.headers)}
                )
                status, headers, reply, delay = respond(n)
                if delay and owner.stop.wait(delay):
                    return
                reply = reply if isinstance(reply, bytes) else json.dumps(reply).encode()
                try:
                    self.send_response(status)
                    for k, v in headers.items():
                        self.send_header(k, v)
                    self.send_header("Content-Length", str(len(reply)))
                    self.end_headers()
                    self.wfile.write(reply)
                except (BrokenPipeError, ConnectionResetError):  # the client timed out
                    pass
                del body

            do_GET = do_POST = do_PUT = do_HEAD = handle_any

            def log_message(self, *args):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.origin = f"http://127.0.0.1:{self.port}"
        self.url = self.origin + "/v1"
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
def servers():
    made = []

    def make(respond):
        made.append(Loopback(respond))
        return made[-1]

    yield make
    for s in made:
        s.close()


def messages():
    return [{"role": "user", "content": "where next?"}]


def client_for(url, **kwargs):
    return VLMClient(url, "m", KEY, **{"timeout": 2.0, "sleep": lambda s: None, **kwargs})


# ---------------------------------------------------------------- 1. redirects


@pytest.mark.parametrize("code", [301, 302, 303, 307, 308])
@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_a_redirect_to_another_origin_is_refused_and_the_key_stays_home(servers, code, host):
    second = servers(lambda n: (200, {}, GOOD, 0))
    target = f"http://{host}:{second.port}/v1/chat/completions"
    first = servers(lambda n: (code, {"Location": target}, b"moved", 0))
    client = client_for(first.url, max_retries=2)
    with pytest.raises(VLMTransportError) as caught:
        client.complete(messages())
    message = str(caught.value)
    assert f"HTTP {code}" in message and "another origin" in message
    assert f"http://{host}:{second.port}" in message and first.origin + ":" not in message
    assert f"(configured: {first.origin})" in message and KEY not in message
    assert second.requests == []  # neither the key nor the prompt ever reached it
    assert len(first.requests) == 1 and client.stats.http_errors == 1  # refused, not retried
    assert first.requests[0]["headers"]["Authorization"] == f"Bearer {KEY}"
    ask = client.ask_command(messages(), validate=lambda c: None, fallback="move right")
    assert ask.fallback_used and ask.command == "move right" and second.requests == []


def test_a_redirect_to_another_scheme_on_the_same_host_is_another_origin(servers):
    first = servers(lambda n: (308, {"Location": "https://127.0.0.1/v1/chat/completions"}, b"", 0))
    with pytest.raises(VLMTransportError, match=r"another origin, https://127\.0\.0\.1:443"):
        client_for(first.url).complete(messages())


@pytest.mark.parametrize("code", [301, 302, 303, 307, 308])
def test_a_same_origin_redirect_is_not_followed_either(servers, code):
    first = servers(lambda n: (code, {"Location": "/v2/chat/completions"}, b"", 0))
    client = client_for(first.url)
    with pytest.raises(VLMTransportError) as caught:
        client.complete(messages())
    assert f"redirect to {first.origin}/v2/chat/completions; refused" in str(caught.value)
    assert caught.value.status == code and [r["path"] for r in first.requests] == [
        "/v1/chat/completions"
    ]


def test_a_redirect_without_a_location_is_refused(servers):
    first = servers(lambda n: (302, {}, b"", 0))
    with pytest.raises(VLMTransportError, match="without a Location"):
        client_for(first.url).complete(messages())


# ---------------------------------------------------------------- 2. fallbacks are visible


class StillPolicy:
    def act(self, image, command, state):
        return np.array([0, 0, 0, 0, 0, 0, 1.0])


#: server behaviours: (status, headers, body, delay) for every request
FAILING = {
    "http500": (lambda n: (500, {}, {"error": {"message": "boom"}}, 0), "HTTP 500"),
    "garbage": (lambda n: (200, {}, b"<html>not json</html>", 0), "not JSON"),
    "timeout": (lambda n: (200, {}, GOOD, 1.0), "timed out after 0.2 s"),
}
#: what one query costs each behaviour with STEERLAB_VLM_MAX_RETRIES=1: its stats
PER_QUERY = {
    "http500": {"requests": 2, "retries": 1, "http_errors": 2},
    "garbage": {"requests": 2, "bad_bodies": 2},  # a bad body is asked again once
    "timeout": {"requests": 2, "retries": 1, "timeouts": 2},
}
SPEC = RubricSpec("spatial", 0, 20_000)


@pytest.fixture
def vlm_env(monkeypatch):
    """Point the environment's VLM settings at ``url``: short timeout, one retry."""

    def point(url):
        monkeypatch.setenv("STEERLAB_VLM_BASE_URL", url)
        monkeypatch.setenv("STEERLAB_VLM_MODEL", "test-vlm")
        monkeypatch.setenv("STEERLAB_VLM_API_KEY", KEY)
        monkeypatch.setenv("STEERLAB_VLM_TIMEOUT", "0.2")
        monkeypatch.setenv("STEERLAB_VLM_MAX_RETRIES", "1")

    return point


def episode(**controller):
    controller = {"policy": "unused.pt", "high_level": "incontext:vlm", "queries": 2, **controller}
    return run_rubric_episode(SPEC, controller, policy=StillPolicy())


@pytest.mark.parametrize("mode", sorted(FAILING))
def test_an_episode_the_vlm_never_answered_is_a_clear_error(servers, vlm_env, mode):
    respond, why = FAILING[mode]
    vlm_env(servers(respond).url)
    with pytest.raises(VLMRunError) as caught:
        episode()
    message = str(caught.value)
    assert "incontext:vlm on spatial/0 seed 20000: all 2 queries fell back" in message
    assert why in message and "--allow-fallback" in message and KEY not in message


@pytest.mark.parametrize("mode", sorted(FAILING))
def test_allowed_fallbacks_are_counted_marked_and_warned_about(servers, vlm_env, mode):
    respond, why = FAILING[mode]
    server = servers(respond)
    vlm_env(server.url)
    t0 = time.perf_counter()
    row = episode(allow_fallback=True)
    assert time.perf_counter() - t0 < 30
    counts = {k: 2 * v for k, v in PER_QUERY[mode].items()}
    stats = row["high_level_stats"]
    assert stats == {
        "queries": 2,
        "requests": 0,
        "retries": 0,
        "timeouts": 0,
        "connection_errors": 0,
        "http_errors": 0,
        "bad_bodies": 0,
        "bad_answers": 0,
        "fallbacks": 2,
        "images_refused": 0,
        **counts,
    }
    assert len(server.requests) == stats["requests"]
    assert [t["fallback"] for t in row["timeline"]] == [True, True]
    assert all(t["valid"] and why in t["error"] for t in row["timeline"])
    assert [t["command"] for t in row["timeline"]] == [row["instruction"]] * 2
    assert row["refused"] == 0 and json.loads(json.dumps(row)) == row
    vlm = summarize_rubrics([row])["vlm"]
    assert vlm["fallback_rate"] == 100.0 and vlm["dead_episodes"] == 1
    assert vlm["requests"] == stats["requests"] and vlm["fallbacks"] == 2
    assert vlm["images_refused"] == stats["images_refused"]
    assert vlm["unusable_answers"] == stats["bad_bodies"] + stats["bad_answers"]
    assert "1 of 1 episodes got no usable command from the VLM" in vlm["warning"]
    text = format_vlm({"vlm": {"vlm": vlm}})
    assert "vlm: fallback rate 100.0 % (2 of 2 queries fell back)" in text
    assert "\nWARNING vlm: 1 of 1 episodes" in text


def test_some_fallbacks_are_scored_and_their_rate_reported(servers, vlm_env):
    """The first query's requests fail, the second's succeed: a score, marked, with its rate."""
    vlm_env(servers(lambda n: (503, {}, b"busy", 0) if n < 2 else (200, {}, GOOD, 0)).url)
    row = episode()
    assert [t["fallback"] for t in row["timeline"]] == [True, False]
    assert "HTTP 503" in row["timeline"][0]["error"] and row["timeline"][1]["error"] == ""
    assert row["timeline"][1]["command"] == "move left"
    stats = row["high_level_stats"]
    assert (stats["requests"], stats["http_errors"], stats["fallbacks"]) == (3, 2, 1)
    vlm = summarize_rubrics([row])["vlm"]
    assert vlm["fallback_rate"] == 50.0 and vlm["dead_episodes"] == 0 and "warning" not in vlm
    assert "fallback rate 50.0 % (1 of 2 queries fell back)" in format_vlm({"vlm": {"vlm": vlm}})


def test_offline_planners_have_no_vlm_summary():
    row = run_rubric_episode(
        SPEC,
        {"policy": "unused.pt", "high_level": "incontext:offline", "queries": 1},
        policy=StillPolicy(),
    )
    # the tiny VLM's perception counts, never a VLM client's summary
    assert set(row["high_level_stats"]) == {"vlm_questions", "vlm_unparsed"}
    assert row["timeline"][0]["fallback"] is False
    assert "vlm" not in summarize_rubrics([row]) and format_vlm({"full": {}}) == ""


# ---------------------------------------------------------------- 2. ... through the CLI


def eval_vlm(tmp_path, ckpt, *extra):  # noqa: F811
    return cli.main(
        [
            "eval",
            "--suite",
            "incontext",
            "--planner",
            "vlm",
            "--task",
            "spatial",
            "--queries",
            "1",
            "--episodes",
            "1",
            "--workers",
            "1",
            "--policy",
            str(ckpt),
            "--baseline",
            str(ckpt),
            "--out",
            str(tmp_path / "ic.json"),
            *extra,
        ]
    )


def test_the_cli_stops_a_run_the_vlm_never_answered(servers, vlm_env, tmp_path, capsys, ckpt):  # noqa: F811
    vlm_env(servers(FAILING["http500"][0]).url)
    assert eval_vlm(tmp_path, ckpt) == 2
    err = capsys.readouterr().err
    first = SEEDS["rubric_report"].start  # steerlab eval reports on the report range by default
    assert f"steerlab eval: error: incontext:vlm on spatial/0 seed {first}" in err
    assert "all 1 queries fell back" in err and "HTTP 500" in err and "Traceback" not in err
    assert not (tmp_path / "ic.json").exists()  # no score file
    jsonl = tmp_path / "incontext.jsonl"
    assert not jsonl.exists() or jsonl.read_text() == ""  # no row kept: a rerun runs it again


def test_allow_fallback_lets_it_through_with_a_loud_warning(
    servers,
    vlm_env,
    tmp_path,
    capsys,
    ckpt,  # noqa: F811
):
    vlm_env(servers(FAILING["garbage"][0]).url)
    assert eval_vlm(tmp_path, ckpt, "--allow-fallback") == 0
    out, err = capsys.readouterr()
    table = out.index("aggregate")
    assert out.index("vlm: fallback rate 100.0 % (1 of 1 queries fell back)") > table
    assert "WARNING vlm: 1 of 1 episodes got no usable command from the VLM" in out
    assert "steerlab eval: WARNING: vlm: 1 of 1 episodes" in err
    doc = json.loads((tmp_path / "ic.json").read_text())
    assert doc["warnings"] and doc["summaries"]["vlm"]["vlm"]["fallback_rate"] == 100.0
    assert doc["summaries"]["vlm"]["controller"]["allow_fallback"] is True
    (row,) = [json.loads(line) for line in (tmp_path / "incontext.jsonl").read_text().splitlines()]
    assert row["timeline"][0]["fallback"] and row["high_level_stats"]["bad_bodies"] == 2
    assert eval_vlm(tmp_path, ckpt, "--allow-fallback", "--json") == 0  # resumed: same warning
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["vlm"]["vlm"]["fallback_rate"] == 100.0 and len(summary["warnings"]) == 1


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--suite", "incontext", "--planner", "saycan"], "--allow-fallback is for --planner vlm"),
        (["--suite", "oracle"], "--allow-fallback is for --suite incontext"),
    ],
)
def test_allow_fallback_is_for_the_vlm_planner_only(capsys, tmp_path, argv, message):
    assert cli.main(["eval", *argv, "--allow-fallback", "--out", str(tmp_path / "x.json")]) == 2
    assert message in capsys.readouterr().err
