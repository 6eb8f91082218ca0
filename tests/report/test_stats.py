"""Wilson and exact McNemar against published values and brute-force references."""

from __future__ import annotations

import itertools
import math

import pytest

from capbench.report.stats import Z_95, mcnemar_exact, wilson_interval


def _score_interval_by_search(k: int, n: int, steps: int = 200_000) -> tuple[float, float]:
    """Invert the score test numerically: every p with |k - np| <= z sqrt(np(1-p))."""
    inside = [i / steps for i in range(steps + 1)
              if (k - n * (p := i / steps)) ** 2 <= Z_95**2 * n * p * (1 - p) or k == n * p]
    return inside[0], inside[-1]


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (score, no continuity correction)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_matches_newcombe(k: int, n: int, low: float, high: float) -> None:
    interval = wilson_interval(k, n)
    assert interval is not None
    assert interval.low == pytest.approx(low, abs=5e-5)
    assert interval.high == pytest.approx(high, abs=5e-5)


@pytest.mark.parametrize(("k", "n"), [(0, 15), (1, 15), (7, 15), (12, 15), (14, 15), (15, 15),
                                      (3, 50), (49, 50)])
def test_wilson_matches_score_test_inversion(k: int, n: int) -> None:
    interval = wilson_interval(k, n)
    assert interval is not None
    low, high = _score_interval_by_search(k, n)
    assert interval.low == pytest.approx(low, abs=1e-5)
    assert interval.high == pytest.approx(high, abs=1e-5)


def test_wilson_edges() -> None:
    assert wilson_interval(0, 0) is None
    full = wilson_interval(15, 15)
    assert full is not None and full.high == 1.0 and full.low < 1.0
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def _mcnemar_by_enumeration(b: int, c: int) -> float:
    """Enumerate every assignment of the b + c discordant pairs under a fair coin; sum the
    probability of those at least as far from an even split as the observed one."""
    n = b + c
    observed = abs(b - n / 2)
    extreme = sum(1 for flips in itertools.product((0, 1), repeat=n)
                  if abs(sum(flips) - n / 2) >= observed - 1e-12)
    return min(1.0, extreme / 2**n)


@pytest.mark.parametrize(("b", "c"), [(0, 0), (0, 1), (0, 5), (1, 9), (2, 3), (3, 3), (4, 10),
                                      (7, 1), (0, 14)])
def test_mcnemar_matches_enumeration(b: int, c: int) -> None:
    assert mcnemar_exact(b, c) == pytest.approx(_mcnemar_by_enumeration(b, c), rel=1e-12)


def test_mcnemar_known_values() -> None:
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024)
    assert mcnemar_exact(5, 5) == 1.0
    assert mcnemar_exact(9, 1) == mcnemar_exact(1, 9)


def test_mcnemar_large_n_stays_finite() -> None:
    p = mcnemar_exact(500, 600)
    assert 0.0 < p < 0.01 and math.isfinite(p)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)
