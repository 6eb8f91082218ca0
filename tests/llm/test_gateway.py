"""The gateway on its own: the budget's arithmetic, and the socket workers reach it through."""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

import pytest

from capbench.core.errors import (
    BudgetExhausted,
    CircuitOpen,
    ConfigError,
    LLMAuthError,
    LLMError,
    LLMRequestRefused,
    ReplayMissError,
)
from capbench.llm.base import BackendSpec, CallKey, LLMRequest, LLMResponse, Usage
from capbench.llm.gateway import LEDGER_CALLER, Budget, CircuitBreaker, Gateway, GatewayPlan
from capbench.llm.gateway_socket import GatewayClient, GatewayServer
from capbench.llm.pricing import Price, estimate_tokens
from tests.llm.fakes import EchoBackend, user_request

PRICE = Price(prompt=1e-3, completion=2e-3)  # USD per token


class Priced:
    """Answers every call with 100 prompt and 10 completion tokens at a known cost."""

    name = "priced"

    def __init__(self, replayed: bool = False) -> None:
        self.replayed = replayed
        self.calls = 0

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        self.calls += 1
        return LLMResponse(content="ok", model=request.model, replayed=self.replayed,
                           usage=Usage(prompt_tokens=100, completion_tokens=10),
                           cost_usd=PRICE.cost(100, 10))


def request(max_tokens: int = 10) -> LLMRequest:
    return user_request("go", model="m", max_tokens=max_tokens)


def test_the_budget_refuses_the_call_that_would_pass_it_then_every_call() -> None:
    estimate = PRICE.cost(estimate_tokens([request().messages, None]), 10)
    cost = PRICE.cost(100, 10)
    # Room for exactly two calls: after two, spent + the next estimate exceeds the cap.
    cap = 2 * cost + estimate - 1e-9
    backend = Priced()
    gateway = Gateway(backend, budget=Budget(cap, {"m": PRICE}))
    for ordinal in range(2):
        gateway.complete(request(), CallKey("e", ordinal))
    with pytest.raises(BudgetExhausted, match="budget of \\$"):
        gateway.complete(request(), CallKey("e", 2))
    with pytest.raises(BudgetExhausted):  # stopped for good, even for a cheaper call
        gateway.complete(request(max_tokens=1), CallKey("f", 0))
    assert backend.calls == 2
    stats = gateway.stats()
    assert stats.stopped_at_budget and stats.calls == 2
    assert stats.spent_usd == pytest.approx(2 * cost)


def test_calls_in_flight_count_against_the_budget() -> None:
    """Two calls at once where the cap holds one: the second is refused before it starts."""
    release = threading.Event()
    started = threading.Event()

    class Slow(Priced):
        def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
            started.set()
            release.wait(10)
            return super().complete(request, key)

    estimate = Budget(1.0, {"m": PRICE}).estimate(request())
    gateway = Gateway(Slow(), budget=Budget(1.5 * estimate, {"m": PRICE}))
    first = threading.Thread(target=gateway.complete, args=(request(), CallKey("a", 0)))
    first.start()
    assert started.wait(10)
    with pytest.raises(BudgetExhausted, match="in flight"):
        gateway.complete(request(), CallKey("b", 0))
    release.set()
    first.join()


def test_replayed_answers_spend_nothing() -> None:
    gateway = Gateway(Priced(replayed=True), budget=Budget(1.0, {"m": PRICE}))
    for ordinal in range(50):
        gateway.complete(request(), CallKey("e", ordinal))
    assert gateway.stats().spent_usd == 0.0 and gateway.stats().replayed == 50


def test_what_earlier_invocations_spent_counts() -> None:
    gateway = Gateway(Priced(), budget=Budget(1.0, {"m": PRICE}), spent_usd=1.0)
    with pytest.raises(BudgetExhausted):
        gateway.complete(request(), CallKey("e", 0))


def test_a_budget_needs_a_price_for_every_litellm_model() -> None:
    plan = GatewayPlan(BackendSpec(kind="litellm"), models=("openai/gpt-4o", "openai/unpriced"),
                       max_cost_usd=1.0)
    with pytest.raises(ConfigError, match="no price for model 'openai/unpriced'.*llm.prices"):
        plan.budget()
    priced = GatewayPlan(BackendSpec(kind="litellm", prices={"openai/unpriced": (1.0, 2.0)}),
                         models=("openai/gpt-4o", "openai/unpriced"), max_cost_usd=1.0)
    budget = priced.budget()
    assert budget is not None and budget.prices["openai/unpriced"] == Price(1e-6, 2e-6)
    assert budget.prices["openai/gpt-4o"].prompt > 0  # from litellm's price map
    replay = GatewayPlan(BackendSpec(kind="replay", cassette=Path("c.jsonl")),
                         models=("openai/unpriced",), max_cost_usd=1.0)
    assert replay.budget() is None  # replay never spends


class Failing:
    name = "failing"

    def __init__(self, error: Exception) -> None:
        self.error = error

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        raise self.error


