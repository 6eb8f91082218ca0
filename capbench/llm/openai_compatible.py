"""The `openai` backend: a lean client for OpenAI-compatible chat-completions servers.

For a model served by vLLM, llama.cpp, Ollama or SGLang (or OpenAI itself) with many
episodes in flight: each calling thread (one per episode in flight, in the gateway) keeps
its own `httpx.Client` and so its own keep-alive connection, and posts
`<api_base>/chat/completions` directly. Not one client shared by every thread: httpcore's
pool matches every waiting request against every connection at each request and each
response, which with 64 calls in flight cost about a fifth of each call's CPU
(docs/architecture.md). A call costs about 1.5 ms of CPU where litellm costs about 12 ms,
and it never imports litellm (5 s and 250 MB), so it knows no price map: costs come from
`llm.prices` alone. Its semantics mirror the litellm backend's:
our retry loop (`capbench.llm.retry`, Retry-After honoured), a per-model cap held per
attempt, the same refusals and the same translation into `LLMResponse`.
"""

from __future__ import annotations

import json
import os
import threading
import time
from typing import Any

import httpx
from pydantic import BaseModel, ValidationError

from capbench.core.errors import LLMError
from capbench.llm.base import BackendSpec, CallKey, LLMRequest, LLMResponse, ToolCall, Usage
from capbench.llm.litellm_backend import LOCAL_SERVER_KEY
from capbench.llm.pricing import configured_cost
from capbench.llm.retry import Failure, RetryingBackend, call_with_retries, parse_retry_after
from capbench.llm.secrets import redact

API_KEY_VARIABLE = "OPENAI_API_KEY"
DEFAULT_API_BASE = "https://api.openai.com/v1"
# litellm's spelling of an OpenAI-compatible model: the prefix is not part of the wire name.
MODEL_PREFIX = "openai/"
_RETRYABLE_STATUS = frozenset({408, 409, 429})
_REFUSED_STATUS = frozenset({400, 413, 422})  # the request itself is refused: never retried
_AUTH_STATUS = frozenset({401, 403})
# How servers say the prompt is too long (OpenAI, vLLM, SGLang, llama.cpp, TGI, ...); the
# phrases litellm matches for the same purpose.
_CONTEXT_WINDOW_PHRASES = (
    "context_length_exceeded",
    "maximum context length",
    "is longer than the model's context length",
    "exceeds the available context size",
    "exceed context limit",
    "model's maximum context limit",
    "`inputs` tokens + `max_new_tokens` must be",
    "prompt is too long",
)
_SERVER_MESSAGE_CHARS = 500


class _Function(BaseModel):
    name: str | None = None
    arguments: str | dict[str, Any] | None = None

    def arguments_text(self) -> str:
        """The raw JSON string; a server that sends an object instead gets it re-encoded."""
        if isinstance(self.arguments, dict):
            return json.dumps(self.arguments)
        return self.arguments or "{}"


class _ToolCall(BaseModel):
    id: str | None = None
    function: _Function | None = None


class _Message(BaseModel):
    content: str | None = None
    tool_calls: list[_ToolCall] | None = None


class _Choice(BaseModel):
    message: _Message | None = None
    finish_reason: str | None = None


class _Usage(BaseModel):
    prompt_tokens: int | None = None
    completion_tokens: int | None = None


class _Completion(BaseModel):
    """The part of a chat.completion body we read; other fields are ignored."""

    model: str | None = None
    choices: list[_Choice] | None = None
    usage: _Usage | None = None
    invalid: str | None = None  # set by `read_completion`: why the choices did not validate
    raw_choices: str | None = None  # ... and what they were


def _first(exc: ValidationError) -> str:
    error = exc.errors()[0]
    return f"{'.'.join(str(part) for part in error['loc']) or 'body'}: {error['msg']}"


class _StatusError(Exception):
    """A non-2xx answer: its status, the server's message and its headers (Retry-After)."""

    def __init__(self, status: int, message: str, headers: httpx.Headers) -> None:
        super().__init__(f"HTTP {status}: {message}")
        self.status = status
        self.message = message
        self.headers = headers


def wire_model(model: str) -> str:
    """The model name the server is asked for: `openai/<name>` -> `<name>`; bare names as
    they are (vLLM's, such as `Qwen/Qwen2.5-Coder-7B-Instruct`, hold a slash themselves)."""
    return model.removeprefix(MODEL_PREFIX)


