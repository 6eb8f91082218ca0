"""Our one retry loop for model calls: exponential backoff with jitter, honouring Retry-After;
and the per-model cap on concurrent calls that every backend holds per attempt.

Providers signal transient trouble (429, 5xx, timeouts, dropped connections) and permanent
trouble (bad key, bad request, prompt too long). A `classify` function supplied by the
backend maps an exception to a `Failure`; only retryable failures are retried, and the last
failure surfaces as `LLMError` with a redacted message naming the model and the cause.
"""

from __future__ import annotations

import contextlib
import email.utils
import logging
import random
import threading
import time
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import TypeVar

from capbench.core.errors import LLMAuthError, LLMError, LLMRequestRefused
from capbench.llm.secrets import redact

log = logging.getLogger("capbench.llm")
T = TypeVar("T")


class PerModelCap:
    """At most `limit` calls at once per model (None: no cap), shared by a backend's threads.

    A backend holds it around each attempt, never while a retry waits.
    """

    def __init__(self, limit: int | None) -> None:
        if limit is not None and limit < 1:
            raise ValueError(f"max_concurrency must be at least 1, got {limit}")
        self.limit = limit
        self._slots: dict[str, threading.BoundedSemaphore] = {}
        self._lock = threading.Lock()

    def hold(self, model: str) -> AbstractContextManager[object]:
        if self.limit is None:
            return contextlib.nullcontext()
        with self._lock:
            if model not in self._slots:
                self._slots[model] = threading.BoundedSemaphore(self.limit)
            return self._slots[model]


class RetryingBackend:
    """What the litellm and openai backends are built from: a timeout per request, the
    retry policy, the per-model cap and the config's prices.

    `prices` maps a model string to (USD per million prompt tokens, USD per million
    completion tokens). `max_concurrency` caps concurrent requests per model (None: no cap).
    """

    def __init__(
        self,
        timeout_s: float = 60.0,
        max_retries: int = 5,
        max_concurrency: int | None = None,
        prices: dict[str, tuple[float, float]] | None = None,
        *,
        base_delay_s: float = 1.0,
        max_delay_s: float = 60.0,
    ) -> None:
        self.timeout_s = timeout_s
        self.policy = RetryPolicy(
            max_retries=max_retries, base_delay_s=base_delay_s, max_delay_s=max_delay_s
        )
        self.cap = PerModelCap(max_concurrency)
        self.prices = dict(prices or {})


@dataclass(frozen=True)
class Failure:
    """What went wrong in one attempt, and whether trying again can help."""

    cause: str
    retryable: bool
    retry_after_s: float | None = None
    refused: bool = False  # the provider refused this request itself (400, 422, too long)
    auth: bool = False  # the provider rejected the key (401, 403)


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how patiently to retry.

    The n-th retry waits `base_delay_s * 2**n` (capped at `max_delay_s`) scaled by a random
    factor in [1 - jitter, 1], so workers that failed together do not retry together. A
    server's Retry-After replaces the backoff (capped at `max_delay_s`).
    """

    max_retries: int = 5
    base_delay_s: float = 1.0
    max_delay_s: float = 60.0
    jitter: float = 0.5

    def delay(self, retry: int, retry_after_s: float | None, rng: random.Random) -> float:
        if retry_after_s is not None:
            return min(max(retry_after_s, 0.0), self.max_delay_s)
        backoff = min(self.base_delay_s * 2**retry, self.max_delay_s)
        return backoff * (1.0 - self.jitter * rng.random())


def parse_retry_after(
    headers: Mapping[str, str] | None, now: datetime | None = None
) -> float | None:
    """Seconds to wait from `retry-after-ms` or `Retry-After` (seconds or an HTTP date)."""
    if not headers:
        return None
    lowered = {name.lower(): value for name, value in headers.items()}
    if (ms := lowered.get("retry-after-ms")) is not None:
        try:
            return float(ms) / 1000.0
        except ValueError:
            pass
    value = lowered.get("retry-after")
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return max((when - (now or datetime.now(timezone.utc))).total_seconds(), 0.0)


def call_with_retries(
    attempt: Callable[[], T],
    *,
    policy: RetryPolicy,
    classify: Callable[[Exception], Failure],
    what: str,
    sleep: Callable[[float], None] = time.sleep,
    rng: random.Random | None = None,
) -> T:
    """Run `attempt` until it succeeds, fails permanently, or retries run out.

    `what` names the call in messages (e.g. "model 'openai/gpt-4o'"). The provider's
    exception is not chained onto the `LLMError`: its text may carry secrets.
    """
    rng = rng or random.Random()
    for retry in range(policy.max_retries + 1):
        try:
            return attempt()
        except Exception as exc:  # noqa: BLE001 (classify decides what each failure means)
            failure = classify(exc)
        if not failure.retryable:
            error = (LLMAuthError if failure.auth else
                     LLMRequestRefused if failure.refused else LLMError)
            raise error(redact(f"{what} failed (not retried): {failure.cause}"))
        if retry == policy.max_retries:
            tries = policy.max_retries + 1
            raise LLMError(redact(f"{what} failed after {tries} attempts: {failure.cause}"))
        delay = policy.delay(retry, failure.retry_after_s, rng)
        log.info(redact(f"{what}: {failure.cause}; retrying in {delay:.2f} s"))
        sleep(delay)
    raise AssertionError("unreachable: the loop returns or raises")
