"""Walking patterns: the LIPM holds, the ZMP stays in the support, swing feet start and end at rest."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wbc_push.gait import (
    GaitParameters,
    GaitPlayer,
    StepAdjustment,
    plan_footsteps,
    steps_to_goal,
    stride_phase,
    support_of_stride_phase,
    swing_trajectory,
    walking_pattern,
)
from wbc_push.sim.trial import TrialSpec, run_trial
from wbc_push.types import other_foot

PARAMS = GaitParameters(step_length=0.15, step_width=0.237, single_support=0.5, double_support=0.15,
                        swing_height=0.05, cog_height=0.666)
LEFT, RIGHT = np.array([0.035, 0.1185]), np.array([0.035, -0.1185])
HALF_FOOT = np.array([0.085, 0.025])  # half the G1 sole's inner rectangle


def _pattern(n=4):
    steps = plan_footsteps(LEFT, RIGHT, n, PARAMS)
    return steps, walking_pattern(LEFT, RIGHT, steps, PARAMS, 0.002, final_double_support=1.5)


def _players():
    """A 4-step pattern, a player to modify and a plain one beside it, and the pattern's swing phases."""
    _, p = _pattern(4)
    offsets = {"left": np.zeros(2), "right": np.zeros(2)}
    swings = [i for i, ph in enumerate(p.phases) if ph.swing is not None]
    return p, GaitPlayer(p, 0.0, offsets, 0.05), GaitPlayer(p, 0.0, offsets, 0.05), swings


def test_footsteps_alternate_forward_without_crossing():
    steps, _ = _pattern(4)
    assert [s.side for s in steps] == ["left", "right", "left", "right", "left"]
    assert steps[0].position == pytest.approx([0.035 + 0.15, 0.1185])
    assert steps[-1].position[0] == pytest.approx(steps[-2].position[0])  # the closing step
    assert all(s.position[1] > 0 for s in steps if s.side == "left")
    assert all(s.position[1] < 0 for s in steps if s.side == "right")


def test_a_walk_from_feet_far_apart_fore_aft_steps_at_most_a_stride():
    # a walk resumed after a long capture step: the rear foot 0.4 m behind (its first step was a 0.58 m lunge)
    rear, front = np.array([0.139, 0.117]), np.array([0.536, 0.02])
    steps = plan_footsteps(rear, front, 4, PARAMS, first="left")
    start = {"left": rear, "right": front}
    for step in steps:
        assert step.position[0] - start[step.side][0] <= 2.0 * PARAMS.step_length + 1e-6
        start[step.side] = step.position
    assert steps[0].position[0] == pytest.approx(rear[0] + 2.0 * PARAMS.step_length)   # short of front + 0.15
    assert steps[1].position[0] == pytest.approx(steps[0].position[0] + PARAMS.step_length)  # then the usual


@pytest.mark.parametrize(("rear", "front", "goal_x", "goal_y"), [
    (0.0, 0.0, 0.60, 0.0),       # side by side, four whole steps
    (0.0, 0.0, 0.52, 0.0),       # ... a distance that is no whole number of steps: four shorter ones
    (-0.25, 0.05, 0.50, 0.0),    # after a long capture step: the rear foot first, a stride at most
    (0.0, 0.10, 0.70, 0.12),     # off the walk's line sideways
])
def test_a_walk_to_a_goal_ends_with_the_cog_there_in_steps_no_longer_than_the_gaits(rear, front, goal_x, goal_y):
    left, right = np.array([rear, 0.1185]), np.array([front, -0.1185])
    goal = np.array([goal_x, goal_y])
    n, length, centre = steps_to_goal(left, right, goal, PARAMS, "left")
    assert n >= 1 and 0.0 < length <= PARAMS.step_length + 1e-12 and centre == pytest.approx(goal_y)
    steps = plan_footsteps(left, right, n, dataclasses.replace(PARAMS, step_length=length), "left",
                           centre_line=centre)
    np.testing.assert_allclose(0.5 * (steps[-1].position + steps[-2].position), goal, atol=1e-9)
    fewer = plan_footsteps(left, right, n - 1, PARAMS, "left") if n > 1 else None
    if fewer is not None:                 # one step fewer, each as long as the gait's, falls short
        assert 0.5 * (fewer[-1].position[0] + fewer[-2].position[0]) < goal_x - 1e-9
    feet = {"left": left, "right": right}
    for step in steps[:-1]:               # sideways, every step keeps the gait's width within the shift's share
        width = abs(step.position[1] - feet[other_foot(step.side)][1])
        assert abs(width - PARAMS.step_width) <= abs(goal_y) / n + 0.01 + 1e-9
        feet[step.side] = step.position


