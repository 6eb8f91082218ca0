"""Test fakes for the LLM layer: an OpenAI-compatible HTTP server, backends, a probing runner.

The server runs on 127.0.0.1 in a thread, for real-HTTP tests of the litellm backend. Each
test scripts the replies (`Reply`) the server gives to successive requests; once the
script runs out, every request gets a plain answer. Received requests are kept (with their
arrival times) so tests can assert what was sent and how long retries waited.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from capbench.llm.base import CallKey, LLMRequest, LLMResponse, Usage
from capbench.results.record import EpisodeRecord
from capbench.run.episode import EpisodeKey, EpisodeRunner
from capbench.standin import ScriptedBackend


@dataclass(frozen=True)
class Reply:
    """One scripted reply: an HTTP status with a JSON body (or `raw` bytes instead),
    optionally after a delay; `dropped`: the connection closes with no answer at all, as
    when a server goes away in the middle of a request."""

    status: int = 200
    body: dict[str, Any] = field(default_factory=lambda: chat_body())
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0
    raw: bytes | None = None
    dropped: bool = False


@dataclass(frozen=True)
class Received:
    """A request as the server saw it; header names are lower-cased."""

    at: float
    path: str
    headers: dict[str, str]
    body: dict[str, Any]


def chat_body(
    content: str | None = "hello",
    *,
    tool_calls: list[dict[str, Any]] | None = None,
    prompt_tokens: int = 11,
    completion_tokens: int = 7,
    model: str = "fake-model",
) -> dict[str, Any]:
    """An OpenAI chat.completion response body."""
    message: dict[str, Any] = {"role": "assistant", "content": content}
    finish_reason = "tool_calls" if tool_calls else "stop"
    if tool_calls:
        message["tool_calls"] = tool_calls
    return {
        "id": "chatcmpl-1",
        "object": "chat.completion",
        "created": 1700000000,
        "model": model,
        "choices": [{"index": 0, "message": message, "finish_reason": finish_reason}],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


def error_body(message: str, kind: str = "invalid_request_error") -> dict[str, Any]:
    return {"error": {"message": message, "type": kind, "code": None}}


def _lower(headers: Any) -> dict[str, str]:
    return {name.lower(): value for name, value in headers.items()}


class FakeOpenAI:
    """The server's state: the reply script and the requests received so far."""

    def __init__(self, responder: Callable[[dict[str, Any]], Reply] | None = None) -> None:
        """`responder`, when given, answers each request body once the script runs out."""
        self.responder = responder
        self.script: list[Reply] = []
        self.received: list[Received] = []
        self._lock = threading.Lock()
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler_class())
        self._server.daemon_threads = True
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )

    @property
    def api_base(self) -> str:
        return f"http://127.0.0.1:{self._server.server_address[1]}/v1"

    def _next_reply(self, body: dict[str, Any]) -> Reply:
        with self._lock:
            if self.script:
                return self.script.pop(0)
        return self.responder(body) if self.responder else Reply()

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
                length = int(self.headers.get("Content-Length", "0"))
                body = json.loads(self.rfile.read(length) or b"{}")
                with fake._lock:
                    fake.received.append(
                        Received(time.monotonic(), self.path, _lower(self.headers), body)
                    )
                reply = fake._next_reply(body)
                if reply.delay_s:
                    time.sleep(reply.delay_s)
                if reply.dropped:
                    self.close_connection = True
                    return
                payload = json.dumps(reply.body).encode() if reply.raw is None else reply.raw
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(payload)))
                    for name, value in reply.headers.items():
                        self.send_header(name, value)
                    self.end_headers()
                    self.wfile.write(payload)
                except (BrokenPipeError, ConnectionResetError):  # the client timed out
                    pass

            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
                """Silence the default per-request stderr log."""

        return Handler

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()


@contextmanager
def fake_openai(responder: Callable[[dict[str, Any]], Reply] | None = None
                ) -> Iterator[FakeOpenAI]:
    server = FakeOpenAI(responder)
    server.start()
    try:
        yield server
    finally:
        server.stop()


class EchoBackend:
    """A deterministic backend that answers with a digest of the request and counts calls."""

    name = "echo"

    def __init__(self) -> None:
        self.calls: list[tuple[LLMRequest, CallKey]] = []

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        self.calls.append((request, key))
        last = request.messages[-1].get("content", "")
        return LLMResponse(
            content=f"echo {key.episode_id}#{key.ordinal}: {last}",
            finish_reason="stop",
            model="echo-1",
            usage=Usage(prompt_tokens=len(str(request.messages)), completion_tokens=5),
            cost_usd=0.0125 * (key.ordinal + 1),
            latency_s=0.5,
        )


def user_request(text: str, *, system: str = "You write robot code.", **params: Any) -> LLMRequest:
    """A two-message chat request."""
    messages = [{"role": "system", "content": system}, {"role": "user", "content": text}]
    return LLMRequest(model=params.pop("model", "echo-1"), messages=messages, **params)


def answer_as_scripted_model(body: dict[str, Any]) -> Reply:
    """The scripted stand-in's answer to an OpenAI chat-completions request body."""
    request = LLMRequest(model=body["model"], messages=body["messages"], tools=body.get("tools"))
    answer = ScriptedBackend().complete(request, CallKey("served", 0))
    tool_calls = [{"id": call.id, "type": "function",
                   "function": {"name": call.name, "arguments": call.arguments}}
                  for call in answer.tool_calls] or None
    return Reply(body=chat_body(answer.content, tool_calls=tool_calls, model=body["model"],
                                prompt_tokens=answer.usage.prompt_tokens,
                                completion_tokens=answer.usage.completion_tokens))


PROBE_DIR_VAR = "CAPBENCH_TEST_PROBE_DIR"
PROBED_PACKAGES = ("litellm", "openai", "httpx")


class ProbingRunner(EpisodeRunner):
    """`EpisodeRunner` that notes, per worker process, which provider clients it imported.

    It writes `<pid>.json` into the directory named by `CAPBENCH_TEST_PROBE_DIR` (a
    CAPBENCH_ variable, so it survives the workers' scrubbed environment).
    """

    def __call__(self, key: EpisodeKey) -> EpisodeRecord:
        record = super().__call__(key)
        loaded = sorted({m.split(".")[0] for m in sys.modules} & set(PROBED_PACKAGES))
        probe = Path(os.environ[PROBE_DIR_VAR]) / f"{os.getpid()}.json"
        probe.write_text(json.dumps({"modules": loaded}), encoding="utf-8")
        return record
