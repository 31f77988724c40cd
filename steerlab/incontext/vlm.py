"""A client for any OpenAI-compatible chat-completions endpoint, hardened for control loops.

Works with local servers (ollama, vLLM, llama.cpp) and hosted APIs, with the standard
library only. `VLMClient.complete` sends one request, retrying with exponential
backoff (seeded jitter, ``Retry-After`` honoured) on HTTP 429/5xx, connection errors
and timeouts. `VLMClient.ask_command` is what a control loop calls: it never raises on
network trouble or bad answers; it asks again once, then falls back to the last valid
command, and counts every mishap in `VLMStats`. Points in answers are read in the
model's convention (`steerlab.incontext.points`, ``STEERLAB_VLM_POINTS``). A server whose
model or chat template cannot take image parts (an error status whose body says so) makes
the client text-only from then on, once, with a WARNING and a count (``images_refused``);
``STEERLAB_VLM_IMAGES=0`` starts it text-only. The API key is kept out of every
message, log line and ``repr``, and is sent to the configured origin only: the client
follows no redirect (3xx), same origin or not, so the key and the prompt never reach a
host the user did not name. A redirect is a `VLMTransportError` that names where it
pointed (and both origins when it leaves the configured one); it is not retried.

Taught in notebook 06_in_context_steering.
"""

from __future__ import annotations

import email.utils
import http.client
import json
import logging
import os
import re
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from steerlab.commands.placeholders import fill_placeholders, find_placeholders
from steerlab.incontext.points import POINT_CONVENTIONS, PointConvention, point_convention
from steerlab.incontext.prompts import (
    VLMAnswerError,
    build_pointing_prompt,
    parse_final_command,
    parse_point,
)

logger = logging.getLogger("steerlab.vlm")

RETRY_STATUS = frozenset({429, 500, 502, 503, 504})
#: what servers answer (with an error status) when the model or its chat template cannot
#: take image parts: a Jinja template joining strings (llama-cpp-python), llama.cpp's
#: server without a projector (older and current wording), vLLM serving a text model,
#: llamafile
IMAGE_REFUSAL = re.compile(
    r'can only concatenate str \(not "list"\) to str'
    r"|image input is not supported"
    r'|unsupported content part type: "?image_url'
    r"|is not a multimodal model"
    r"|not compiled for multimodal",
    re.IGNORECASE,
)
CORRECTION = (
    "Your previous answer could not be used: {reason}. Answer again; end with exactly one "
    "final line of the form COMMAND: <command>."
)


class VLMError(RuntimeError):
    """A request to the VLM failed; the message never contains the API key."""


class VLMTransportError(VLMError):
    """No usable HTTP response: no connection, a timeout, an error status (retried), a redirect."""

    def __init__(self, message: str, status: int | None = None, retry_after: float | None = None):
        super().__init__(message)
        self.status = status  # the HTTP status, None when no response came
        self.retry_after = retry_after  # seconds the server asked to wait, if it said


class VLMImagesRefused(VLMTransportError):
    """The server refused a request because it carried image parts; not retried."""


class VLMResponseError(VLMError):
    """The server answered 200 but the body is not a chat completion with text content."""


class VLMRunError(VLMError):
    """A VLM-driven episode got no usable command from the VLM at all: its score would be the
    fallback's, not the VLM's (see ``allow_fallback`` of `run_rubric_episode`)."""


@dataclass
class VLMStats:
    """Counts of what happened on a client since it was made (or since `VLMStats.reset`)."""

    requests: int = 0  # HTTP requests sent, retries included
    retries: int = 0  # requests repeated after a retryable failure
    timeouts: int = 0  # requests that timed out
    connection_errors: int = 0  # requests that failed to connect or lost the connection
    http_errors: int = 0  # responses with a non-2xx status (redirects included)
    bad_bodies: int = 0  # 2xx responses that were not a usable chat completion
    bad_answers: int = 0  # answers without a valid command or point
    fallbacks: int = 0  # ask_command calls that returned the fallback command
    images_refused: int = 0  # requests refused for their image parts (then text-only)

    def reset(self) -> None:
        for name in self.__dataclass_fields__:
            setattr(self, name, 0)


@dataclass(frozen=True)
class AskResult:
    """The outcome of `VLMClient.ask_command`: the command to run and how it was obtained."""

    command: str
    raw_answer: str  # the last answer text received ("" if none)
    fallback_used: bool
    errors: list[str] = field(default_factory=list)  # one line per failed try, oldest first


