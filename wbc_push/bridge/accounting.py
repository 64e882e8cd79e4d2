"""What the runner's ticks cost and how fresh their states were: kept per tick, summarised on exit.

A tick is due at t₀ + k·T. Its compute time runs from its start to the command written (the transport's
read and write and `controller.step`, which is also kept alone); its lateness is how
long after its due time it started. A tick is a deadline miss when its command is written after its period
ended (t₀ + (k + 1)·T), and every due tick the loop skipped because it was that late is one too. The state
age is now − the state's send stamp, at the moment the command computed from it is written (one clock on
one machine: the robot process stamps with CLOCK_MONOTONIC).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def summary(values: list[float], scale: float = 1e3) -> dict:
    """Count, median, p99 and max of `values` times `scale` (milliseconds by default); None when empty."""
    if not values:
        return {"count": 0, "median": None, "p99": None, "max": None}
    arr = np.asarray(values) * scale
    return {"count": int(arr.size), "median": float(np.median(arr)), "p99": float(np.percentile(arr, 99)),
            "max": float(arr.max())}


@dataclass
class Accounting:
    """Per-tick records of the runner (see the module)."""

    period: float
    ticks: int = 0
    deadline_misses: int = 0
    skipped_ticks: int = 0
    compute_s: list[float] = field(default_factory=list)
    lateness_s: list[float] = field(default_factory=list)
    state_age_s: list[float] = field(default_factory=list)
    ticks_without_state: int = 0
    controller_s: list[float] = field(default_factory=list)   # controller.step alone, per tick it ran
    housekeeping_s: list[float] = field(default_factory=list)  # after the command, before the next tick (gc)

    def tick(self, lateness: float, compute: float, missed: bool, state_age: float | None) -> None:
        self.ticks += 1
        self.lateness_s.append(lateness)
        self.compute_s.append(compute)
        if missed:
            self.deadline_misses += 1
        if state_age is None:
            self.ticks_without_state += 1
        else:
            self.state_age_s.append(state_age)

    def skip(self, n: int) -> None:
        self.skipped_ticks += n
        self.deadline_misses += n

    def as_dict(self) -> dict:
        due = self.ticks + self.skipped_ticks
        return {"period_ms": self.period * 1e3, "ticks": self.ticks, "skipped_ticks": self.skipped_ticks,
                "deadline_misses": self.deadline_misses,
                "deadline_miss_fraction": self.deadline_misses / due if due else 0.0,
                "ticks_without_fresh_state": self.ticks_without_state,
                "compute_ms": summary(self.compute_s), "controller_step_ms": summary(self.controller_s),
                "housekeeping_ms": summary(self.housekeeping_s),
                "lateness_ms": summary(self.lateness_s),
                "state_age_ms": summary(self.state_age_s)}
