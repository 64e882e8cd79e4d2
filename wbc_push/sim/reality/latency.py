"""Latency between the robot and the controller: delayed and jittered, sometimes dropped, state samples, and
delayed, jittered commands.

State: the robot measures once per control period T (sample k at t_k). At tick k the controller gets sample
k − L_k, L_k = round((d_s + j_s u_k) / T), u_k ~ U(0, 1) (a constant delay per trial plus jitter), never one
older than the last it got (a stream keeps its order); with probability p_drop the new sample is lost and it
gets the last one again (the controller rejects it as stale and holds its command). Before the first sample
is old enough it gets the first one. Delays are whole sample periods (the G1's stream: 2 ms).

Commands: a command sent at physics step s reaches the drives at step s + round((d_c + j_c u) / h), h the
physics step, never before one sent earlier; until then the drives hold the last command they got.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


def steps_of(delay: float, period: float) -> int:
    """A delay in whole periods (nearest; 0 for no delay)."""
    return round(delay / period) if delay > 0.0 else 0


class StateStream(Generic[T]):
    """Delivers the samples put in, each late by the trial's delay and jitter, some dropped."""

    def __init__(self, delay: float, jitter: float, drop_probability: float, period: float) -> None:
        self.delay, self.jitter, self.drop, self.period = float(delay), float(jitter), float(drop_probability), period
        self.max_lag = steps_of(self.delay + self.jitter, period)
        self._samples: deque[T] = deque(maxlen=self.max_lag + 1)
        self._k = -1                 # index of the newest sample put in
        self._delivered = -1         # index of the last one delivered
        self._last: T | None = None

    @property
    def active(self) -> bool:
        return self.max_lag > 0 or self.drop > 0.0

    def lag(self, rng: np.random.Generator) -> int:
        jitter = self.jitter * rng.random() if self.jitter > 0.0 else 0.0
        return steps_of(self.delay + jitter, self.period)

    def deliver(self, sample: T, rng: np.random.Generator) -> T:
        """Put in the newest sample; return the one the controller gets now."""
        self._samples.append(sample)
        self._k += 1
        lag = self.lag(rng)
        dropped = self.drop > 0.0 and self._last is not None and rng.random() < self.drop
        if dropped:
            return self._last
        index = max(self._k - lag, self._delivered, 0)
        oldest = self._k - len(self._samples) + 1
        self._delivered = index
        self._last = self._samples[index - oldest]
        return self._last


class CommandQueue(Generic[T]):
    """Commands in flight to the drives: `send` at a physics step, `due` pops what has arrived by a step."""

    def __init__(self, delay: float, jitter: float, physics_step: float) -> None:
        self.delay, self.jitter, self.h = float(delay), float(jitter), physics_step
        self._queue: deque[tuple[int, T]] = deque()
        self._last_due = 0

    @property
    def active(self) -> bool:
        return steps_of(self.delay + self.jitter, self.h) > 0

    def send(self, command: T, step: int, rng: np.random.Generator) -> None:
        jitter = self.jitter * rng.random() if self.jitter > 0.0 else 0.0
        due = max(step + steps_of(self.delay + jitter, self.h), self._last_due)
        self._last_due = due
        self._queue.append((due, command))

    def due(self, step: int) -> T | None:
        """The newest command that has reached the drives by physics step `step` (None: no new one)."""
        arrived = None
        while self._queue and self._queue[0][0] <= step:
            arrived = self._queue.popleft()[1]
        return arrived

    def clear(self) -> None:
        self._queue.clear()
        self._last_due = 0
