"""The LLM gateway: the one place a run's model calls go through (docs/architecture.md).

It lives in the runner process (a Ray actor under the Ray executor) and owns what must be
owned once per run: the backend (so litellm or the openai client, and the provider key,
live only here), the per-model cap on concurrent requests (inside the backend, now one
process's threads), the cassette as its single writer, cost accounting and the budget.
Workers reach it through `capbench.llm.remote`. It is thread-safe: each episode in flight
calls it from its own thread.

The budget (`llm.max_cost_usd`) is checked before every call that would reach a provider:
a call starts only while spent + the estimated cost of the calls in flight + its own
estimate stays within the cap. The first call refused stops the gateway for good
(`BudgetExhausted` for that call and every later one), so a run ends cleanly at the budget
instead of trickling on with small calls.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

from capbench.errors import BudgetExhausted
from capbench.llm.base import (
    PROVIDER_KINDS,
    BackendSpec,
    CallKey,
    LLMBackend,
    LLMRequest,
    LLMResponse,
)
from capbench.llm.pricing import Price, estimate_tokens, require_prices

# Completion tokens assumed for a call without max_tokens, before any answer was seen.
DEFAULT_COMPLETION_ESTIMATE = 1024


@dataclass(frozen=True)
class GatewayStats:
    """What the gateway did: calls answered, USD spent on new (not replayed) calls."""

    calls: int
    replayed: int
    spent_usd: float
    stopped_at_budget: bool


class Budget:
    """A spending cap in USD, with reservations for calls in flight."""

    def __init__(self, cap_usd: float, prices: Mapping[str, Price]) -> None:
        self.cap_usd = cap_usd
        self.prices = dict(prices)
        self.reserved_usd = 0.0
        self.stopped = False
        self._completion_estimate = DEFAULT_COMPLETION_ESTIMATE

    def estimate(self, request: LLMRequest) -> float:
        price = self.prices[request.model]
        prompt = estimate_tokens([request.messages, request.tools])
        completion = request.max_tokens or self._completion_estimate
        return price.cost(prompt, completion)

    def reserve(self, request: LLMRequest, spent_usd: float) -> float:
        """Reserve the call's estimated cost, or raise `BudgetExhausted` (and stop for good)."""
        estimate = self.estimate(request)
        if not self.stopped and spent_usd + self.reserved_usd + estimate > self.cap_usd:
            self.stopped = True
        if self.stopped:
            raise BudgetExhausted(
                f"the run's budget of ${self.cap_usd:.4f} is reached (spent "
                f"${spent_usd:.4f}, ${self.reserved_usd:.4f} in flight); no new model calls"
            )
        self.reserved_usd += estimate
        return estimate

    def settle(self, reserved: float, response: LLMResponse | None) -> None:
        """Release a reservation; a real answer teaches the completion estimate."""
        self.reserved_usd -= reserved
        if response is None or response.replayed:
            return
        self._completion_estimate = max(self._completion_estimate,
                                        response.usage.completion_tokens)


class Gateway:
    """Answers `LLMRequest`s for the whole run through one backend, under the budget.

    `spent_usd` is what earlier invocations of the same run directory already spent: the
    budget covers the run, not one invocation, so a resume with the same cap stops at once.
    """

    def __init__(self, backend: LLMBackend, *, budget: Budget | None = None,
                 spent_usd: float = 0.0) -> None:
        self.backend = backend
        self.budget = budget
        self._lock = threading.Lock()
        self._calls = 0
        self._replayed = 0
        self._spent_usd = spent_usd

    @property
    def name(self) -> str:
        return self.backend.name

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        reserved = 0.0
        if self.budget is not None:
            with self._lock:
                reserved = self.budget.reserve(request, self._spent_usd)
        response: LLMResponse | None = None
        try:
            response = self.backend.complete(request, key)
        finally:
            with self._lock:
                if self.budget is not None:
                    self.budget.settle(reserved, response)
                if response is not None:
                    self._calls += 1
                    self._replayed += response.replayed
                    if not response.replayed and response.cost_usd is not None:
                        self._spent_usd += response.cost_usd
        return response

    def stats(self) -> GatewayStats:
        with self._lock:
            stopped = self.budget is not None and self.budget.stopped
            return GatewayStats(self._calls, self._replayed, self._spent_usd, stopped)


@dataclass(frozen=True)
class GatewayPlan:
    """What the gateway is built from, wherever it runs (picklable, for a Ray actor).

    `models` are every model the config may ask for (the budget needs each one's price);
    `spent_usd` is what earlier invocations of this run directory spent.
    """

    spec: BackendSpec
    models: tuple[str, ...]
    max_cost_usd: float | None = None
    spent_usd: float = 0.0

    def budget(self) -> Budget | None:
        """The budget; a `ConfigError` for an unpriced model. Replay never spends."""
        if self.max_cost_usd is None or self.spec.kind == "replay":
            return None
        models = list(self.models)
        if self.spec.kind in PROVIDER_KINDS:
            prices = require_prices(models, self.spec.prices,
                                    litellm_map=self.spec.kind == "litellm")
        else:
            prices = dict.fromkeys(models, Price(0.0, 0.0))
        return Budget(self.max_cost_usd, prices)

    def warm_up(self) -> None:
        """Start importing litellm in the background (seconds of CPU), so that it overlaps
        the workers' start-up instead of delaying the first call."""
        if self.spec.kind == "litellm":
            from capbench.llm.litellm_backend import import_litellm

            # Not a daemon: a run that ends first (all answers cached) waits for the import at
            # exit; killing a thread mid-import aborts the interpreter (native extensions).
            threading.Thread(target=import_litellm, name="import-litellm").start()

    def build(self) -> Gateway:
        from capbench.llm import build_backend

        budget = self.budget()
        return Gateway(build_backend(self.spec), budget=budget, spent_usd=self.spent_usd)
