"""Clocks the runner can run on: the process's monotonic clock, or a manual one for tests and lock-step runs."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic clock."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return at or after `t` (at once if it has passed)."""
        ...


class MonotonicClock:
    """`time.monotonic` (CLOCK_MONOTONIC on Linux: shared by every process of the machine, so stamps made by
    one process are comparable in another) and `time.sleep`."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)


class ManualClock:
    """A clock that moves only when told: `sleep_until(t)` jumps to t, `advance(dt)` moves on by dt, and every
    `now()` moves it on by `read_cost` first (a way to give each tick a known compute time in tests)."""

    def __init__(self, start: float = 0.0, read_cost: float = 0.0) -> None:
        self.t, self.read_cost = float(start), float(read_cost)

    def now(self) -> float:
        self.t += self.read_cost
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)