def test_a_walk_to_a_goal_it_stands_at_takes_no_step_and_one_beside_it_side_steps_onto_its_line():
    left, right = np.array([0.30, 0.1185]), np.array([0.30, -0.1185])
    assert steps_to_goal(left, right, np.array([0.32, 0.0]), PARAMS, "left", tolerance=0.05)[0] == 0
    assert steps_to_goal(left, right, np.array([0.32, 0.04]), PARAMS, "left", tolerance=0.05)[0] == 0
    goal = np.array([0.30, -0.18])                     # 0.18 m to the right: side steps of no length
    n, length, centre = steps_to_goal(left, right, goal, PARAMS, "right", tolerance=0.05)
    assert n >= 2 and length == 0.0
    steps = plan_footsteps(left, right, n, dataclasses.replace(PARAMS, step_length=length), "right",
                           centre_line=centre)
    np.testing.assert_allclose(0.5 * (steps[-1].position + steps[-2].position), goal, atol=1e-9)
    feet = {"left": left, "right": right}
    for step in steps:                                 # each moves the line by at most half a step width
        width = abs(step.position[1] - feet[other_foot(step.side)][1])
        assert abs(width - PARAMS.step_width) <= 0.5 * PARAMS.step_width + 1e-9
        feet[step.side] = step.position


@pytest.mark.parametrize("support", ["left", "right"])
def test_swing_phases_map_to_stride_phases_and_back(support):
    for fraction in (0.0, 0.1, 0.3, 0.5, 0.8):
        phase = stride_phase(support, fraction, PARAMS.single_support, PARAMS.double_support)
        assert 0.0 <= phase < 1.0
        foot, back = support_of_stride_phase(phase, PARAMS.single_support, PARAMS.double_support)
        assert foot == support and back == pytest.approx(fraction, abs=1e-12)
    step = PARAMS.single_support + PARAMS.double_support
    assert stride_phase("right", 0.0, PARAMS.single_support, PARAMS.double_support) == pytest.approx(0.5)
    in_double_support = (PARAMS.single_support + 0.5 * PARAMS.double_support) / (2 * step)
    assert support_of_stride_phase(in_double_support, PARAMS.single_support, PARAMS.double_support) is None
    with pytest.raises(ValueError, match="swing fraction"):
        stride_phase(support, 1.0, PARAMS.single_support, PARAMS.double_support)


def test_lipm_holds_and_the_pattern_starts_and_ends_at_rest():
    _, p = _pattern(4)
    omega2 = 9.81 / PARAMS.cog_height
    assert p.com_acceleration == pytest.approx(omega2 * (p.com - p.zmp))
    numeric = np.gradient(p.com, p.period, axis=0)
    assert np.max(np.abs(numeric - p.com_velocity)[5:-5]) < 0.01
    assert np.linalg.norm(p.com_velocity[0]) < 0.05 and np.linalg.norm(p.com_velocity[-1]) < 0.05
    assert np.max(np.abs(np.diff(p.com, axis=0))) < 0.01  # no jumps


