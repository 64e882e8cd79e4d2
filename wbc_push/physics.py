"""Physical constants and the small numeric helpers every stage shares."""

from __future__ import annotations

import math

GRAVITY = 9.81   # m/s², the value every model and bound of this package uses


def low_pass_alpha(cutoff_hz: float, period: float) -> float:
    """The gain α of a first-order low-pass sampled every `period`, y ← y + α (u − y), with its −3 dB point
    at `cutoff_hz`: α = 1 − e^{−2π f T}."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period)


def time_constant_alpha(time_constant: float, period: float) -> float:
    """The same filter given by its time constant τ: α = 1 − e^{−T/τ}."""
    return 1.0 - math.exp(-period / time_constant)
