"""The `litellm` backend: any provider litellm can reach, with our retries and concurrency cap.

Only the run's gateway builds it, so litellm is imported in one process per run and the
per-model cap is a semaphore shared by that process's threads (held per attempt, not
while a retry waits).

litellm is imported on first use only (it is slow to import, and `capbench --help` must not
pay for it), with its cost map pinned to the bundled copy: offline, litellm otherwise tries
to fetch it and can abort the interpreter at exit. litellm's own retries are switched off so
that one loop (`capbench.llm.retry`) decides, and honours Retry-After.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from capbench.core.errors import LLMError
from capbench.llm.base import BackendSpec, CallKey, LLMRequest, LLMResponse, ToolCall, Usage
from capbench.llm.pricing import configured_cost
from capbench.llm.retry import Failure, RetryingBackend, call_with_retries, parse_retry_after

# Local OpenAI-compatible servers (llama.cpp, vLLM, Ollama) ignore the key, but the client
# insists on one.
LOCAL_SERVER_KEY = "no-key-required"
_RETRYABLE_STATUS = frozenset({408, 409, 429})
_REFUSED_STATUS = frozenset({400, 413, 422})  # the request itself is refused: never retried
_QUIET_LOGGERS = (
    "LiteLLM", "LiteLLM Router", "LiteLLM Proxy", "litellm", "httpx", "httpcore", "openai"
)
# litellm prefixes provider messages with its class names: "litellm.RateLimitError:
# RateLimitError: OpenAIException - <the provider's words>".
_LITELLM_PREFIX = re.compile(r"^litellm\.\w+:\s*(?:\w+:\s*)?(?:\w+(?:Exception|Error)\s*-\s*)?")

# How litellm says it received a chat completion it cannot convert.
_UNCONVERTED_MARKERS = ("Invalid response object", "provider returned 'choices' that is not")
_RECEIVED = re.compile(r"received_args=\{'response_object': (.*?), 'model_response_object':",
                       re.DOTALL)

_litellm: ModuleType | None = None
_import_lock = threading.Lock()


def import_litellm() -> ModuleType:
    """litellm, imported once (thread-safe), offline-safe and quiet."""
    with _import_lock:
        return _litellm or _import()


def _import() -> ModuleType:
    global _litellm
    if _litellm is None:
        os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
        try:
            import litellm
        except ImportError as exc:
            raise LLMError(
                "the 'litellm' backend needs the litellm package: pip install 'litellm>=1.40' "
                "(or use the 'scripted' or 'replay' backend)"
            ) from exc
        litellm.suppress_debug_info = True
        litellm.set_verbose = False
        for name in _QUIET_LOGGERS:
            logging.getLogger(name).setLevel(logging.ERROR)
        _litellm = litellm
    return _litellm


@dataclass(frozen=True)
class Unconverted:
    """An answer litellm received but could not convert into its response object (a tool
    call whose arguments are a list, a choice without a message): as the provider sent it,
    in litellm's rendering, with the token counts it carried."""

    answer: str
    error: str
    prompt_tokens: int = 0
    completion_tokens: int = 0


def unconverted_answer(exc: Exception) -> Unconverted | None:
    """The answer inside litellm's "Invalid response object" error, if `exc` is one.

    litellm raises it (as an HTTP 500) when the provider's body was a chat completion it
    could not convert, and quotes the body after `received_args=`; a body that was not a
    chat completion at all fails elsewhere, and stays the provider's fault.
    """
    text = str(exc)
    if not any(marker in text for marker in _UNCONVERTED_MARKERS):
        return None
    quoted = _RECEIVED.search(text)
    answer = quoted.group(1) if quoted else text
    if "'choices'" not in answer:
        return None
    lines = [line.strip() for line in text.split("received_args=")[0].splitlines()
             if line.strip()]
    tokens = {name: int(found.group(1)) for name in ("prompt_tokens", "completion_tokens")
              if (found := re.search(rf"'{name}': (\d+)", answer))}
    return Unconverted(answer=answer, error=lines[-1] if lines else "an invalid response",
                       **tokens)


def classify(exc: Exception) -> Failure:
    """What a litellm exception means for retrying (see `capbench.llm.retry`)."""
    litellm = import_litellm()
    status = getattr(exc, "status_code", None)
    message = _LITELLM_PREFIX.sub("", str(exc)).strip() or type(exc).__name__
    if isinstance(exc, litellm.ContextWindowExceededError):
        return Failure(f"the prompt exceeds the model's context window: {message}", False,
                       refused=True)
    transport = _transport_failure(exc)
    if isinstance(exc, litellm.Timeout) or transport == "timeout":
        return Failure(f"the request timed out: {message}", True)
    if isinstance(exc, (litellm.AuthenticationError, litellm.PermissionDeniedError)):
        return Failure(
            f"authentication failed (HTTP {status}); check the provider's API key: {message}",
            False, auth=True,
        )
    if isinstance(exc, litellm.RateLimitError):
        return Failure(f"rate limited (HTTP 429): {message}", True, _retry_after(exc))
    if isinstance(exc, litellm.APIConnectionError) or transport == "connection":
        return Failure(f"could not reach the provider: {message}", True)
    if isinstance(status, int):
        retryable = status in _RETRYABLE_STATUS or status >= 500
        return Failure(f"HTTP {status}: {message}", retryable, _retry_after(exc),
                       refused=status in _REFUSED_STATUS)
    return Failure(f"{type(exc).__name__}: {message}", False)


