"""Small statistics for success rates: binomial intervals and the spread across training seeds."""

from __future__ import annotations

import math
from collections.abc import Sequence


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson, 1927).

    Unlike the normal approximation p +- z sqrt(p (1 - p) / n), it stays inside [0, 1] and does
    not collapse to a point at 0/n or n/n, which are common success counts here.

    Args:
        successes: number of successes k, 0 <= k <= n.
        n: number of trials, >= 1.
        z: standard normal quantile; 1.96 gives a 95% interval.

    Returns:
        (low, high).
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes}/{n}")
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denominator
    # At k = 0 and k = n the bound is exactly 0 or 1; rounding would put it just inside.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    """Mean and sample standard deviation (n - 1 in the denominator); the deviation is None for one value."""
    if not values:
        raise ValueError("need at least one value")
    mean = sum(values) / len(values)
    if len(values) == 1:
        return mean, None
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))
