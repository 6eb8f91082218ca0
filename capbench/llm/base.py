"""The one interface between strategies and models: `LLMRequest` -> `LLMResponse`.

Messages and tools use the OpenAI chat format (plain dicts), which litellm speaks for
every provider and OpenAI-compatible servers speak natively. Requests and responses are
pydantic models because cassettes persist them. A backend answers one request for one
call of one episode (`CallKey`), so that record/replay can key exchanges by episode and
ordinal (docs/cassettes.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, Field, field_validator

from capbench.core.errors import ModelUseLimit


def valid_text(text: str) -> str:
    """`text` as valid Unicode: a lone surrogate (JSON lets a server send one as `\\ud800`)
    becomes the visible escape `\\ud800`, so the answer can be written as UTF-8 (records,
    cassettes) and keeps what the provider sent."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return text.encode("utf-8", "backslashreplace").decode("utf-8")
    return text


class ToolCall(BaseModel):
    """A function call the model asked for; `arguments` is the raw JSON string (which
    may not be JSON at all: the policy reads it, and says so)."""

    id: str
    name: str
    arguments: str = "{}"

    @field_validator("id", "name", "arguments")
    @classmethod
    def _valid(cls, value: str) -> str:
        return valid_text(value)


class Usage(BaseModel):
    prompt_tokens: int = 0
    completion_tokens: int = 0

    @property
    def total_tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


class LLMRequest(BaseModel):
    """What a strategy asks of a model. Everything here is part of the cassette key."""

    model: str
    messages: list[dict[str, Any]]
    tools: list[dict[str, Any]] | None = None
    tool_choice: str | dict[str, Any] | None = None
    temperature: float = 0.0
    max_tokens: int | None = None
    stop: list[str] | None = None
    seed: int | None = None
    api_base: str | None = Field(
        default=None, description="Endpoint of an OpenAI-compatible server; not part of the key."
    )


class LLMResponse(BaseModel):
    """What the model answered."""

    content: str | None = None
    tool_calls: list[ToolCall] = Field(default_factory=list)
    finish_reason: str | None = None
    model: str = Field(description="The model that answered, as the provider reports it.")
    usage: Usage = Field(default_factory=Usage)
    cost_usd: float | None = Field(default=None, description="None when the cost is unknown.")
    latency_s: float = 0.0
    replayed: bool = Field(default=False, description="True when answered from a cassette.")
    unusable: str | None = Field(
        default=None,
        description="Why the model's answer cannot be used (an empty or malformed choice, a "
        "tool call the backend cannot convert); `content` then holds the answer as the "
        "provider sent it. The policy's failure, never an llm_error.")

    @field_validator("content")
    @classmethod
    def _valid(cls, value: str | None) -> str | None:
        return None if value is None else valid_text(value)


@dataclass(frozen=True)
class CallKey:
    """Which call this is: the episode and the call's 0-based ordinal within it."""

    episode_id: str
    ordinal: int


@runtime_checkable
class LLMBackend(Protocol):
    """A model provider. `complete` raises `capbench.core.errors.LLMError` on failure."""

    name: str

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse: ...


@dataclass
class CallLog:
    """One finished call as the episode trace keeps it."""

    caller: str
    request: LLMRequest
    response: LLMResponse


@dataclass(frozen=True)
class EpisodeLimits:
    """What one episode may use of the model, whatever its strategy (None: no cap).

    A call starts only while the episode has made fewer than `max_calls`. Tokens (prompt
    and completion) and the USD of new (not replayed) calls are known once a call is
    answered: the call that takes the episode past `max_tokens` or `max_cost_usd` is
    recorded, and is its last. `options` names where each cap is set, for the message.
    """

    max_calls: int | None = None
    max_tokens: int | None = None
    max_cost_usd: float | None = None
    options: tuple[str, str, str] = ("max_calls", "max_tokens", "max_cost_usd")

    def refusal(self, calls: list[CallLog]) -> str | None:
        """Why the episode may not start another call after `calls`, or None."""
        if self.max_calls is not None and len(calls) >= self.max_calls:
            return (f"the episode reached its limit of {self.max_calls} model calls "
                    f"({self.options[0]})")
        return None

    def excess(self, calls: list[CallLog]) -> str | None:
        """Which cap `calls` went past, or None."""
        if self.max_tokens is not None:
            tokens = sum(c.response.usage.total_tokens for c in calls)
            if tokens > self.max_tokens:
                return (f"the episode's {len(calls)} model calls used {tokens:,} tokens, past "
                        f"its limit of {self.max_tokens:,} ({self.options[1]})")
        if self.max_cost_usd is not None:
            spent = sum(c.response.cost_usd or 0.0 for c in calls if not c.response.replayed)
            if spent > self.max_cost_usd:
                return (f"the episode's {len(calls)} model calls cost ${spent:.4f}, past its "
                        f"share of ${self.max_cost_usd:.4f} of the run's budget "
                        f"({self.options[2]})")
        return None