@pytest.mark.parametrize("error", [
    BudgetExhausted("the run's budget is reached"),
    ReplayMissError("replay miss: no answer"),
    LLMError("model 'm' failed after 3 attempts"),
])
def test_the_socket_carries_answers_and_the_error_class(error: Exception) -> None:
    echo = GatewayServer(EchoBackend())
    failing = GatewayServer(Failing(error))
    try:
        response = GatewayClient(echo.address).complete(user_request("hi"), CallKey("ep", 3))
        assert response.content == "echo ep#3: hi" and response.cost_usd == 0.05
        with pytest.raises(type(error)) as raised:
            GatewayClient(failing.address).complete(user_request("hi"), CallKey("ep", 0))
        assert type(raised.value) is type(error) and str(raised.value) == str(error)
    finally:
        echo.close()
        failing.close()


def test_a_client_without_the_key_is_refused() -> None:
    server = GatewayServer(EchoBackend())
    try:
        wrong = server.address.__class__(server.address.path, b"x" * 32, "echo")
        with pytest.raises(LLMError, match="gateway"):
            GatewayClient(wrong).complete(user_request("hi"), CallKey("ep", 0))
    finally:
        server.close()


def test_the_socket_serves_threads_side_by_side() -> None:
    """64 threads of one client, each with its own connection, all answered correctly."""
    gate = threading.Barrier(64, timeout=30)

    class Waiting(EchoBackend):
        def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
            gate.wait()  # every call is in flight at once, or this times out
            return super().complete(request, key)

    server = GatewayServer(Waiting())
    client = GatewayClient(server.address)
    answers: dict[int, str | None] = {}

    def ask(i: int) -> None:
        answers[i] = client.complete(user_request(f"q{i}"), CallKey(f"e{i}", 0)).content

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(64)]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(60)
    finally:
        server.close()
    assert answers == {i: f"echo e{i}#0: q{i}" for i in range(64)}


class Scripted:
    """Raises the listed errors in turn (None: answers), then answers; counts calls."""

    name = "scripted-failures"

    def __init__(self, *outcomes: Exception | None, wait: threading.Event | None = None) -> None:
        self.outcomes = list(outcomes)
        self.calls = 0
        self.wait = wait

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        self.calls += 1
        if self.wait is not None:
            self.wait.wait(10)
        outcome = self.outcomes.pop(0) if self.outcomes else None
        if outcome is not None:
            raise outcome
        return Priced().complete(request, key)


def test_the_breaker_opens_after_n_failures_in_a_row_and_a_success_resets_the_count() -> None:
    down = LLMError("HTTP 503: the provider is down")
    backend = Scripted(down, down, None, down, down, down)
    gateway = Gateway(backend, breaker=CircuitBreaker(3))
    for ordinal in range(5):  # two failures, an answer, two failures
        try:
            gateway.complete(request(), CallKey("e", ordinal))
        except LLMError as exc:
            assert not isinstance(exc, CircuitOpen)
    with pytest.raises(CircuitOpen, match="3 model calls in a row failed.*provider is down"):
        gateway.complete(request(), CallKey("e", 5))
    assert gateway.stats().breaker_open is not None
    with pytest.raises(CircuitOpen):
        gateway.complete(request(), CallKey("e", 6))
    assert backend.calls == 6  # the call after it opened never reached the provider


def test_the_breaker_opens_at_once_on_a_rejected_key_and_ignores_the_requests_own_faults(
) -> None:
    quiet = Scripted(ReplayMissError("no answer recorded"), LLMRequestRefused("too long"),
                     ReplayMissError("no answer recorded"), None)
    gateway = Gateway(quiet, breaker=CircuitBreaker(2))
    for ordinal in range(4):
        with contextlib.suppress(LLMError):
            gateway.complete(request(), CallKey("e", ordinal))
    assert gateway.stats().breaker_open is None
    keyless = Gateway(Scripted(LLMAuthError("authentication failed (HTTP 401)")),
                      breaker=CircuitBreaker(5))
    with pytest.raises(CircuitOpen, match="rejected the key.*HTTP 401"):
        keyless.complete(request(), CallKey("e", 0))
    never = Gateway(Scripted(*[LLMError("down")] * 10), breaker=CircuitBreaker(0))
    for ordinal in range(10):
        with pytest.raises(LLMError) as info:
            never.complete(request(), CallKey("e", ordinal))
        assert not isinstance(info.value, CircuitOpen)


def test_the_gateway_counts_each_episodes_model_time_and_keeps_its_calls() -> None:
    release = threading.Event()
    gateway = Gateway(Scripted(wait=release))
    worker = threading.Thread(target=gateway.complete, args=(request(), CallKey("slow", 0)))
    worker.start()
    time.sleep(0.3)
    assert gateway.model_seconds("slow") >= 0.3  # a call in progress counts
    assert gateway.model_seconds("other") == 0.0
    release.set()
    worker.join()
    waited = gateway.model_seconds("slow")
    time.sleep(0.1)
    assert gateway.model_seconds("slow") == waited  # no call, no time
    (call,) = gateway.take("slow")
    assert call.response.usage.prompt_tokens == 100 and call.caller == LEDGER_CALLER
    assert gateway.take("slow") == [] and gateway.model_seconds("slow") == 0.0
