"""The angular-momentum regulator, eq. (7): gains, axis mapping, and the closed loop's step response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbc_push.regulator import AngularMomentumRegulator, ImpedanceGains, external_torque


def test_gains_from_frequency_and_damping():
    g = ImpedanceGains.from_frequency(2.0, 1.0, 0.7)
    omega = 2 * math.pi
    assert g.stiffness == pytest.approx(2.0 * omega**2)
    assert g.damping == pytest.approx(2 * 0.7 * omega * 2.0)


def test_axis_mapping():
    # T_COG,x is minus the moment about +y (pitch); T_COG,y is the moment about +x (roll)
    assert external_torque(np.array([3.0, 5.0])) == pytest.approx([5.0, -3.0])


@pytest.mark.parametrize("zeta", [0.5, 1.0])
def test_step_response_matches_the_second_order_system(zeta):
    """A constant external moment on a body whose ground moment the regulator sets: θ follows eq. (7)."""
    inertia, fn, dt = 2.0, 1.0, 0.001
    gains = ImpedanceGains.from_frequency(inertia, fn, zeta)
    reg = AngularMomentumRegulator(gains, max_angle=10.0, momentum_cutoff_hz=1e6)  # no filtering here
    torque = np.array([0.0, 1.5])  # a pitch moment about +y
    momentum = np.zeros(3)
    wn = 2 * math.pi * fn
    times, angles = [], []
    for k in range(3000):
        out = reg.update(dt, momentum, np.zeros(2))
        momentum[:2] += dt * (torque + out.momentum_rate[:2])  # L̇ = T_ext + T_GRF, T_GRF as asked
        times.append((k + 1) * dt)
        angles.append(out.angle[1])
    t = np.array(times)
    final = torque[1] / gains.stiffness
    if zeta == 1.0:
        analytic = final * (1 - (1 + wn * t) * np.exp(-wn * t))
    else:
        wd = wn * math.sqrt(1 - zeta**2)
        analytic = final * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    assert np.max(np.abs(np.array(angles) - analytic)) < 0.02 * final
    assert angles[-1] == pytest.approx(final, rel=0.02)