@dataclass
class EpisodeLLM:
    """A backend bound to one episode: numbers the calls, keeps their log and holds the
    episode to its `limits`.

    Strategies call `complete(request, caller=...)`; `caller` names the LMP or agent
    ("tabletop_ui", "ObjectParser", ...) for the trace. Every model call of an episode
    passes here, nested LMP calls made by its running code included, so this is the one
    place the limits are enforced: a call past `max_calls` raises `ModelUseLimit` instead
    of reaching the backend, and a call that takes the episode past its tokens or USD
    raises it once recorded.
    """

    backend: LLMBackend
    episode_id: str
    calls: list[CallLog] = field(default_factory=list)
    limits: EpisodeLimits = field(default_factory=EpisodeLimits)

    def complete(self, request: LLMRequest, *, caller: str) -> LLMResponse:
        refusal = self.limits.refusal(self.calls)
        if refusal is not None:
            raise ModelUseLimit(refusal)
        key = CallKey(episode_id=self.episode_id, ordinal=len(self.calls))
        response = self.backend.complete(request, key)
        self.calls.append(CallLog(caller=caller, request=request, response=response))
        excess = self.limits.excess(self.calls)
        if excess is not None:
            raise ModelUseLimit(excess)
        return response


@dataclass(frozen=True)
class ModelSettings:
    """How a strategy asks for completions: the model and sampling parameters.

    `agent_models` overrides the model per agent or LMP name (e.g. {"ObjectParser":
    "openai/gpt-4o-mini"}); everything else is shared.
    """

    model: str
    temperature: float = 0.0
    max_tokens: int | None = None
    api_base: str | None = None
    seed: int | None = None
    agent_models: dict[str, str] = field(default_factory=dict)

    def model_for(self, agent: str) -> str:
        return self.agent_models.get(agent, self.model)

    def request(
        self,
        messages: list[dict[str, Any]],
        *,
        agent: str,
        tools: list[dict[str, Any]] | None = None,
        tool_choice: str | dict[str, Any] | None = None,
        stop: list[str] | None = None,
    ) -> LLMRequest:
        return LLMRequest(
            model=self.model_for(agent),
            messages=messages,
            tools=tools,
            tool_choice=tool_choice,
            temperature=self.temperature,
            max_tokens=self.max_tokens,
            stop=stop,
            seed=self.seed,
            api_base=self.api_base,
        )


# Backend kinds that call a real model: they need a key or a server, and they spend.
PROVIDER_KINDS = frozenset({"litellm", "openai"})


@dataclass(frozen=True)
class BackendSpec:
    """Which backend to build (see `capbench.llm.build_backend`).

    kind: "litellm" (any provider litellm reaches), "openai" (a lean client for
      OpenAI-compatible servers, without litellm), "scripted" (the deterministic stand-in)
      or "replay" (answers only from `cassette`, strictly; no model behind it).
    cassette_mode, for every kind but replay: None (no cassette), "record" (append every
      exchange to `cassette`) or "cache" (answer from `cassette` when it holds the key,
      otherwise call the model and record), which makes repeated and resumed runs free.
    max_concurrency: the cap on concurrent requests per model (None: no cap).
    prices: model -> (USD per million prompt tokens, USD per million completion tokens);
      they take precedence over litellm's price map, and are the only prices `openai` knows.
    """

    kind: Literal["litellm", "openai", "scripted", "replay"]
    cassette: Path | None = None
    cassette_mode: Literal["record", "cache"] | None = None
    timeout_s: float = 60.0
    max_retries: int = 5
    max_concurrency: int | None = None
    prices: dict[str, tuple[float, float]] = field(default_factory=dict)
