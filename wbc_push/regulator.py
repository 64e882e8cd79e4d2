"""COG angular-momentum regulator, paper §II.B, eq. (7), for pitch and roll.

    M_d θ̈ + B_d θ̇ + K_d θ = T_ext − T_d,   T_d = 0

The rotational state of the robot about its COG is read as an angle θ (roll about +x, pitch about +y) with
M_d θ̇ = L, L the measured centroidal angular momentum (A_g v from the estimated state). Physically
L̇ = T_ext + T_GRF, where T_GRF is the moment of the ground reaction about the COG, which the whole-body
QP chooses. Asking the QP for T_GRF = −B_d θ̇ − K_d θ (its centroidal angular-momentum task) closes eq. (7)
with T_ext the moment the controller does not make: the push. The robot then answers a push's moment as
the mass-damper-spring of Fig. 3, and the upper body is given the orientation θ (its orientation task).
K_d = M_d ω_n², B_d = 2 ζ ω_n M_d from the natural frequency and damping ratio of the task file.

T_COG of eq. (6) is the paper's measure of that moment; `external_torque` maps it to (roll, pitch):
T_COG,x (sagittal) is minus the moment about +y, T_COG,y the moment about +x. It is logged with the
regulator state for comparison with θ̈ (tests/test_regulator.py checks the second-order response).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImpedanceGains:
    inertia: float
    damping: float
    stiffness: float

    @staticmethod
    def from_frequency(inertia: float, natural_frequency_hz: float, damping_ratio: float) -> ImpedanceGains:
        """M_d, B_d = 2ζω_n M_d, K_d = ω_n² M_d."""
        omega = 2.0 * math.pi * natural_frequency_hz
        return ImpedanceGains(inertia, 2.0 * damping_ratio * omega * inertia, omega * omega * inertia)


@dataclass(frozen=True)
class RegulatorOutput:
    angle: np.ndarray                 # θ = (roll about +x, pitch about +y), rad
    rate: np.ndarray                  # θ̇
    momentum_rate: np.ndarray         # world (L̇x, L̇y, 0) asked of the ground reaction: −B θ̇ − K θ
    external_torque: np.ndarray       # T_COG of eq. (6) as (roll, pitch) torques, for logs


def external_torque(cog_moment: np.ndarray) -> np.ndarray:
    """(roll, pitch) torques from T_COG per axis of eq. (6): roll ← T_COG,y, pitch ← −T_COG,x."""
    return np.array([cog_moment[1], -cog_moment[0]])


class AngularMomentumRegulator:
    """Eq. (7) for roll and pitch; `update(dt, L, T_COG)` advances one tick."""

    def __init__(self, gains: ImpedanceGains, max_angle: float, momentum_cutoff_hz: float) -> None:
        self.gains, self.max_angle = gains, max_angle
        self.momentum_cutoff_hz = momentum_cutoff_hz
        self.reset()

    def _alpha(self, dt: float) -> float:
        if dt != self._alpha_dt:
            self._alpha_dt, self._alpha_value = dt, 1.0 - math.exp(-2.0 * math.pi * self.momentum_cutoff_hz * dt)
        return self._alpha_value

    def reset(self) -> None:
        self._alpha_dt, self._alpha_value = -1.0, 1.0
        self.angle = np.zeros(2)
        self.rate = np.zeros(2)
        self._momentum: np.ndarray | None = None

    def update(self, dt: float, momentum: np.ndarray, cog_moment: np.ndarray) -> RegulatorOutput:
        """`momentum`: measured centroidal angular momentum (world x, y, z); `cog_moment`: eq. (6).

        The measured momentum is low-pass filtered (first order) before it defines θ̇: it comes from joint
        velocities, and their noise would otherwise reach the motors through the −B θ̇ term.
        """
        g = self.gains
        measured = np.array([momentum[0], momentum[1]])
        if self._momentum is None:
            self._momentum = measured
        else:
            self._momentum = self._momentum + self._alpha(dt) * (measured - self._momentum)
        self.rate = self._momentum / g.inertia
        self.angle = np.clip(self.angle + dt * self.rate, -self.max_angle, self.max_angle)
        rate = -(g.damping * self.rate + g.stiffness * self.angle)
        return RegulatorOutput(self.angle.copy(), self.rate.copy(), np.array([rate[0], rate[1], 0.0]),
                               external_torque(cog_moment))
