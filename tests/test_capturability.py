"""LIPM capturability bounds against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from wbc_push.capturability import (
    bound_delta_v,
    capture_distance,
    convex_hull,
    distance_to_edge,
    lipm_omega,
)

SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def test_omega():
    assert lipm_omega(0.981, gravity=9.81) == pytest.approx(np.sqrt(10.0))
    with pytest.raises(ValueError):
        lipm_omega(0.0)


@pytest.mark.parametrize(("point", "deg", "expected"), [
    ((0.0, 0.0), 0.0, 1.0), ((0.0, 0.0), 45.0, np.sqrt(2.0)), ((0.5, 0.0), 180.0, 1.5), ((0.5, 0.2), 90.0, 0.8),
])
def test_distance_to_edge_of_square(point, deg, expected):
    assert distance_to_edge(np.array(point), np.deg2rad(deg), SQUARE) == pytest.approx(expected)


def test_hull_of_two_feet_is_their_outline():
    left = np.array([[-0.05, 0.1], [0.12, 0.1], [0.12, 0.15], [-0.05, 0.15]])
    right = left * [1, -1]
    hull = convex_hull(np.vstack([left, right]))
    assert len(hull) == 4
    assert distance_to_edge(np.zeros(2), np.deg2rad(90), hull) == pytest.approx(0.15)
    assert distance_to_edge(np.zeros(2), 0.0, hull) == pytest.approx(0.12)


def test_bounds_by_hand():
    omega = 3.0
    assert bound_delta_v(0.1, omega) == pytest.approx(0.3)
    # d_1 = r + l e^{-ω Δt}; d_2 adds l e^{-2 ω Δt}
    assert capture_distance(0.1, 0.4, omega, 0.5, 1) == pytest.approx(0.1 + 0.4 * np.exp(-1.5))
    assert bound_delta_v(0.1, omega, 0.4, 0.5, 2) == pytest.approx(
        3.0 * (0.1 + 0.4 * (np.exp(-1.5) + np.exp(-3.0))))
