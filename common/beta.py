"""Beta schedules: the probability weight of the expert in iteration i (i = 1, 2, ...).

DAgger mixes the expert and the learner as pi_i = beta_i pi* + (1 - beta_i) pi_hat_i.
A schedule is a small callable, ``schedule(i) -> beta_i``, that checks its argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def _check_iteration(i: int) -> None:
    if isinstance(i, bool) or not isinstance(i, int) or i < 1:
        raise ValueError(f"iteration must be an integer >= 1, got {i!r}")


def _check_unit(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")


@dataclass(frozen=True)
class ExponentialBeta:
    """beta_i = base ** (i - 1): the expert alone in iteration 1, then decaying (the report's)."""

    base: float

    def __post_init__(self) -> None:
        _check_unit("beta base", self.base)

    def __call__(self, i: int) -> float:
        _check_iteration(i)
        return float(self.base ** (i - 1))


@dataclass(frozen=True)
class ConstantBeta:
    """beta_i = value for every i (value = 1 is behaviour cloning)."""

    value: float

    def __post_init__(self) -> None:
        _check_unit("beta value", self.value)

    def __call__(self, i: int) -> float:
        _check_iteration(i)
        return float(self.value)


@dataclass(frozen=True)
class LinearBeta:
    """beta falls linearly from `start` at i = 1 to `end` at i = `iterations`, then stays there."""

    start: float
    end: float
    iterations: int

    def __post_init__(self) -> None:
        _check_unit("beta start", self.start)
        _check_unit("beta end", self.end)
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise ValueError(f"linear beta needs iterations >= 1, got {self.iterations!r}")

    def __call__(self, i: int) -> float:
        _check_iteration(i)
        if self.iterations == 1:
            return float(self.end)
        frac = min(i - 1, self.iterations - 1) / (self.iterations - 1)
        return float(self.start + frac * (self.end - self.start))


SCHEDULES = ("exponential", "constant", "linear")


def beta_schedule(kind: str, base: float, iterations: int) -> ExponentialBeta | ConstantBeta | LinearBeta:
    """Build a schedule by name.

    Args:
        kind: "exponential" (base ** (i - 1)), "constant" (base) or "linear" (1 down to base).
        base: the schedule's parameter, in [0, 1].
        iterations: number of DAgger iterations (used by "linear").

    Returns:
        A callable mapping the iteration i >= 1 to beta_i.
    """
    if kind == "exponential":
        return ExponentialBeta(base)
    if kind == "constant":
        return ConstantBeta(base)
    if kind == "linear":
        return LinearBeta(1.0, base, iterations)
    raise ValueError(f"unknown beta schedule {kind!r}; choose one of {', '.join(SCHEDULES)}")
