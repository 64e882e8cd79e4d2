"""CMP (5), T_COG (6), the push monitor (8) and the sign convention, on analytic cases and in simulation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wbc_push.cmp import PushClass, PushMonitor, classify, cmp_from_moment, cmp_position, cog_moment
from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial

finite = st.floats(-1.0, 1.0)


@given(cx=finite, cy=finite, zx=finite, zy=finite, fx=st.floats(-200, 200), fy=st.floats(-200, 200),
       fz=st.floats(50, 800), h=st.floats(0.3, 1.2))
def test_both_forms_of_eq5_agree_through_eq6(cx, cy, zx, zy, fx, fy, fz, h):
    com, zmp, grf = np.array([cx, cy, h]), np.array([zx, zy]), np.array([fx, fy, fz])
    first = cmp_position(com, grf)
    second = cmp_from_moment(zmp, cog_moment(com, zmp, grf), fz)
    assert first == pytest.approx(second, abs=1e-9)


def test_cmp_is_the_zmp_without_horizontal_force_or_moment():
    com = np.array([0.03, -0.01, 0.66])
    grf = np.array([0.0, 0.0, 330.0])
    zmp = com[:2].copy()  # static: the ground reaction passes through the COG
    assert cmp_position(com, grf) == pytest.approx(zmp)
    assert cog_moment(com, zmp, grf) == pytest.approx([0.0, 0.0])


def test_lipm_force_puts_the_cmp_on_the_zmp():
    """A LIPM's horizontal force F_ver (x − p) / z makes no moment about the COG: CMP = ZMP."""
    com, zmp, fz = np.array([0.05, 0.02, 0.7]), np.array([0.1, -0.03]), 320.0
    grf = np.array([*(fz * (com[:2] - zmp) / com[2]), fz])
    assert cmp_position(com, grf) == pytest.approx(zmp)


def test_monitor_needs_threshold_for_min_duration_and_releases_with_hysteresis():
    mon = PushMonitor(threshold=0.02, release_threshold=0.01, min_duration=0.006)
    zmp = np.zeros(2)
    t = 0.0
    assert not mon.update(t, np.array([-0.05, 0.0]), zmp).pushed   # one tick above: not yet
    t += 0.002
    assert not mon.update(t, np.array([0.0, 0.0]), zmp).pushed     # dropped: the count restarts
    states = []
    for _ in range(5):
        t += 0.002
        states.append(mon.update(t, np.array([-0.05, 0.0]), zmp))
    assert [s.pushed for s in states] == [False, False, False, True, True]
    assert states[-1].direction_deg == pytest.approx(0.0)      # CMP behind the ZMP: pushed toward +x
    assert states[-1].push_class is PushClass.BACK
    for _ in range(10):                                           # between the thresholds: stays pushed
        t += 0.002
        assert mon.update(t, np.array([-0.015, 0.0]), zmp).pushed
    for _ in range(4):
        t += 0.002
        last = mon.update(t, np.array([-0.005, 0.0]), zmp)
    assert not last.pushed and mon.detections == 1


def test_classes():
    assert classify(0.0) is PushClass.BACK and classify(180.0) is PushClass.FRONT
    assert classify(90.0) is PushClass.SIDE and classify(-100.0) is PushClass.SIDE


@pytest.mark.parametrize(("direction", "expected_class"), [(0.0, PushClass.BACK), (180.0, PushClass.FRONT)])
def test_sign_in_simulation(g1, tasks, direction, expected_class):
    """Pushed toward +x, the CMP falls behind the ZMP (x_CMP − x_ZMP < 0); toward −x, ahead of it."""
    result = run_trial(TrialSpec(push=PushRequest("pelvis", direction, 0.15, 0.1), duration=1.06), g1, tasks,
                       keep_log=True)
    log = result.log
    during = log["push_active"].astype(bool)
    separation_x = (log["cmp"][during, 0] - log["zmp_est"][during, 0]).mean()
    assert np.sign(separation_x) == -np.cos(np.deg2rad(direction))
    detected = result.metrics["detection"]
    assert detected["detected"] and detected["latency_s"] <= 0.03
    assert classify(detected["direction_deg"]) is expected_class


def test_the_push_direction_is_relative_to_the_heading():
    """A CMP behind the ZMP along the robot's heading is a push from behind (0°), whatever the heading."""
    for heading in (0.0, 60.0, -135.0):
        monitor = PushMonitor(0.02, 0.01, 0.0)
        back = -0.05 * np.array([np.cos(np.radians(heading)), np.sin(np.radians(heading))])
        state = monitor.update(0.0, back, np.zeros(2), heading)
        assert state.pushed and state.direction_deg == pytest.approx(0.0, abs=1e-9)
        assert state.push_class is PushClass.BACK
        left = 0.05 * np.array([np.sin(np.radians(heading)), -np.cos(np.radians(heading))])   # CMP to the right
        assert monitor.update(0.002, left, np.zeros(2), heading).direction_deg == pytest.approx(90.0, abs=1e-9)


def test_the_expected_separation_of_a_plan_that_accelerates_like_a_lipm_is_zero():
    """A plan whose IMU moves with the COG and whose force is the LIPM's has CMP = ZMP: nothing to discount."""
    from wbc_push.cmp import expected_separation
    from wbc_push.wbc.qp import PlannedReading
    mass, com, zmp, fz = 35.0, np.array([0.05, 0.02, 0.7]), np.array([0.1, -0.03]), 35.0 * 9.81
    acceleration = 9.81 * (com[:2] - zmp) / com[2]
    planned = PlannedReading(zmp, np.array([*(mass * acceleration), fz]), np.array([*acceleration, 0.0]))
    assert expected_separation(com, mass, planned) == pytest.approx([0.0, 0.0], abs=1e-12)
    pushed = PlannedReading(zmp, planned.force, np.array([acceleration[0] + 1.0, acceleration[1], 0.0]))
    assert expected_separation(com, mass, pushed)[0] == pytest.approx(-mass * 1.0 * com[2] / fz)


def test_while_walking_the_monitor_sees_less_than_the_walk_s_own_separation(g1, tasks):
    """A nominal walk with no push: CMP − ZMP less the plan's own is smaller than CMP − ZMP (the swing leg's
    momentum and its pull on the COG against the pelvis IMU), and no push is declared."""
    from wbc_push.sim.trial import TrialRun
    run = TrialRun(TrialSpec(gait="walk", steps=2, duration=3.2), g1, tasks)
    raw, seen = [], []
    while not run.done:
        run.tick()
        info = run.controller.last_info
        if info is None or info.locomotion.mode.name != "WALK" or info.estimate.t < 1.5:
            continue
        separation = info.sensing.cmp - info.estimate.zmp
        raw.append(np.hypot(*separation))
        seen.append(np.hypot(*(separation - info.sensing.expected_separation)))
    assert len(seen) > 500
    assert np.sqrt(np.mean(np.square(seen))) < 0.5 * np.sqrt(np.mean(np.square(raw)))
    assert run.controller.push_sensing.monitor.detections == 0