class _Secret:
    """Holds the API key; its repr and str never show it."""

    __slots__ = ("value",)

    def __init__(self, value: str):
        self.value = value

    def __repr__(self) -> str:
        return "<hidden>"

    __str__ = __repr__


class _RefuseRedirects(urllib.request.HTTPRedirectHandler):
    """Follows no redirect: urllib then raises the 3xx as an `urllib.error.HTTPError`."""

    def redirect_request(self, req, fp, code, msg, headers, newurl):
        return None


def _origin(url: str) -> str:
    """``scheme://host:port`` of ``url``, the port spelled out (80 for http, 443 for https)."""
    parts = urllib.parse.urlsplit(url)
    try:
        port = parts.port
    except ValueError:  # a port that is not a number
        port = None
    port = port or {"http": 80, "https": 443}.get(parts.scheme.lower())
    host = (parts.hostname or "").lower()
    host = f"[{host}]" if ":" in host else host
    return f"{parts.scheme.lower()}://{host}:{port}"


def _env(*names: str) -> str | None:
    for name in names:
        value = os.environ.get(name, "").strip()
        if value:
            return value
    return None


def _env_flag(name: str, default: bool) -> bool:
    """``os.environ[name]`` as a yes/no (1/0, true/false, yes/no, on/off); else refused."""
    value = _env(name)
    if value is None:
        return default
    flags = {"1": True, "true": True, "yes": True, "on": True}
    flags |= {"0": False, "false": False, "no": False, "off": False}
    if value.lower() not in flags:
        raise ValueError(f"VLMClient: {name} must be 1 or 0 (true/false, yes/no), got {value!r}")
    return flags[value.lower()]


def _env_number(name: str, kind: type, default):
    """``kind(os.environ[name])``, ``default`` when unset; a value not a number is refused."""
    value = _env(name)
    if value is None:
        return default
    try:
        return kind(value)
    except ValueError:
        raise ValueError(
            f"VLMClient: {name} must be {'an integer' if kind is int else 'a number'}, "
            f"got {value!r}"
        ) from None


