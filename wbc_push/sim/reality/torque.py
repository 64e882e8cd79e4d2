"""Joint torque read like a current-based `tau_est` (the G1 reports the torque its current loop estimates,
not a torque sensor's): per joint

    y_k = y_{k−1} + α (τ_k − y_{k−1}),  α = 1 − exp(−T / τ_c)   (first-order low-pass, T the sample period;
                                                                   τ_c = 0: α = 1, no filter),
    tau_est = s ⊙ y_k + o + n,  n ~ N(0, σ² I) per sample,

with s the per-joint scale error (torque constant), o the per-joint offset (cogging, calibration).
"""

from __future__ import annotations

import math

import numpy as np


def lowpass_alpha(period: float, time_constant: float) -> float:
    """The first-order filter's gain per sample: 1 − exp(−T/τ_c), 1 without a filter."""
    return 1.0 if time_constant <= 0.0 else 1.0 - math.exp(-period / time_constant)


class TorqueSensor:
    """One trial's `tau_est` model (see the module docstring); keeps the filter's state."""

    def __init__(self, scale: np.ndarray, offset: np.ndarray, noise: float, time_constant: float,
                 period: float) -> None:
        self.scale, self.offset, self.noise = np.asarray(scale, float), np.asarray(offset, float), float(noise)
        self.alpha = lowpass_alpha(period, time_constant)
        self.scaled = bool(np.any(self.scale != 1.0))
        self.offset_any = bool(self.offset.any())
        self._y: np.ndarray | None = None

    def read(self, tau: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.alpha < 1.0:
            self._y = np.array(tau, float) if self._y is None else self._y + self.alpha * (tau - self._y)
            out = self._y.copy()
        else:
            out = np.array(tau, float)
        if self.scaled:
            out = self.scale * out
        if self.offset_any:
            out = out + self.offset
        if self.noise > 0.0:
            out = out + rng.normal(0.0, self.noise, out.shape)
        return out