def test_zmp_stays_under_the_stance_foot_in_single_support():
    _, p = _pattern(4)
    feet = {"left": LEFT.copy(), "right": RIGHT.copy()}
    for phase in p.phases:
        if phase.swing is None:
            continue
        stance = phase.stance[0]
        k0, k1 = p.index(phase.start), p.index(phase.start + phase.duration)
        assert np.all(np.abs(p.zmp[k0:k1] - feet[stance]) <= HALF_FOOT + 1e-9)
        feet[phase.swing] = phase.swing_to[:2]


def test_a_shifted_walk_blends_in_without_jumps_and_moves_every_later_footstep():
    p, player, plain, swings = _players()
    first = p.phases[swings[1]]
    t_push = first.start + 0.1
    delta = np.array([0.04, 0.0])
    shift = player.shift_rest(t_push, delta, min_time_left=0.2)
    assert shift is not None and shift.phase_index == swings[1] and shift.t1 == pytest.approx(first.start
                                                                                               + first.duration)
    times = np.arange(0.0, p.duration, p.period)
    refs = [player.reference(t) for t in times]
    com = np.array([r.com for r in refs])
    vel = np.array([r.com_velocity for r in refs])
    before = times < t_push
    assert np.allclose(com[before], [plain.reference(t).com for t in times[before]])
    # no jump: per-tick changes stay as small as the plain pattern's, and the velocity is the derivative
    assert np.max(np.abs(np.diff(com, axis=0))) < 0.01
    assert np.max(np.abs(np.gradient(com, p.period, axis=0) - vel)[5:-5]) < 0.02
    assert com[-1] == pytest.approx(p.com[p.index(times[-1])] + delta, abs=1e-9)
    # the extended swing lands delta further; every later swing starts and ends delta further
    land = first.start + first.duration - 1e-6
    assert player.reference(land).swing_position[:2] == pytest.approx(first.swing_to[:2] + delta, abs=1e-4)
    for i in swings[2:]:
        ph = p.phases[i]
        mid = ph.start + 0.5 * ph.duration
        shifted, nominal = player.reference(mid).swing_position, plain.reference(mid).swing_position
        # lifted from where a moved step put it: the whole swing moves; else only its end does
        expected = nominal[:2] + (delta if i >= swings[1] + 2 else 0.5 * delta)
        assert shifted[:2] == pytest.approx(expected, abs=1e-9)
        end = ph.start + ph.duration - 1e-6
        assert player.reference(end).swing_position[:2] == pytest.approx(ph.swing_to[:2] + delta, abs=1e-4)
    # a second call only changes the size; `shifted=False` gives the plan as made
    assert player.shift_rest(t_push + 0.05, 2 * delta, 0.2).t0 == shift.t0
    assert player.reference(p.duration - 0.01, shifted=False).com == pytest.approx(p.com[-1], abs=1e-3)


def test_a_step_adjustment_is_a_lipm_trajectory_continuous_in_position():
    omega = math.sqrt(9.81 / PARAMS.cog_height)
    adj = StepAdjustment(3, t0=1.0, t1=1.3, delta=np.array([0.0, 1.0]), omega=omega)
    times = np.arange(0.9, 3.0, 1e-4)
    c, dc, ddc, dp = np.array([adj.offsets(t) for t in times]).T
    assert np.all(c[times <= 1.0] == 0.0) and np.all(dp[times < 1.3] == 0.0) and np.all(dp[times >= 1.3] == 1.0)
    assert np.max(np.abs(np.diff(c))) < 1e-3                        # no jump in position, at t0 or at the landing
    away = np.abs(times - 1.0) > 1e-3          # (at t0 the velocity reference takes the DCM error: a step)
    assert np.gradient(c, times)[away][5:-5] == pytest.approx(dc[away][5:-5], abs=2e-3)   # its derivative
    assert ddc == pytest.approx(omega**2 * (c - dp))                # the LIPM: c̈ = ω² (c − p)
    xi = c + dc / omega                                             # the DCM leads the ZMP move, e^{ω (t − t1)}
    before = (times > 1.0) & (times < 1.3)
    assert xi[before] == pytest.approx(np.exp(omega * (times[before] - 1.3)))
    assert xi[times >= 1.3] == pytest.approx(1.0) and c[-1] == pytest.approx(1.0, abs=1e-3)


