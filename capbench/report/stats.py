"""Interval and test statistics for success rates, in pure Python (no scipy).

At n = 15 per cell a normal-approximation interval is badly wrong near 0 % and 100 %,
so cells carry the Wilson score interval. Two strategies run on the same episodes are
compared with the exact (binomial) McNemar test on the discordant pairs, which is the
right test for paired binary outcomes at small n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Z_95 = 1.959963984540054  # the 0.975 quantile of the standard normal


@dataclass(frozen=True)
class Interval:
    """A two-sided confidence interval on a proportion, both ends in [0, 1]."""

    low: float
    high: float


def wilson_interval(successes: int, n: int, z: float = Z_95) -> Interval | None:
    """The Wilson score interval for `successes` out of `n`; None when n is 0."""
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes}/{n}")
    if n == 0:
        return None
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # Clamp the rounding noise at the ends (k = 0 or k = n give exactly 0 or 1).
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(low=low, high=high)


def mcnemar_exact(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar p-value from the two discordant-pair counts.

    `only_first` pairs where only the first run succeeded, `only_second` where only the
    second did. Under the null each discordant pair is a fair coin, so the p-value is
    twice the smaller binomial tail, capped at 1. Computed with exact integers, so it
    holds for any n a run can have.
    """
    if only_first < 0 or only_second < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_first}, {only_second}")
    total = only_first + only_second
    if total == 0:
        return 1.0
    smaller = min(only_first, only_second)
    tail = sum(math.comb(total, i) for i in range(smaller + 1))
    return min(1.0, 2 * tail / 2**total)


def mcnemar_one_sided(wins: int, losses: int) -> float:
    """One-sided exact McNemar p-value that the first run beats the second.

    `wins` are discordant pairs where only the first succeeded, `losses` where only the
    second did. Under the null each discordant pair is a fair coin, so the p-value is the
    chance of at least `wins` heads in `wins + losses` tosses; 1 when nothing is discordant
    (a run equal to its floor is not above it).
    """
    if wins < 0 or losses < 0:
        raise ValueError(f"discordant counts must be >= 0, got {wins}, {losses}")
    total = wins + losses
    return sum(math.comb(total, i) for i in range(wins, total + 1)) / 2**total
