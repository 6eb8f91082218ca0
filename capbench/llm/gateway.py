"""The LLM gateway: the one place a run's model calls go through (docs/architecture.md).

It lives in the runner process (a Ray actor under the Ray executor) and owns what must be
owned once per run: the backend (so litellm or the openai client, and the provider key,
live only here), the per-model cap on concurrent requests (inside the backend, now one
process's threads), the cassette as its single writer, cost accounting and the budget.
Workers reach it through `capbench.llm.gateway_socket`. It is thread-safe: each episode in flight
calls it from its own thread.

The budget (`llm.max_cost_usd`) is checked before every call that would reach a provider:
a call starts only while spent + the estimated cost of the calls in flight + its own
estimate stays within the cap. The first call refused stops the gateway for good
(`BudgetExhausted` for that call and every later one), so a run ends cleanly at the budget
instead of trickling on with small calls.

The circuit breaker (`llm.stop_after_failed_calls`) stops the gateway the same way when
the provider keeps failing: that many calls in a row failed after their retries, or one
was refused its key (401/403), and every later call gets `CircuitOpen` carrying the
provider's message. A replay miss or a request the provider refused as malformed is the
request's problem, not the provider's, and does not count.

Per episode it also keeps the calls answered and the seconds spent waiting on the model
(`EpisodeLedger`): the executor reads them to leave model time out of an episode's
wall-clock limit and to record what an episode it had to cut off had spent.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

from capbench.core.errors import (
    BudgetExhausted,
    CircuitOpen,
    LLMAuthError,
    LLMError,
    LLMRequestRefused,
    ReplayMissError,
)
from capbench.llm.base import (
    PROVIDER_KINDS,
    BackendSpec,
    CallKey,
    CallLog,
    LLMBackend,
    LLMRequest,
    LLMResponse,
)
from capbench.llm.pricing import Price, estimate_tokens, require_prices

# Completion tokens assumed for a call without max_tokens, before any answer was seen.
DEFAULT_COMPLETION_ESTIMATE = 1024
# Failures that are the request's or the run's own, not the provider's: the breaker skips them.
_NOT_PROVIDER_FAILURES = (BudgetExhausted, CircuitOpen, LLMRequestRefused, ReplayMissError)
# The caller an episode's calls get in a record the runner wrote for it (it was cut off
# before it could send its own trace).
LEDGER_CALLER = "(from the run's gateway)"


@dataclass(frozen=True)
class GatewayStats:
    """What the gateway did: calls answered, USD spent on new (not replayed) calls."""

    calls: int
    replayed: int
    spent_usd: float
    stopped_at_budget: bool
    breaker_open: str | None = None  # why the circuit breaker opened


class CircuitBreaker:
    """Opens after `limit` provider failures in a row (None or 0: never), or at once on a
    rejected key; a success closes the count again."""

    def __init__(self, limit: int | None) -> None:
        self.limit = limit or None
        self.in_a_row = 0
        self.open_reason: str | None = None

    def check(self) -> None:
        if self.open_reason is not None:
            raise CircuitOpen(self.open_reason)

    def success(self) -> None:
        self.in_a_row = 0

    def failure(self, exc: LLMError) -> str | None:
        """Count a failed call; the reason the breaker opened, if it just did."""
        if isinstance(exc, _NOT_PROVIDER_FAILURES) or self.open_reason is not None:
            return None
        self.in_a_row += 1
        if isinstance(exc, LLMAuthError):
            self.open_reason = f"the run stopped: the provider rejected the key ({exc})"
        elif self.limit is not None and self.in_a_row >= self.limit:
            self.open_reason = (f"the run stopped: {self.in_a_row} model calls in a row failed "
                                f"after their retries (llm.stop_after_failed_calls); the last: "
                                f"{exc}")
        return self.open_reason


@dataclass
class EpisodeLedger:
    """One episode's calls as the gateway answered them, and its time waiting on them."""

    calls: list[CallLog] = field(default_factory=list)
    waiting: int = 0
    since: float = 0.0
    waited_s: float = 0.0

    def model_seconds(self, now: float) -> float:
        return self.waited_s + (now - self.since if self.waiting else 0.0)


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
                 spent_usd: float = 0.0, breaker: CircuitBreaker | None = None) -> None:
        self.backend = backend
        self.budget = budget
        self.breaker = breaker or CircuitBreaker(None)
        self._lock = threading.Lock()
        self._calls = 0
        self._replayed = 0
        self._spent_usd = spent_usd
        self._ledgers: dict[str, EpisodeLedger] = {}

    @property
    def name(self) -> str:
        return self.backend.name

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        reserved = 0.0
        with self._lock:
            self.breaker.check()
            if self.budget is not None:
                reserved = self.budget.reserve(request, self._spent_usd)
            ledger = self._ledgers.setdefault(key.episode_id, EpisodeLedger())
            if not ledger.waiting:
                ledger.since = time.monotonic()
            ledger.waiting += 1
        response: LLMResponse | None = None
        opened: str | None = None
        try:
            response = self.backend.complete(request, key)
        except LLMError as exc:
            with self._lock:
                opened = self.breaker.failure(exc)
            if opened is not None:
                raise CircuitOpen(opened) from None
            raise
        finally:
            with self._lock:
                ledger.waiting -= 1
                if not ledger.waiting:
                    ledger.waited_s += time.monotonic() - ledger.since
                if self.budget is not None:
                    self.budget.settle(reserved, response)
                if response is not None:
                    self.breaker.success()
                    ledger.calls.append(CallLog(LEDGER_CALLER, request, response))
                    self._calls += 1
                    self._replayed += response.replayed
                    if not response.replayed and response.cost_usd is not None:
                        self._spent_usd += response.cost_usd
        return response

    def model_seconds(self, episode_id: str) -> float:
        """Seconds the episode has waited on the model so far, a call in progress included."""
        with self._lock:
            ledger = self._ledgers.get(episode_id)
            return 0.0 if ledger is None else ledger.model_seconds(time.monotonic())

    def take(self, episode_id: str) -> list[CallLog]:
        """The episode's answered calls, forgetting it (call once it has been reported)."""
        with self._lock:
            ledger = self._ledgers.pop(episode_id, None)
        return [] if ledger is None else ledger.calls

    def stats(self) -> GatewayStats:
        with self._lock:
            stopped = self.budget is not None and self.budget.stopped
            return GatewayStats(self._calls, self._replayed, self._spent_usd, stopped,
                                self.breaker.open_reason)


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
    stop_after_failed_calls: int | None = None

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
        return Gateway(build_backend(self.spec), budget=budget, spent_usd=self.spent_usd,
                       breaker=CircuitBreaker(self.stop_after_failed_calls))
