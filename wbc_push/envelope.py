"""Push-recovery envelopes: the largest ΔV a controller recovers from, found by bisection."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class BisectionResult:
    threshold: float          # largest value seen to succeed
    first_failure: float      # smallest value seen to fail (or `high` if never tried / never failed)
    trials: int


def bisect_threshold(succeeds: Callable[[float], bool], low: float, high: float, tolerance: float,
                     max_trials: int = 30) -> BisectionResult:
    """Largest x in [low, high] with `succeeds(x)`, assuming success is monotone (true below, false above).

    `low` is assumed to succeed and is not tried; `high` is tried first, so an envelope that reaches it is
    reported as `high` rather than silently capped.
    """
    if not low < high or tolerance <= 0:
        raise ValueError(f"need low < high and tolerance > 0, got {low}, {high}, {tolerance}")
    trials = 1
    if succeeds(high):
        return BisectionResult(high, high, trials)
    ok, bad = low, high
    while bad - ok > tolerance and trials < max_trials:
        mid = 0.5 * (ok + bad)
        trials += 1
        if succeeds(mid):
            ok = mid
        else:
            bad = mid
    return BisectionResult(ok, bad, trials)
