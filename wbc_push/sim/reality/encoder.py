"""Joint encoders: q and dq with white noise, q rounded to the encoder's resolution.

    q_meas = δ · round((q + n_q) / δ)   (δ = 0: no rounding),   dq_meas = dq + n_dq,   n ~ N(0, σ²) per sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def quantise(q: np.ndarray, resolution: float) -> np.ndarray:
    """`q` rounded to the nearest multiple of `resolution` (unchanged for a resolution of 0)."""
    return q if resolution <= 0.0 else resolution * np.round(q / resolution)


@dataclass(frozen=True)
class Encoders:
    position_noise: float     # rad (std)
    velocity_noise: float     # rad/s (std)
    resolution: float         # rad

    def read(self, q: np.ndarray, dq: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        if self.position_noise > 0.0:
            q = q + rng.normal(0.0, self.position_noise, q.shape)
        if self.velocity_noise > 0.0:
            dq = dq + rng.normal(0.0, self.velocity_noise, dq.shape)
        return quantise(q, self.resolution), dq