def classify(exc: Exception) -> Failure:
    """What an httpx exception or a non-2xx answer means for retrying."""
    if isinstance(exc, _StatusError):
        return _classify_status(exc)
    if isinstance(exc, httpx.TimeoutException):
        return Failure(f"the request timed out (llm.timeout_s): {type(exc).__name__}: {exc}",
                       True)
    if isinstance(exc, (httpx.UnsupportedProtocol, httpx.InvalidURL)):
        return Failure(f"llm.api_base is not an http(s) URL: {exc}", False)
    if isinstance(exc, httpx.TransportError):  # refused, reset or dropped connections
        return Failure(f"could not reach the server: {type(exc).__name__}: {exc}", True)
    return Failure(f"{type(exc).__name__}: {exc}", False)


def _classify_status(exc: _StatusError) -> Failure:
    status, message = exc.status, exc.message
    retry_after = parse_retry_after(exc.headers)
    lowered = message.lower()
    if status in _REFUSED_STATUS and any(p.lower() in lowered for p in _CONTEXT_WINDOW_PHRASES):
        return Failure(f"the prompt exceeds the model's context window: {message}", False,
                       refused=True)
    if status in _AUTH_STATUS:
        return Failure(
            f"authentication failed (HTTP {status}); check {API_KEY_VARIABLE}: {message}", False,
            auth=True,
        )
    if status == 429:
        return Failure(f"rate limited (HTTP 429): {message}", True, retry_after)
    if status == 404:
        return Failure(
            f"HTTP 404: {message} (is llm.api_base the server's /v1 address, and does it "
            "serve this model?)", False
        )
    retryable = status in _RETRYABLE_STATUS or status >= 500
    return Failure(f"HTTP {status}: {message}", retryable, retry_after,
                   refused=status in _REFUSED_STATUS)


def server_message(response: httpx.Response) -> str:
    """The server's own words: OpenAI's `error.message`, or the other shapes servers use
    (`error` as a string, FastAPI's `detail`, `message`), else the body's start."""
    try:
        body = response.json()
    except ValueError:
        body = None
    if isinstance(body, dict):
        error = body.get("error")
        if isinstance(error, dict) and error.get("message"):
            code = error.get("code")
            suffix = f" ({code})" if isinstance(code, str) and code not in error["message"] else ""
            return str(error["message"]) + suffix
        for candidate in (error, body.get("detail"), body.get("message")):
            if candidate:
                return str(candidate)[:_SERVER_MESSAGE_CHARS]
    text = response.text.strip()
    return text[:_SERVER_MESSAGE_CHARS] or response.reason_phrase or "no message"


def request_body(request: LLMRequest) -> dict[str, Any]:
    """The chat-completions body; unset fields are left out, as servers differ on nulls."""
    body: dict[str, Any] = {
        "model": wire_model(request.model),
        "messages": request.messages,
        "temperature": request.temperature,
        "max_tokens": request.max_tokens,
        "stop": request.stop,
        "seed": request.seed,
    }
    if request.tools:
        body["tools"] = request.tools
        body["tool_choice"] = request.tool_choice  # servers refuse a tool_choice without tools
    return {name: value for name, value in body.items() if value is not None}


class OpenAICompatibleBackend(RetryingBackend):
    """Posts chat completions, one client per calling thread, retrying transient failures.

    A model without a price (`RetryingBackend`) has a cost of None. `latency_s` is the
    call's whole wall time, retries included. The key is `OPENAI_API_KEY` from this
    process's environment, read at every call; a server at `api_base` gets a placeholder
    when it is unset.
    """

    name = "openai"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """`RetryingBackend`'s settings."""
        super().__init__(*args, **kwargs)
        # One TLS context for every thread's client: building one loads the CA bundle
        # (tens of ms of CPU).
        self._ssl_context = httpx.create_ssl_context()
        self._local = threading.local()

    def _client(self) -> httpx.Client:
        """This thread's client (its connections serve one request at a time)."""
        client: httpx.Client | None = getattr(self._local, "client", None)
        if client is None:
            client = httpx.Client(timeout=httpx.Timeout(self.timeout_s), verify=self._ssl_context)
            self._local.client = client
        return client

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        api_base = (request.api_base or DEFAULT_API_BASE).rstrip("/")
        what = f"model {request.model!r} at {api_base}"
        headers = {"Authorization": f"Bearer {self._api_key(request, what)}"}
        url = f"{api_base}/chat/completions"
        body = request_body(request)

        def attempt() -> httpx.Response:
            with self.cap.hold(request.model):
                return self._post(url, body, headers)

        started = time.monotonic()
        response = call_with_retries(attempt, policy=self.policy, classify=classify, what=what)
        return self._translate(request, response, time.monotonic() - started, what)

    def _api_key(self, request: LLMRequest, what: str) -> str:
        key = os.environ.get(API_KEY_VARIABLE)
        if key:
            return key
        if request.api_base:
            return LOCAL_SERVER_KEY
        raise LLMError(
            f"{what} needs the environment variable {API_KEY_VARIABLE} (or an api_base for "
            "a local server)"
        )

    def _post(self, url: str, body: dict[str, Any], headers: dict[str, str]) -> httpx.Response:
        response = self._client().post(url, json=body, headers=headers)
        if response.is_success:
            return response
        raise _StatusError(response.status_code, server_message(response), response.headers)

    def _translate(
        self, request: LLMRequest, response: httpx.Response, latency_s: float, what: str
    ) -> LLMResponse:
        raw = read_completion(response, what)
        answered_by = raw.model or request.model
        usage = Usage(prompt_tokens=(raw.usage or _Usage()).prompt_tokens or 0,
                      completion_tokens=(raw.usage or _Usage()).completion_tokens or 0)
        cost = configured_cost(self.prices, usage.prompt_tokens, usage.completion_tokens,
                               request.model, answered_by)
        try:
            content, tool_calls, finish_reason = _answer(raw)
        except _UnusableAnswer as exc:
            return LLMResponse(content=exc.answer, model=answered_by, usage=usage,
                               cost_usd=cost, latency_s=latency_s, unusable=exc.reason)
        return LLMResponse(content=content, tool_calls=tool_calls, finish_reason=finish_reason,
                           model=answered_by, usage=usage, cost_usd=cost, latency_s=latency_s)