def test_an_adjusted_step_lands_moved_and_the_rest_of_the_walk_with_it():
    p, player, plain, swings = _players()
    swing = p.phases[swings[1]]
    t = swing.start + 0.1
    delta = np.array([0.0, 0.05])
    adj = player.adjust_step(t, delta, math.sqrt(9.81 / PARAMS.cog_height))
    assert adj is not None and adj.phase_index == swings[1]
    assert player.adjust_step(t + 0.05, delta, adj.omega) is None      # once per swing
    assert player.reference(t - 1e-3).com == pytest.approx(plain.reference(t - 1e-3).com)
    assert player.reference(t + 1e-3).com == pytest.approx(plain.reference(t + 1e-3).com, abs=1e-4)
    land = swing.start + swing.duration - 1e-6
    assert player.reference(land).swing_position[:2] == pytest.approx(swing.swing_to[:2] + delta, abs=1e-4)
    for i in swings[2:]:
        ph = p.phases[i]
        end = ph.start + ph.duration - 1e-6
        assert player.reference(end).swing_position[:2] == pytest.approx(ph.swing_to[:2] + delta, abs=1e-4)
    # the ZMP moves with the landing, not before; the plan as made is still there
    assert player.reference(land).zmp == pytest.approx(plain.reference(land).zmp)
    assert player.reference(land + 0.01).zmp == pytest.approx(plain.reference(land + 0.01).zmp + delta)
    assert player.reference(p.duration - 0.01).com == pytest.approx(p.com[-1] + delta, abs=2e-3)
    assert player.reference(p.duration - 0.01, shifted=False).com == pytest.approx(p.com[-1], abs=1e-3)


def test_a_landing_off_its_plan_moves_the_zmp_under_the_foot_and_the_rest_of_the_walk():
    p, player, plain, swings = _players()
    omega = math.sqrt(9.81 / PARAMS.cog_height)
    assert player.correct_landing(p.phases[swings[0]].start + 0.1, np.array([0.0, 0.02]), omega) is None
    swing = p.phases[swings[1]]
    t = swing.start + swing.duration + 0.002        # the tick after the landing
    delta = np.array([0.005, 0.02])
    adj = player.correct_landing(t, delta, omega)
    assert adj is not None and adj.phase_index == swings[1] and adj.t0 == adj.t1
    # no jump in the COG reference; the ZMP's is under the foot where it landed from the next instant on
    assert player.reference(t).com == pytest.approx(plain.reference(t).com, abs=1e-9)
    assert player.reference(t + 1e-3).com == pytest.approx(plain.reference(t + 1e-3).com, abs=1e-4)
    assert player.reference(t + 1e-3).zmp == pytest.approx(plain.reference(t + 1e-3).zmp + delta)
    for i in swings[2:]:                              # every later footstep lands moved
        ph = p.phases[i]
        end = ph.start + ph.duration - 1e-6
        assert player.reference(end).swing_position[:2] == pytest.approx(ph.swing_to[:2] + delta, abs=1e-4)
    assert player.reference(p.duration - 0.01).com == pytest.approx(p.com[-1] + delta, abs=2e-3)


def test_swing_trajectory_lifts_off_and_lands_at_rest():
    a, b = np.array([0.0, 0.1, 0.0]), np.array([0.3, 0.12, 0.0])
    for t, pos_expected in ((0.0, a), (0.5, b)):
        pos, vel, acc = swing_trajectory(a, b, 0.05, 0.5, t)
        assert pos == pytest.approx(pos_expected)
        assert vel == pytest.approx(np.zeros(3), abs=1e-9) and acc[:2] == pytest.approx(np.zeros(2), abs=1e-9)
    pos, _, _ = swing_trajectory(a, b, 0.05, 0.5, 0.25)
    assert pos[2] == pytest.approx(0.05) and pos[0] == pytest.approx(0.15)
    # velocity is the derivative of position
    eps = 1e-6
    p0, v0, _ = swing_trajectory(a, b, 0.05, 0.5, 0.1)
    p1, _, _ = swing_trajectory(a, b, 0.05, 0.5, 0.1 + eps)
    assert (p1 - p0) / eps == pytest.approx(v0, abs=1e-4)
    assert math.isclose(pos[1], 0.11)


