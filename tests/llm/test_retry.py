"""The retry loop and Retry-After parsing, with a recorded sleep instead of real waiting."""

from __future__ import annotations

import random
from datetime import datetime, timezone

import pytest

from capbench.core.errors import LLMError
from capbench.llm.retry import Failure, RetryPolicy, call_with_retries, parse_retry_after

NOW = datetime(2026, 1, 1, 12, 0, 0, tzinfo=timezone.utc)


@pytest.mark.parametrize(
    ("headers", "seconds"),
    [
        ({"Retry-After": "3"}, 3.0),
        ({"retry-after": "0.25"}, 0.25),
        ({"retry-after-ms": "1500", "Retry-After": "9"}, 1.5),
        ({"Retry-After": "Thu, 01 Jan 2026 12:00:07 GMT"}, 7.0),
        ({"Retry-After": "Thu, 01 Jan 2026 11:00:00 GMT"}, 0.0),
        ({"Retry-After": "soon"}, None),
        ({}, None),
        (None, None),
    ],
)
def test_retry_after_parses_seconds_and_http_dates(
    headers: dict[str, str] | None, seconds: float | None
) -> None:
    assert parse_retry_after(headers, now=NOW) == seconds


def test_backoff_grows_exponentially_with_jitter_and_a_cap() -> None:
    policy = RetryPolicy(base_delay_s=1.0, max_delay_s=10.0, jitter=0.5)
    rng = random.Random(0)
    for retry, full in enumerate([1.0, 2.0, 4.0, 8.0, 10.0, 10.0]):
        delay = policy.delay(retry, None, rng)
        assert full * 0.5 <= delay <= full
    assert policy.delay(0, 4.5, rng) == 4.5  # the server's wish replaces the backoff
    assert policy.delay(0, 3600.0, rng) == 10.0


class Flaky:
    """Fails `failures` times with the given kind, then answers."""

    def __init__(self, failures: int, retryable: bool = True) -> None:
        self.failures, self.retryable, self.attempts = failures, retryable, 0

    def __call__(self) -> str:
        self.attempts += 1
        if self.attempts <= self.failures:
            raise RuntimeError(f"attempt {self.attempts} failed")
        return "answer"

    def classify(self, exc: Exception) -> Failure:
        return Failure(str(exc), self.retryable, retry_after_s=0.5 if self.attempts == 1 else None)


def run(flaky: Flaky, sleeps: list[float], max_retries: int = 3) -> str:
    policy = RetryPolicy(max_retries=max_retries, base_delay_s=0.1, jitter=0.0)
    return call_with_retries(flaky, policy=policy, classify=flaky.classify,
                             what="model 'm'", sleep=sleeps.append)


def test_transient_failures_are_retried_with_the_planned_delays() -> None:
    sleeps: list[float] = []
    assert run(Flaky(failures=3), sleeps) == "answer"
    assert sleeps == [0.5, 0.2, 0.4]  # Retry-After first, then backoff for retries 1 and 2


def test_exhausted_retries_raise_an_unchained_llm_error() -> None:
    with pytest.raises(LLMError, match=r"model 'm' failed after 3 attempts: attempt 3") as caught:
        run(Flaky(failures=5), [], max_retries=2)
    assert caught.value.__cause__ is None and caught.value.__context__ is None


def test_permanent_failures_are_not_retried() -> None:
    sleeps: list[float] = []
    flaky = Flaky(failures=1, retryable=False)
    with pytest.raises(LLMError, match=r"failed \(not retried\): attempt 1 failed"):
        run(flaky, sleeps)
    assert flaky.attempts == 1 and sleeps == []