class VLMClient:
    """Chat completions against ``base_url`` (e.g. ``http://localhost:11434/v1`` for ollama).

    Arguments left as ``None`` come from the environment: ``STEERLAB_VLM_BASE_URL``
    (else ``OPENAI_BASE_URL``), ``STEERLAB_VLM_MODEL``, ``STEERLAB_VLM_API_KEY`` (else
    ``OPENAI_API_KEY``; none is fine for local servers, and ``api_key=""`` sends none
    whatever the environment says), ``STEERLAB_VLM_TIMEOUT`` (s, default 60),
    ``STEERLAB_VLM_MAX_RETRIES`` (default 3), ``STEERLAB_VLM_POINTS`` (``points``: the
    model's point convention, one of `steerlab.incontext.points.POINT_CONVENTIONS`, default
    ``steerlab``) and ``STEERLAB_VLM_IMAGES`` (``images``: 0 for a text-only server; default
    1). ``timeout`` (s) applies to the connection and to each read. A failed request is
    retried up to ``max_retries`` times, waiting ``min(max_backoff, backoff * 2**i)``
    scaled by a jitter factor in [0.5, 1) drawn from ``seed``'s generator, or the server's
    ``Retry-After`` capped at ``max_retry_after``. ``sleep`` is injectable for tests.
    ``extra_body`` is merged into every request body (e.g. ``{"max_tokens": 512}``).
    """

    def __init__(
        self,
        base_url: str | None = None,
        model: str | None = None,
        api_key: str | None = None,
        *,
        timeout: float | None = None,
        max_retries: int | None = None,
        backoff: float = 1.0,
        max_backoff: float = 30.0,
        max_retry_after: float = 60.0,
        temperature: float = 0.0,
        extra_body: dict | None = None,
        points: str | None = None,
        images: bool | None = None,
        seed: int | np.random.Generator = 0,
        sleep: Callable[[float], None] = time.sleep,
    ):
        base_url = base_url or _env("STEERLAB_VLM_BASE_URL", "OPENAI_BASE_URL")
        model = model or _env("STEERLAB_VLM_MODEL")
        key = api_key if api_key is not None else _env("STEERLAB_VLM_API_KEY", "OPENAI_API_KEY")
        if not base_url:
            raise ValueError("VLMClient: no base URL; pass base_url= or set STEERLAB_VLM_BASE_URL")
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(
                f"VLMClient: base_url must start with http:// or https://, got {base_url!r}"
            )
        if not model:
            raise ValueError("VLMClient: no model; pass model= or set STEERLAB_VLM_MODEL")
        if timeout is None:
            timeout = _env_number("STEERLAB_VLM_TIMEOUT", float, 60.0)
        if max_retries is None:
            max_retries = _env_number("STEERLAB_VLM_MAX_RETRIES", int, 3)
        points = points or _env("STEERLAB_VLM_POINTS") or "steerlab"
        if points not in POINT_CONVENTIONS:
            raise ValueError(
                f"VLMClient: unknown point convention {points!r} (STEERLAB_VLM_POINTS); "
                f"the conventions are {', '.join(POINT_CONVENTIONS)}"
            )
        if images is None:
            images = _env_flag("STEERLAB_VLM_IMAGES", True)
        for name, value in (
            ("timeout", timeout),
            ("backoff", backoff),
            ("max_backoff", max_backoff),
            ("max_retry_after", max_retry_after),
        ):
            if not value > 0:
                raise ValueError(f"VLMClient: {name} must be > 0 seconds, got {value!r}")
        if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"VLMClient: max_retries must be an integer >= 0, got {max_retries!r}")
        base = base_url.rstrip("/")
        self.url = base if base.endswith("/chat/completions") else base + "/chat/completions"
        self.model = model
        self._key = _Secret(key) if key else None
        self.timeout = float(timeout)
        self.max_retries = max_retries
        self.backoff = float(backoff)
        self.max_backoff = float(max_backoff)
        self.max_retry_after = float(max_retry_after)
        self.temperature = temperature
        self.extra_body = dict(extra_body or {})
        self.points = points
        self.images = bool(images)  # False: text-only (configured, or the server refused images)
        self.stats = VLMStats()
        self._opener = urllib.request.build_opener(_RefuseRedirects)
        self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._sleep = sleep

    def __repr__(self) -> str:
        key = "set" if self._key else "none"
        return (
            f"VLMClient(url={self.url!r}, model={self.model!r}, api_key={key}, "
            f"points={self.points!r}, images={self.images})"
        )

    def convention(self, image: np.ndarray | None = None) -> PointConvention:
        """The model's point convention for ``image`` (its size matters to pixel conventions)."""
        if image is None:
            return point_convention(self.points)
        return point_convention(self.points, int(image.shape[1]), int(image.shape[0]))

    # -- one chat completion -------------------------------------------------------------

    def complete(self, messages: list[dict]) -> str:
        """The text of the first choice for ``messages`` (OpenAI chat format).

        Raises `VLMTransportError` when no 2xx response came (after retries) and
        `VLMResponseError` when the body is not a chat completion with text content.
        """
        if (
            not isinstance(messages, list)
            or not messages
            or not all(isinstance(m, dict) for m in messages)
        ):
            raise ValueError("VLMClient.complete: messages must be a non-empty list of dicts")
        body = {
            "model": self.model,
            "messages": messages,
            "temperature": self.temperature,
            "stream": False,
            **self.extra_body,
        }
        try:
            data = json.dumps(body).encode("utf-8")
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"VLMClient.complete: messages are not JSON-serialisable: {exc}"
            ) from None
        parts = any(isinstance(m.get("content"), list) for m in messages)
        raw = self._post_with_retries(data, parts)
        return self._content(raw)

    def _post_with_retries(self, data: bytes, parts: bool) -> bytes:
        attempt = 0
        while True:
            try:
                return self._post(data, parts)
            except VLMTransportError as exc:
                retryable = not isinstance(exc, VLMImagesRefused) and (
                    exc.status is None or exc.status in RETRY_STATUS
                )
                if not retryable or attempt == self.max_retries:
                    raise
                delay = exc.retry_after
                if delay is None:
                    delay = min(self.max_backoff, self.backoff * 2**attempt) * (
                        0.5 + 0.5 * self._rng.random()
                    )
                attempt += 1
                self.stats.retries += 1
                logger.info("%s; retry %d of %d in %.2f s", exc, attempt, self.max_retries, delay)
                self._sleep(delay)

    def _post(self, data: bytes, parts: bool) -> bytes:
        """One POST; raises `VLMTransportError` (with ``status`` and maybe ``retry_after``), or
        `VLMImagesRefused` when a request with content ``parts`` was refused for its images."""
        headers = {
            "Content-Type": "application/json",
            "Accept": "application/json",
            "User-Agent": "steerlab-vlm/0.1",
        }
        if self._key:
            headers["Authorization"] = "Bearer " + self._key.value
        request = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
        self.stats.requests += 1
        try:
            with self._opener.open(request, timeout=self.timeout) as response:
                return response.read()
        except urllib.error.HTTPError as exc:
            self.stats.http_errors += 1
            try:
                if 300 <= exc.code < 400:
                    raise self._redirect_error(exc.code, exc.headers.get("Location")) from None
                detail = self._redact(_error_detail(exc))
                wait = self._retry_after(exc.headers.get("Retry-After"))
            finally:
                exc.close()
            message = f"HTTP {exc.code} from {self.url}: {detail[:200]}"
            if parts and exc.code >= 400 and IMAGE_REFUSAL.search(detail):
                raise VLMImagesRefused(message, exc.code) from None
            raise VLMTransportError(message, exc.code, wait) from None
        except TimeoutError:
            self.stats.timeouts += 1
            raise VLMTransportError(
                f"timed out after {self.timeout:g} s waiting for {self.url}"
            ) from None
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, TimeoutError):
                self.stats.timeouts += 1
                raise VLMTransportError(
                    f"timed out after {self.timeout:g} s connecting to {self.url}"
                ) from None
            self.stats.connection_errors += 1
            raise VLMTransportError(
                f"cannot reach {self.url}: {self._redact(str(exc.reason))}"
            ) from None
        except (http.client.HTTPException, OSError) as exc:  # resets, broken reads, TLS
            self.stats.connection_errors += 1
            raise VLMTransportError(
                f"connection to {self.url} failed: {type(exc).__name__}: {self._redact(str(exc))}"
            ) from None

    def _redirect_error(self, code: int, location: str | None) -> VLMTransportError:
        """The refusal of a redirect to ``location``: never followed, never retried."""
        if not location:
            return VLMTransportError(
                f"HTTP {code} from {self.url}: a redirect without a Location; refused", code
            )
        target = self._redact(urllib.parse.urljoin(self.url, location))
        here, there = _origin(self.url), _origin(target)
        if there != here:
            return VLMTransportError(
                f"HTTP {code} from {self.url}: redirect to another origin, {there} (configured: "
                f"{here}); refused, the API key and prompts go to {here} only",
                code,
            )
        return VLMTransportError(
            f"HTTP {code} from {self.url}: redirect to {target}; refused (the client follows "
            "no redirects): set the base URL to the address the server wants",
            code,
        )

    def _retry_after(self, value: str | None) -> float | None:
        """Seconds from a ``Retry-After`` header (seconds or HTTP date), in [0, max_retry_after]."""
        if not value:
            return None
        try:
            seconds = float(value)
        except ValueError:
            try:
                when = email.utils.parsedate_to_datetime(value)
            except (TypeError, ValueError):
                return None
            seconds = when.timestamp() - time.time()
        if seconds != seconds:  # NaN
            return None
        return min(self.max_retry_after, max(0.0, seconds))

    def _content(self, raw: bytes) -> str:
        """``choices[0].message.content`` of a response body, as text."""

        def bad(why: str) -> VLMResponseError:
            self.stats.bad_bodies += 1
            snippet = self._redact(raw[:200].decode("utf-8", "replace"))
            return VLMResponseError(
                f"unusable response from {self.url}: {why}; body starts {snippet!r}"
            )

        try:
            body = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise bad("not JSON") from None
        if not isinstance(body, dict):
            raise bad("not a JSON object")
        choices = body.get("choices")
        if not isinstance(choices, list) or not choices:
            raise bad("no choices")
        message = choices[0].get("message") if isinstance(choices[0], dict) else None
        content = message.get("content") if isinstance(message, dict) else None
        if isinstance(content, list):  # some servers return content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str) or not content.strip():
            raise bad("no message.content text")
        return self._redact(content)

    def _redact(self, text: str) -> str:
        return text.replace(self._key.value, "<hidden>") if self._key else text

    # -- what a control loop calls -------------------------------------------------------

    def point(self, description: str, image: np.ndarray) -> tuple[int, int]:
        """Where ``description`` is in ``image``, as ``(x, y)`` in 0..255 (the pointing query).

        Raises `VLMError` or `VLMAnswerError`; `ask_command` catches both.
        """
        points = self.convention(image)
        return parse_point(self.complete(build_pointing_prompt(description, image, points)), points)

    def resolve_placeholders(
        self,
        command: str,
        image: np.ndarray | None = None,
        point: Callable[[str], tuple[int, int]] | None = None,
    ) -> str:
        """``command`` with each ``<description>`` replaced by a point: a pointing query on
        ``image`` while the client sends images, else ``point(description)`` (e.g. the offline
        scene's); with neither, a placeholder is a `VLMAnswerError`."""
        found = []
        for description in find_placeholders(command):
            if self.images and image is not None:
                try:
                    found.append(self.point(description, image))
                    continue
                except VLMImagesRefused as exc:
                    self._go_text_only(exc)
            if point is None:
                raise VLMAnswerError(
                    f"the placeholder <{description}> cannot be resolved: nothing can point "
                    "here; write the point itself"
                )
            found.append(point(description))
        return fill_placeholders(command, found) if found else command

    def _go_text_only(self, exc: VLMImagesRefused) -> None:
        """Stop sending images after the server refused them: counted, and said once."""
        self.images = False
        self.stats.images_refused += 1
        logger.warning(
            "%s: the server cannot take images; continuing text-only (the scene goes as text: "
            "object names and points). Set STEERLAB_VLM_IMAGES=0 to start text-only.",
            exc,
        )

    def ask_command(
        self,
        messages: list[dict] | Callable[[bool], list[dict]],
        validate: Callable[[str], object],
        fallback: str,
        image: np.ndarray | None = None,
        point: Callable[[str], tuple[int, int]] | None = None,
    ) -> AskResult:
        """The next steering command for ``messages`` (`build_prompt`); never raises on VLM trouble.

        ``messages`` may be a function of ``images`` (whether to send image parts): then a
        server that refuses images makes the client text-only and the same try goes again
        as text. The final ``COMMAND:`` line is taken and its points read in the model's
        convention (for ``image``'s size); its ``<description>`` placeholders are resolved
        (`resolve_placeholders`, with ``image`` and ``point``); then ``validate(command)``
        must not raise. A failed try (bad body, no command line, bad point, placeholder or
        validation failure) is asked again once, with a correction message when there was an
        answer. Transport failures (already retried in `complete`) and a second failure
        return ``fallback``, the caller's last valid command, logged at WARNING.
        """
        if not isinstance(fallback, str) or not fallback.strip():
            raise ValueError(f"ask_command: fallback must be a non-empty command, got {fallback!r}")
        points = self.convention(image)
        build = messages if callable(messages) else None
        conversation = list(build(self.images) if build else messages)
        errors: list[str] = []
        raw = ""
        attempt = 0
        while attempt < 2:
            attempt += 1
            try:
                answer = self.complete(conversation)
            except VLMImagesRefused as exc:
                errors.append(str(exc))
                if self.images:
                    self._go_text_only(exc)
                    if build is not None:  # the same try again, as text
                        conversation, attempt = list(build(False)), attempt - 1
                        continue
                break
            except VLMTransportError as exc:
                errors.append(str(exc))
                break
            except VLMResponseError as exc:
                errors.append(str(exc))
                continue
            raw = answer
            try:
                command = parse_final_command(answer, points)
                command = self.resolve_placeholders(command, image, point)
                validate(command)
            except VLMTransportError as exc:  # during a pointing query
                errors.append(f"pointing query: {exc}")
                break
            except VLMResponseError as exc:  # the pointing query's body, not the answer, was bad
                errors.append(f"pointing query: {exc}")
                continue
            except (
                Exception
            ) as exc:  # VLMAnswerError (no command, bad point) or whatever validate raises
                self.stats.bad_answers += 1
                reason = f"{type(exc).__name__}: {self._redact(str(exc))}"
                errors.append(reason)
                logger.info("unusable VLM answer (try %d of 2): %s", attempt, reason)
                conversation = [
                    *conversation,
                    {"role": "assistant", "content": answer},
                    {"role": "user", "content": CORRECTION.format(reason=reason)},
                ]
                continue
            return AskResult(command=command, raw_answer=raw, fallback_used=False, errors=errors)
        self.stats.fallbacks += 1
        logger.warning(
            "no usable VLM command (%s); falling back to %r", " | ".join(errors), fallback
        )
        return AskResult(command=fallback, raw_answer=raw, fallback_used=True, errors=errors)


def _error_detail(exc: urllib.error.HTTPError) -> str:
    """The reason for an HTTP error: the OpenAI-style ``error.message`` or the body's start."""
    try:
        text = exc.read(2000).decode("utf-8", "replace")
    except Exception:  # the body may be gone with the connection
        return exc.reason if isinstance(exc.reason, str) else ""
    try:
        message = json.loads(text)["error"]["message"]
        if isinstance(message, str):
            return message
    except (ValueError, KeyError, TypeError):
        pass
    return text.strip() or str(exc.reason)


__all__ = [
    "AskResult",
    "VLMAnswerError",
    "VLMClient",
    "VLMError",
    "VLMImagesRefused",
    "VLMResponseError",
    "VLMRunError",
    "VLMStats",
    "VLMTransportError",
]
