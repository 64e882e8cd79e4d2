"""PushRecoveryController in closed loop with MuJoCo, and its handling of bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wbc_push.controller import PushRecoveryController
from wbc_push.locomotion import stance_cog_height, support_points
from wbc_push.sim.simulation import Simulation
from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial
from wbc_push.variants import JointPDController


def _assert_within_limits(g1, cmd):
    for arr in (cmd.q, cmd.dq, cmd.tau, cmd.kp, cmd.kd):
        assert np.all(np.isfinite(arr))
    assert np.all(cmd.q >= g1.q_min) and np.all(cmd.q <= g1.q_max)
    assert np.all(np.abs(cmd.tau) <= g1.tau_max)
    assert np.all(np.abs(cmd.dq) <= g1.v_max)


def test_short_closed_loop_stand(g1, tasks):
    result = run_trial(TrialSpec(duration=2.0), g1, tasks)
    assert not result.fell
    assert result.qp_failures == 0
    assert result.max_pelvis_drift_m < 0.005
    assert result.ticks == 1000


def test_estimator_tracks_truth_while_standing(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    ctrl = PushRecoveryController(g1, tasks.controller, sim.control_period)
    errors = []
    while sim.time < 1.0:
        cmd = ctrl.step(sim.read_state())
        _assert_within_limits(g1, cmd)
        sim.apply(cmd)
        sim.step()
        errors.append(np.linalg.norm(ctrl.last_info.estimate.com - sim.true_com()))
    assert max(errors) < 0.01


def test_nan_and_stale_input_give_safe_commands_and_are_counted(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    ctrl = PushRecoveryController(g1, tasks.controller, sim.control_period)
    for _ in range(5):
        sim.apply(ctrl.step(sim.read_state()))
        sim.step()
    good = sim.read_state()
    bad_q = good.q.copy()
    bad_q[3] = np.nan
    cmd = ctrl.step(dataclasses.replace(good, q=bad_q))
    assert cmd.safe_fallback and ctrl.stats.invalid_inputs == 1
    _assert_within_limits(g1, cmd)
    solved = ctrl.step(good)
    assert not solved.safe_fallback
    cmd = ctrl.step(good)  # the same time stamp again: stale, the last command again, advanced along its velocity
    assert not cmd.safe_fallback and ctrl.stats.stale_inputs == 1
    period = sim.control_period
    np.testing.assert_allclose(cmd.q, np.clip(solved.q + solved.dq * period, g1.q_min, g1.q_max))
    np.testing.assert_array_equal(cmd.tau, solved.tau)
    _assert_within_limits(g1, cmd)
    for k in range(2, tasks.controller.stream.max_repeated_samples + 1):
        cmd = ctrl.step(good)
        np.testing.assert_allclose(cmd.q, np.clip(solved.q + solved.dq * (k * period), g1.q_min, g1.q_max))
    cmd = ctrl.step(good)  # one stale sample too many: the safe command
    assert cmd.safe_fallback and ctrl.stats.stale_inputs == tasks.controller.stream.max_repeated_samples + 1
    _assert_within_limits(g1, cmd)
    cmd = ctrl.step(dataclasses.replace(good, t=good.t + 0.002, imu_quat=np.full(4, np.inf)))
    assert cmd.safe_fallback and ctrl.stats.invalid_inputs == 2
    cmd = ctrl.step(dataclasses.replace(good, t=good.t + 0.004, imu_quat=np.zeros(4)))  # finite, not a rotation
    assert cmd.safe_fallback and ctrl.stats.invalid_inputs == 3
    _assert_within_limits(g1, cmd)
    assert ctrl.stats.ticks == 10 + tasks.controller.stream.max_repeated_samples


def test_failed_qp_gives_safe_command_within_limits(g1, tasks):
    impossible = dataclasses.replace(tasks.wbc, min_normal_force=1000.0, torque_limit_scale=0.1)
    sim = Simulation(g1, tasks.sim)
    ctrl = PushRecoveryController(g1, tasks.with_controller(wbc=impossible).controller, sim.control_period)
    cmd = ctrl.step(sim.read_state())
    assert cmd.safe_fallback
    assert ctrl.stats.qp_failures == 1
    _assert_within_limits(g1, cmd)
    state = sim.read_state()
    assert cmd.q == pytest.approx(np.clip(state.q, g1.q_min, g1.q_max))
    assert np.all(cmd.dq == 0.0)


def test_pd_baseline_commands_the_nominal_posture_whatever_it_reads(g1, tasks):
    sim = Simulation(g1, tasks.sim, seed=1, noise=True)
    baseline = JointPDController(g1)
    first = baseline.step(sim.read_state())
    for _ in range(50):
        sim.apply(first)
        sim.step()
    later = baseline.step(sim.read_state())
    assert not np.allclose(sim.read_state().q, g1.q_standing, atol=1e-4)   # it reads a moving robot ...
    for cmd in (first, later):                                             # ... and holds the posture
        assert np.array_equal(cmd.q, np.clip(g1.q_standing, g1.q_min, g1.q_max))
        assert np.all(cmd.tau == 0.0) and np.all(cmd.dq == 0.0) and not cmd.safe_fallback
    assert baseline.stats.ticks == 2


@pytest.mark.parametrize("direction", [0.0, 180.0])
def test_recovers_from_a_moderate_push(g1, tasks, direction):
    result = run_trial(TrialSpec(push=PushRequest("pelvis", direction, 0.15, 0.1), duration=3.0), g1, tasks)
    assert not result.fell
    assert result.qp_failures == 0
    assert result.bound_dv0_mps == pytest.approx(0.33, abs=0.03)


@pytest.mark.slow
@pytest.mark.parametrize("direction", [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0])
def test_standing_envelope_reaches_70_percent_of_the_zero_step_bound(g1, tasks, direction):
    probe = run_trial(TrialSpec(push=PushRequest("pelvis", direction, 0.01, 0.1), duration=1.2), g1, tasks)
    bound = probe.bound_dv0_mps
    assert bound > 0.2
    result = run_trial(TrialSpec(push=PushRequest("pelvis", direction, 0.7 * bound, 0.1)), g1, tasks)
    assert result.recovered, f"fell at {0.7 * bound:.3f} m/s toward {direction}°"


@pytest.mark.slow
def test_stands_30_seconds_without_drift(g1, tasks):
    result = run_trial(TrialSpec(duration=30.0), g1, tasks)
    assert not result.fell and result.qp_failures == 0
    assert result.max_pelvis_drift_m < 0.01


def test_a_long_stance_lowers_the_cog_so_the_legs_keep_their_standing_length(g1):
    length = min(f.leg_length for f in g1.feet)
    assert stance_cog_height(0.666, length, 0.0) == 0.666   # side by side
    low = stance_cog_height(0.666, length, -0.4)            # 0.4 m apart: each leg spans 0.2 m of it
    hip_to_ankle = np.hypot(0.2, length - (0.666 - low))
    assert hip_to_ankle == pytest.approx(length) and 0.02 < 0.666 - low < 0.05


def test_an_exception_inside_a_tick_gives_the_safe_command_and_is_counted(g1, tasks, monkeypatch):
    sim = Simulation(g1, tasks.sim)
    ctrl = PushRecoveryController(g1, tasks.controller, sim.control_period)
    for _ in range(5):
        sim.apply(ctrl.step(sim.read_state()))
        sim.step()

    def broken(est, push):
        raise RuntimeError("a bug")

    monkeypatch.setattr(ctrl.locomotion, "update", broken)
    state = sim.read_state()
    command = ctrl.step(state)
    assert command.safe_fallback and ctrl.stats.internal_errors == 1
    assert np.all(command.q >= g1.q_min) and np.all(command.q <= g1.q_max)
    monkeypatch.undo()
    sim.apply(command)
    sim.step()
    assert not ctrl.step(sim.read_state()).safe_fallback      # the next tick runs normally


def test_support_of_a_planned_stance_foot_not_yet_felt_comes_from_the_kinematics(g1, tasks):
    """Walking, the pattern can plan a stance on a foot the estimator does not feel on the ground yet (no
    anchor): the capture test's support is then taken where the leg kinematics put that sole."""
    sim = Simulation(g1, tasks.sim)
    ctrl = PushRecoveryController(g1, tasks.controller, sim.control_period)
    for _ in range(20):
        sim.apply(ctrl.step(sim.read_state()))
        sim.step()
    est = ctrl.last_info.estimate
    felt_left_only = dataclasses.replace(est, sole_positions={"left": est.sole_positions["left"]})
    points = support_points(g1, ("right",), felt_left_only)
    right = est.terms.contacts["right_sole"].translation[:2]
    foot = next(f for f in g1.feet if f.name == "right")
    np.testing.assert_allclose(points, right + foot.sole_polygon, atol=1e-9)   # the right sole, heading 0