def test_the_g1_walks_two_steps(g1, tasks):
    result = run_trial(TrialSpec(gait="walk", steps=2), g1, tasks)
    m = result.metrics
    assert not result.fell and result.qp_failures == 0
    assert m["steps_taken"] == 3  # two steps and the closing one
    assert m["distance_m"] == pytest.approx(0.30, abs=0.03)
    assert m["com_tracking_rms_m"] < 0.02


def test_the_same_reference_is_computed_once_until_the_walk_changes():
    p, player, plain, swings = _players()
    swing = p.phases[swings[1]]
    t = swing.start + 0.1
    first = player.reference(t)
    assert player.reference(t) is first and player.reference(t, shifted=False) is not first
    player.shift_rest(t, np.array([0.04, 0.0]), min_time_left=0.2)
    shifted = player.reference(t + 0.2)
    assert shifted is not plain.reference(t + 0.2) and shifted.com[0] > plain.reference(t + 0.2).com[0]
    player.shift_rest(t, np.array([0.08, 0.0]), min_time_left=0.2)   # a new delta: computed again
    assert player.reference(t + 0.2).com[0] > shifted.com[0]
    before = player.reference(t + 0.2)
    player.adjust_step(t + 0.1, np.array([0.0, 0.05]), math.sqrt(9.81 / PARAMS.cog_height))
    assert player.reference(t + 0.2).com[1] > before.com[1]
    assert player.reference(t + 0.2, shifted=False).com == pytest.approx(plain.reference(t + 0.2).com)


def test_a_final_hold_brings_the_cog_to_rest_on_the_stance_centre():
    steps = plan_footsteps(LEFT, RIGHT, 4, PARAMS)
    moving = walking_pattern(LEFT, RIGHT, steps, PARAMS, 0.002, final_double_support=1.5)
    held = walking_pattern(LEFT, RIGHT, steps, PARAMS, 0.002, final_double_support=1.5, final_hold=1.0)
    assert held.duration == moving.duration and held.zmp[-1] == pytest.approx(moving.zmp[-1])
    # without the hold the last sample is still 10 mm short of the centre, at 0.04 m/s
    assert np.linalg.norm(moving.com[-1] - moving.zmp[-1]) > 0.005 and np.linalg.norm(moving.com_velocity[-1]) > 0.02
    assert np.linalg.norm(held.com[-1] - held.zmp[-1]) < 0.001 and np.linalg.norm(held.com_velocity[-1]) < 0.003
    # the ZMP is on the centre for the whole hold
    hold = held.times >= held.duration - 1.0 + 1e-9
    assert np.abs(held.zmp[hold] - held.zmp[-1]).max() < 1e-12
    with pytest.raises(ValueError, match="final_hold"):
        walking_pattern(LEFT, RIGHT, steps, PARAMS, 0.002, final_double_support=1.5, final_hold=1.5)


@pytest.mark.parametrize("yaw", [60.0, -135.0])
def test_footsteps_go_along_the_heading(yaw):
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    R = np.array([[c, -s], [s, c]])
    left, right = np.array([0.0, 0.1185]), np.array([0.0, -0.1185])
    level = plan_footsteps(left, right, 4, PARAMS, first="right")
    turned = plan_footsteps(R @ left, R @ right, 4, PARAMS, first="right", heading=R)
    assert [f.side for f in turned] == [f.side for f in level]
    for a, b in zip(level, turned, strict=True):
        np.testing.assert_allclose(b.position, R @ a.position, atol=1e-12)
