"""N-step capture plans in the LIPM with the legs' limits (`wbc_push.capture_plan`), on the G1's soles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbc_push.capturability import convex_hull, polygon_halfplanes
from wbc_push.capture_plan import capturable_delta_v, nearest_in_polygon, plan_capture
from wbc_push.robot import sole_centre
from wbc_push.stepping import StepLimits
from wbc_push.types import lateral_sign, other_foot

OMEGA = math.sqrt(9.81 / 0.666)
CENTRES = {"left": np.array([0.0, 0.1185]), "right": np.array([0.0, -0.1185])}


@pytest.fixture
def setup(g1, tasks):
    st = tasks.stepping
    limits = StepLimits.of(g1.max_step_length, st)
    polygon = g1.feet[0].sole_polygon - sole_centre(g1.feet[0])

    def sole(centre):
        return np.asarray(centre)[:2] + polygon

    def bound(direction_deg, n, swing=None, time_left=None, earliest=None):
        u = np.array([math.cos(math.radians(direction_deg)), math.sin(math.radians(direction_deg))])
        return capturable_delta_v(np.zeros(2), np.zeros(2), u, OMEGA, lambda xi: plan_capture(
            xi, CENTRES, sole, OMEGA, limits, st.step_time, n, swing, time_left, earliest=earliest))

    return limits, sole, bound, st


def test_the_nearest_point_of_a_sole_is_the_point_itself_inside_and_on_the_edge_outside():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(nearest_in_polygon(np.array([0.3, 0.4]), square), [0.3, 0.4])
    np.testing.assert_allclose(nearest_in_polygon(np.array([2.0, 0.5]), square), [1.0, 0.5])
    np.testing.assert_allclose(nearest_in_polygon(np.array([-1.0, -2.0]), square), [0.0, 0.0])


def test_standing_forward_more_steps_catch_more_and_zero_steps_is_the_ankles_omega_r(setup, g1):
    _, _, bound, _ = setup
    b0, b1, b3 = bound(0.0, 0), bound(0.0, 1), bound(0.0, 3)
    toe = float(g1.feet[0].sole_polygon[:, 0].max() - sole_centre(g1.feet[0])[0])
    assert b0 == pytest.approx(OMEGA * toe, abs=2e-3)
    assert b0 < b1 < b3


def test_standing_a_side_push_is_not_caught_by_any_step_of_the_legs_without_crossing(setup):
    """Pushed toward the left: the left foot carries the robot and cannot step first; the right foot cannot
    land beyond it (the legs would cross). Stepping adds nothing to the ankle's ω r."""
    _, _, bound, _ = setup
    assert bound(90.0, 3) == pytest.approx(bound(90.0, 0), abs=2e-3)
    assert bound(45.0, 3) > bound(45.0, 0) + 0.1                 # a diagonal one: the steps do help


def test_a_plans_steps_alternate_within_the_legs_limits_and_a_caught_plan_ends_inside_the_feet(setup):
    limits, sole, _, st = setup
    xi = np.array([0.32, -0.05])
    plan = plan_capture(xi, CENTRES, sole, OMEGA, limits, st.step_time, 4)
    assert plan.captured and 1 <= len(plan.steps) <= 4
    feet = dict(CENTRES)
    for first, second in zip(plan.steps, plan.steps[1:], strict=False):
        assert second.foot == other_foot(first.foot) and second.duration == st.step_time
    for step in plan.steps:
        stance = feet[other_foot(step.foot)]
        dx, dy = step.centre - stance
        assert abs(dx) <= limits.max_length + 1e-9
        assert limits.lateral_minimum(dx) - 1e-9 <= lateral_sign(step.foot) * dy <= limits.max_width + 1e-9
        feet[step.foot] = step.centre
    normals, offsets = polygon_halfplanes(convex_hull(np.vstack([sole(c) for c in feet.values()])))
    assert np.all(normals @ plan.capture_point <= offsets + 1e-9)


def test_walking_a_swing_that_may_land_early_catches_more_than_one_held_to_the_pattern(setup):
    """Right foot in the air with 0.45 s of its swing left, pushed outward (toward it): landing sooner leaves
    the capture point less time to run."""
    _, _, bound, st = setup
    late = bound(270.0, 1, swing="right", time_left=0.45)
    early = bound(270.0, 1, swing="right", time_left=0.45, earliest=st.min_swing_time)
    assert early > late + 0.1