def _transport_failure(exc: BaseException) -> str | None:
    """"timeout" or "connection" when the HTTP client failed underneath `exc`.

    litellm reports some of these as HTTP 500 (e.g. a refused connection), so the chain of
    causes tells what really happened.
    """
    import openai  # a dependency of litellm, already imported by it

    link: BaseException | None = exc
    for _ in range(10):  # chains are short; the bound guards against cycles
        if link is None:
            return None
        if isinstance(link, openai.APITimeoutError):
            return "timeout"
        if isinstance(link, openai.APIConnectionError):
            return "connection"
        link = link.__cause__ or link.__context__
    return None


def missing_keys(litellm: ModuleType, model: str) -> list[str]:
    """The API-key variables `model` needs but the environment lacks (not base URLs, which
    providers such as Ollama default to localhost)."""
    try:
        missing = litellm.validate_environment(model).get("missing_keys") or []
    except Exception:  # noqa: BLE001 (an unknown provider: let the call itself report)
        return []
    return [name for name in missing if "KEY" in name or "TOKEN" in name]


def _retry_after(exc: Exception) -> float | None:
    response = getattr(exc, "response", None)
    headers = getattr(response, "headers", None) or getattr(exc, "litellm_response_headers", None)
    return parse_retry_after(headers)


class LiteLLMBackend(RetryingBackend):
    """Calls `litellm.completion`, retrying transient failures, under a per-model cap.

    `prices` (see `RetryingBackend`) win over litellm's price map, and a model priced by
    neither has a cost of None. `latency_s` is the call's whole wall time, retries included.
    """

    name = "litellm"

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        litellm = import_litellm()
        kwargs = self._kwargs(litellm, request)

        def attempt() -> Any:
            with self.cap.hold(request.model):
                try:
                    return litellm.completion(**kwargs)
                except Exception as exc:
                    unconverted = unconverted_answer(exc)
                    if unconverted is None:
                        raise
                    return unconverted  # the model's answer: not retried, not an llm_error

        what = f"model {request.model!r}" + (f" at {request.api_base}" if request.api_base else "")
        started = time.monotonic()
        raw = call_with_retries(attempt, policy=self.policy, classify=classify, what=what)
        if isinstance(raw, Unconverted):
            return self._unusable(request, raw, time.monotonic() - started)
        return self._translate(litellm, request, raw, time.monotonic() - started, what)

    def _unusable(self, request: LLMRequest, raw: Unconverted, latency_s: float) -> LLMResponse:
        usage = Usage(prompt_tokens=raw.prompt_tokens, completion_tokens=raw.completion_tokens)
        return LLMResponse(
            content=raw.answer, model=request.model, usage=usage, latency_s=latency_s,
            cost_usd=configured_cost(self.prices, usage.prompt_tokens, usage.completion_tokens,
                                     request.model, request.model),
            unusable=f"litellm could not convert it ({raw.error})")

    def _kwargs(self, litellm: ModuleType, request: LLMRequest) -> dict[str, Any]:
        kwargs: dict[str, Any] = {
            "model": request.model,
            "messages": request.messages,
            "tools": request.tools,
            "tool_choice": request.tool_choice,
            "temperature": request.temperature,
            "max_tokens": request.max_tokens,
            "stop": request.stop,
            "seed": request.seed,
            "api_base": request.api_base,
            "timeout": self.timeout_s,
            "num_retries": 0,
            "max_retries": 0,
            "drop_params": True,  # e.g. `seed` for providers that do not take one
        }
        missing = missing_keys(litellm, request.model)
        if missing and request.api_base:
            kwargs["api_key"] = LOCAL_SERVER_KEY
        elif missing:
            raise LLMError(
                f"model {request.model!r} needs the environment variable(s) "
                f"{', '.join(missing)} (or an api_base for a local server)"
            )
        return kwargs

    def _translate(
        self, litellm: ModuleType, request: LLMRequest, raw: Any, latency_s: float, what: str
    ) -> LLMResponse:
        if not raw.choices:
            return LLMResponse(content="[]", model=raw.model or request.model,
                               unusable="the answer has no choices", latency_s=latency_s)
        choice = raw.choices[0]
        message = choice.message
        tool_calls = [
            ToolCall(id=tc.id or f"call_{i}", name=tc.function.name or "",
                     arguments=tc.function.arguments or "{}")
            for i, tc in enumerate(message.tool_calls or [])
        ]
        raw_usage = getattr(raw, "usage", None)
        usage = Usage(
            prompt_tokens=getattr(raw_usage, "prompt_tokens", None) or 0,
            completion_tokens=getattr(raw_usage, "completion_tokens", None) or 0,
        )
        return LLMResponse(
            content=message.content,
            tool_calls=tool_calls,
            finish_reason=choice.finish_reason,
            model=raw.model or request.model,
            usage=usage,
            cost_usd=self._cost(litellm, request, raw, usage),
            latency_s=latency_s,
        )

    def _cost(
        self, litellm: ModuleType, request: LLMRequest, raw: Any, usage: Usage
    ) -> float | None:
        """The config's price when it has the model, else litellm's, else None."""
        cost = configured_cost(self.prices, usage.prompt_tokens, usage.completion_tokens,
                               request.model, raw.model or "")
        if cost is not None:
            return cost
        try:
            return float(litellm.completion_cost(completion_response=raw, model=request.model))
        except Exception:  # noqa: BLE001 (litellm raises several kinds for unpriced models)
            return None


def from_spec(spec: BackendSpec) -> LiteLLMBackend:
    """The `litellm` kind's factory (`capbench.llm.BACKENDS`)."""
    return LiteLLMBackend(timeout_s=spec.timeout_s, max_retries=spec.max_retries,
                          max_concurrency=spec.max_concurrency, prices=spec.prices)