class _UnusableAnswer(Exception):
    """The model's answer, as sent, and why it cannot be used."""

    def __init__(self, reason: str, answer: str) -> None:
        super().__init__(reason)
        self.reason = reason
        self.answer = answer


def read_completion(response: httpx.Response, what: str) -> _Completion:
    """The chat completion in a 2xx body. A body with `choices` that do not validate is the
    model's answer (`_Completion` with `invalid` set); anything else is the server's fault.

    pydantic reads the body in one pass; only a body it refuses is read again with the
    standard library, which also takes what pydantic's parser refuses in a string (a lone
    surrogate escape).
    """
    try:
        completion = _Completion.model_validate_json(response.content)
    except ValidationError as exc:
        problem = exc
    else:
        if "choices" not in completion.model_fields_set:
            raise LLMError(f"{what} returned no choices (the body has no `choices`)")
        return completion
    try:
        body = json.loads(response.content)
    except (ValueError, RecursionError, MemoryError):
        body = None
    if isinstance(body, dict) and "choices" in body:
        try:
            return _Completion.model_validate(body)
        except ValidationError as exc:
            problem = exc
        usage = body.get("usage")
        try:
            counted = _Usage.model_validate(usage if isinstance(usage, dict) else {})
        except ValidationError:
            counted = _Usage()
        model = body.get("model")
        return _Completion(model=model if isinstance(model, str) else None, usage=counted,
                           invalid=_first(problem), raw_choices=_shown(body["choices"]))
    # the body is the server's: it may echo a secret
    raise LLMError(redact(
        f"{what} answered with something that is not a chat completion "
        f"({problem.error_count()} problem(s), first: {_first(problem)}): "
        f"{response.text[:_SERVER_MESSAGE_CHARS]!r}")) from None


def _shown(choices: Any) -> str:
    """The choices as JSON text, as the record keeps an unusable answer."""
    try:
        return json.dumps(choices, ensure_ascii=False)
    except (ValueError, TypeError, RecursionError):
        return repr(choices)[:_SERVER_MESSAGE_CHARS]


def _answer(raw: _Completion) -> tuple[str | None, list[ToolCall], str | None]:
    """(content, tool calls, finish reason) of the first choice; `_UnusableAnswer` when the
    model's answer has no usable choice."""
    if raw.invalid is not None:
        raise _UnusableAnswer(f"a malformed choice ({raw.invalid})", raw.raw_choices or "")
    if not raw.choices:
        raise _UnusableAnswer("the answer has no choices", "[]")
    choice = raw.choices[0]
    if choice.message is None:
        raise _UnusableAnswer("the choice has no message", choice.model_dump_json())
    try:
        tool_calls = [
            ToolCall(id=tc.id or f"call_{i}", name=(tc.function or _Function()).name or "",
                     arguments=(tc.function or _Function()).arguments_text())
            for i, tc in enumerate(choice.message.tool_calls or [])
        ]
    except (ValueError, TypeError, RecursionError):
        raise _UnusableAnswer("a tool call's arguments could not be encoded as JSON",
                              _shown([tc.model_dump() for tc in choice.message.tool_calls or []])
                              ) from None
    return choice.message.content, tool_calls, choice.finish_reason


def from_spec(spec: BackendSpec) -> OpenAICompatibleBackend:
    """The `openai` kind's factory (`capbench.llm.BACKENDS`)."""
    return OpenAICompatibleBackend(timeout_s=spec.timeout_s, max_retries=spec.max_retries,
                                   max_concurrency=spec.max_concurrency, prices=spec.prices)
