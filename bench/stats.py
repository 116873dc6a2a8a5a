"""Statistics of success rates: binomial intervals, the spread across training seeds, pooled curves."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any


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


def across_seeds(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and standard deviation of the per-seed success rates, and the pooled count's Wilson interval.

    Args:
        per_seed: one policy's test results per training seed (bench.probes.describe's keys).

    Returns:
        The method's entry of results.json, its per-seed results under "seeds".
    """
    rate, std = mean_std([r["success_rate"] for r in per_seed])
    k, n = sum(r["successes"] for r in per_seed), sum(r["episodes"] for r in per_seed)
    return {
        "success_rate_mean": rate,
        "success_rate_std": std,
        "pooled_successes": k,
        "pooled_episodes": n,
        "pooled_success_rate": k / n,
        "pooled_wilson95": list(wilson_interval(k, n)),
        "mean_final_error_mean": statistics.fmean(r["mean_final_error"] for r in per_seed),
        "seeds": per_seed,
    }


def versus(dagger: dict[str, Any], bc: dict[str, Any]) -> dict[str, Any]:
    """DAgger's mean success rate minus BC's, and whether that is inside the noise of training seeds.

    The difference is inside the noise unless it exceeds the sum of the two methods' standard
    deviations across seeds (their mean +- std bands do not overlap); with one seed the spread
    is unknown and inside_noise is None.

    Args:
        dagger: a DAgger method's across_seeds result.
        bc: behaviour cloning's across_seeds result.
    """
    difference = dagger["success_rate_mean"] - bc["success_rate_mean"]
    stds = (dagger["success_rate_std"], bc["success_rate_std"])
    spread = None if None in stds else sum(stds)
    return {
        "difference": difference,
        "seed_spread": spread,
        "inside_noise": None if spread is None else abs(difference) <= spread,
    }


def pool_curves(curves: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per iteration: successes pooled over the seeds' curves, with a Wilson interval, and mean MSEs.

    Args:
        curves: one curve per training seed, each a row per scored iteration, the same iterations in each.
    """
    pooled = []
    for rows in zip(*curves, strict=True):
        k, n = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
        pooled.append(
            {
                "iteration": rows[0]["iteration"],
                "expert_labels": rows[0]["expert_labels"],
                "successes": k,
                "episodes": n,
                "success_rate": k / n,
                "wilson95": list(wilson_interval(k, n)),
                "mse_expert_states": statistics.fmean(r["mse_expert_states"] for r in rows),
                "mse_own_states": statistics.fmean(r["mse_own_states"] for r in rows),
                "per_seed": list(rows),
            }
        )
    return pooled
