"""Estimation: COG Kalman filter (2)-(3), ZMP (4), the joint-torque wrench observer, contacts, closed loop."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbc_push.estimation import (
    CogKalmanFilter,
    ContactDetector,
    JointTorqueWrenchObserver,
    StateEstimator,
    ground_wrench_from_ankle_ft,
    quat_wxyz_to_matrix,
    zmp_from_foot_wrenches,
)
from wbc_push.robot import standing_configuration
from wbc_push.wbc.terms import compute_model_terms

G = 9.81


def _filterpy_twin(kf: CogKalmanFilter):
    """filterpy's own `KalmanFilter` with `kf`'s matrices, state, covariance and gain: the reference it must match."""
    from filterpy.kalman import KalmanFilter

    twin = KalmanFilter(dim_x=6, dim_z=6, dim_u=2)
    twin.F, twin.B, twin.H, twin.Q, twin.R = kf.F.copy(), kf.B.copy(), kf.H.copy(), kf.Q.copy(), kf.R.copy()
    twin.x, twin.P, twin.K = kf.x.reshape(6, 1).copy(), kf.P.copy(), kf.K.copy()
    return twin


def _measurement(z) -> np.ndarray:
    """(COG, ZMP, COG acceleration) per axis as the filter's z: (x_COG, x_ZMP, ẍ_COG, y_COG, y_ZMP, ÿ_COG)."""
    return np.array([z[0][0], z[1][0], z[2][0], z[0][1], z[1][1], z[2][1]])


def _simulate_lipm(period: float, z0: float, steps: int):
    """A LIPM, ẍ = ω² (x − p), balanced by a capture-point law for p around a moving target; fine steps."""
    omega2 = G / z0
    omega = np.sqrt(omega2)
    x, xd = np.zeros(2), np.array([0.05, -0.03])
    truth = []
    for k in range(steps):
        target = 0.03 * np.array([np.sin(2 * np.pi * 0.5 * k * period), np.cos(2 * np.pi * 0.3 * k * period)])
        p = target + (x - target) + 1.5 * xd / omega  # ZMP ahead of the capture point: stable
        for _ in range(10):
            xdd = omega2 * (x - p)
            xd = xd + xdd * period / 10
            x = x + xd * period / 10
        truth.append((x.copy(), xd.copy(), p.copy(), omega2 * (x - p)))
    return truth


def test_kalman_filter_converges_on_a_noisy_lipm():
    period, z0 = 0.002, 0.66
    rng = np.random.default_rng(0)
    truth = _simulate_lipm(period, z0, 3000)
    sigma = np.array([0.004, 0.01, 0.2])  # COG position, ZMP, COG acceleration measurement noise
    Q = np.diag([1e-9, 1e-6, 1e-4])  # the model is exact here: little process noise
    R = np.diag(sigma**2)
    kf = CogKalmanFilter(period, z0, Q, R)
    errors = []
    raw = []
    p_prev = truth[0][2]
    for x, xd, p, xdd in truth:
        meas_x = x + rng.normal(0, sigma[0], 2)
        meas_p = p + rng.normal(0, sigma[1], 2)
        meas_a = xdd + rng.normal(0, sigma[2], 2)
        planned_rate = (p - p_prev) / period  # the virtual input: the ZMP rate a planner would know
        p_prev = p
        est = kf.update(meas_x, meas_p, meas_a, planned_rate)
        errors.append((est[:, 0] - x, est[:, 1] - xd))
        raw.append(meas_x - x)
    pos_err = np.array([e[0] for e in errors])[500:]
    vel_err = np.array([e[1] for e in errors])[500:]
    assert np.sqrt(np.mean(pos_err**2)) < 0.5 * np.sqrt(np.mean(np.array(raw)[500:] ** 2))  # filters the noise
    assert np.sqrt(np.mean(vel_err**2)) < 0.01


def test_kalman_model_matrices_are_the_papers():
    kf = CogKalmanFilter(0.005, 0.8, np.eye(3) * 1e-3, np.eye(3) * 1e-2)
    w2 = G / 0.8
    F = kf.F[:3, :3]
    assert F == pytest.approx(np.array([[1, 0.005, 0], [w2 * 0.005, 1, -w2 * 0.005], [0, 0, 1]]))
    assert kf.H[:3, :3] == pytest.approx(np.array([[1, 0, 0], [0, 0, 1], [w2, 0, -w2]]))
    assert kf.B[:3, 0] == pytest.approx([0, 0, 0.005])
    assert np.all(kf.F[:3, 3:] == 0)  # the two axes are independent


def test_kalman_transient_is_filterpys_predict_and_update():
    """Until its gain converges the filter runs filterpy's predict and update (Joseph form): the same state,
    covariance and gain every tick; it turns steady on the tick filterpy's gain changes by less than the
    tolerance."""
    from wbc_push.estimation import STEADY_GAIN_TOLERANCE

    period, z0 = 0.002, 0.66
    truth = _simulate_lipm(period, z0, 1500)
    rng = np.random.default_rng(3)
    kf = CogKalmanFilter(period, z0, np.diag([1e-9, 1e-6, 1e-4]), np.diag([0.004, 0.01, 0.2]) ** 2)
    reference = None
    for i, (x, _, p, xdd) in enumerate(truth):
        z = (x + rng.normal(0, 0.004, 2), p + rng.normal(0, 0.01, 2), xdd + rng.normal(0, 0.2, 2))
        u = np.array([0.01, -0.02]) * np.sin(0.01 * i)
        if reference is None and kf.initialised:
            reference = _filterpy_twin(kf)
        estimate = kf.update(*z, u)
        if reference is None:
            continue
        gain = reference.K.copy()
        reference.predict(u=u.reshape(2, 1))
        reference.update(_measurement(z))
        np.testing.assert_allclose(estimate, reference.x.reshape(2, 3), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(kf.P, reference.P, rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(kf.K, reference.K, rtol=1e-10, atol=1e-14)
        converged = np.max(np.abs(reference.K - gain)) < STEADY_GAIN_TOLERANCE * np.max(np.abs(reference.K))
        assert kf.steady == converged, i
        if converged:
            break
    assert kf.steady and i > 10


def test_zmp_of_two_feet_is_eq4():
    positions = np.array([[0.0, 0.1, 0.0], [0.2, -0.1, 0.0]])
    rotations = np.array([np.eye(3), np.eye(3)])
    # left: 100 N with its CoP 2 cm ahead (m_y = −0.02·100); right: 300 N with CoP at its origin
    wrenches = np.array([[0, 0, 100, 0, -2.0, 0], [0, 0, 300, 0, 0, 0]], float)
    zmp, grf = zmp_from_foot_wrenches(positions, rotations, wrenches)
    expected_x = ((0.0 + 0.02) * 100 + 0.2 * 300) / 400
    expected_y = (0.1 * 100 - 0.1 * 300) / 400
    assert zmp == pytest.approx([expected_x, expected_y])
    assert grf == pytest.approx([0, 0, 400])
    # a foot rotated about z by 90°: its local m_y becomes a world −m_x... the CoP still lands where it is
    Rz = quat_wxyz_to_matrix((np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)))
    local = np.array([0, 0, 100, 0, -2.0, 0], float)  # CoP 2 cm along the foot's own x = world +y
    zmp, _ = zmp_from_foot_wrenches(positions[:1], Rz[None], local[None])
    assert zmp == pytest.approx([0.0, 0.12])
    nan, _ = zmp_from_foot_wrenches(positions, rotations, np.zeros((2, 6)))
    assert np.all(np.isnan(nan))


def test_a_foot_reading_a_pull_is_left_out_of_the_zmp():
    """At an impact the observer can read a foot pulling (f_z < 0) against one pushing, with a Σ f_z near zero:
    the ZMP is the pushing foot's CoP, not Σ CoP_i f_i / Σ f_i metres away; the total force keeps both."""
    positions = np.array([[0.0, 0.1, 0.0], [0.5, -0.1, 0.0]])
    rotations = np.array([np.eye(3), np.eye(3)])
    wrenches = np.array([[0, 0, -149.0, 3.0, -5.0, 0], [0, 0, 155.0, 0, -0.02 * 155.0, 0]])
    zmp, grf = zmp_from_foot_wrenches(positions, rotations, wrenches)
    assert zmp == pytest.approx([0.52, -0.1])
    assert grf[2] == pytest.approx(6.0)
    pulling_only, _ = zmp_from_foot_wrenches(positions, rotations, np.array([[0, 0, -50.0, 0, 0, 0], [0] * 6]))
    assert np.all(np.isnan(pulling_only))


def test_wrench_observer_recovers_a_known_wrench_on_the_static_model(g1):
    model = g1.model
    frames = tuple(f.sole_frame for f in g1.feet)
    q = standing_configuration(g1)
    q[7:] += 0.05 * np.random.default_rng(1).standard_normal(g1.n_joints)
    q[7:] = np.clip(q[7:], g1.q_min, g1.q_max)
    terms = compute_model_terms(model, model.createData(), q, np.zeros(model.nv), frames, ())
    known = np.array([[5.0, -3.0, 140.0, 1.5, -2.0, 0.3], [-4.0, 2.0, 180.0, -1.0, 3.0, -0.2]])
    jac = [terms.contacts[f].jacobian for f in frames]
    tau = terms.nonlinear[6:] - sum(J[:, 6:].T @ f for J, f in zip(jac, known, strict=True))
    observer = JointTorqueWrenchObserver(g1.n_joints, 0.002, cutoff_hz=1e6, damping=1e-9)
    estimate = observer.update(terms, tau, jac)
    assert estimate == pytest.approx(known, abs=1e-4)


def _near_straight_right_knee(g1):
    """Model terms with the right leg straightened (knee 0.01 rad: a long step's swing leg), and the torques
    of the left foot carrying the robot's weight while the right carries nothing."""
    frames = tuple(f.sole_frame for f in g1.feet)
    q = standing_configuration(g1)
    for joint, angle in (("right_knee_joint", 0.01), ("right_hip_pitch_joint", 0.0), ("right_ankle_pitch_joint", 0.0)):
        q[7 + g1.joint_names.index(joint)] = angle
    terms = compute_model_terms(g1.model, g1.model.createData(), q, np.zeros(g1.model.nv), frames, ())
    jac = [terms.contacts[f].jacobian for f in frames]
    known = np.array([[0.0, 0.0, g1.total_mass * G, 0.0, 0.0, 0.0], np.zeros(6)])
    tau = terms.nonlinear[6:] - sum(J[:, 6:].T @ f for J, f in zip(jac, known, strict=True))
    return terms, jac, known, tau


def test_wrench_observer_damps_a_near_singular_leg(g1, tasks):
    """Torque noise of the simulated sensors (0.3 N m) through a near-singular leg: hundreds of newtons with the
    plain damped solve, tens with the task file's selective damping; the healthy defaults stay exact."""
    e = tasks.estimation
    terms, jac, known, tau = _near_straight_right_knee(g1)
    assert np.linalg.svd(jac[1][:, 6:], compute_uv=False).min() < 0.005   # near singular
    errors = {}
    for name, (value, damping) in {"plain": (0.0, 0.0),
                                   "selective": (e.wrench_singular_value, e.wrench_singular_damping)}.items():
        worst = 0.0
        for seed in range(20):
            observer = JointTorqueWrenchObserver(g1.n_joints, 0.002, 1e6, e.wrench_damping, value, damping)
            noise = 0.3 * np.random.default_rng(seed).standard_normal(g1.n_joints)
            worst = max(worst, float(np.abs(observer.update(terms, tau + noise, jac) - known).max()))
        errors[name] = worst
    assert errors["plain"] > 200.0 and errors["selective"] < 30.0, errors
    # healthy legs (the standing posture): the selective damping leaves the solve as it was
    frames = tuple(f.sole_frame for f in g1.feet)
    q = standing_configuration(g1)
    terms = compute_model_terms(g1.model, g1.model.createData(), q, np.zeros(g1.model.nv), frames, ())
    jac = [terms.contacts[f].jacobian for f in frames]
    known = np.array([[5.0, -3.0, 140.0, 1.5, -2.0, 0.3], [-4.0, 2.0, 180.0, -1.0, 3.0, -0.2]])
    tau = terms.nonlinear[6:] - sum(J[:, 6:].T @ f for J, f in zip(jac, known, strict=True))
    observer = JointTorqueWrenchObserver(g1.n_joints, 0.002, 1e6, e.wrench_damping, e.wrench_singular_value,
                                         e.wrench_singular_damping)
    plain = JointTorqueWrenchObserver(g1.n_joints, 0.002, 1e6, e.wrench_damping)
    selective = observer.update(terms, tau, jac)
    assert selective == pytest.approx(plain.update(terms, tau, jac), abs=1e-9)
    assert selective == pytest.approx(known, abs=0.1)   # (λ₀ = 1e-6 alone: 0.02 N off)


def test_wrench_observer_without_damping_on_a_straight_leg_stays_finite(g1):
    terms, jac, known, tau = _near_straight_right_knee(g1)
    frames = tuple(f.sole_frame for f in g1.feet)
    q = terms.q.copy()
    q[7 + g1.joint_names.index("right_knee_joint")] = 0.0     # exactly straight: JJᵀ is singular
    terms = compute_model_terms(g1.model, g1.model.createData(), q, np.zeros(g1.model.nv), frames, ())
    jac = [terms.contacts[f].jacobian for f in frames]
    tau = terms.nonlinear[6:] - sum(J[:, 6:].T @ f for J, f in zip(jac, known, strict=True))
    estimate = JointTorqueWrenchObserver(g1.n_joints, 0.002, 1e6, 0.0).update(terms, tau, jac)
    assert np.all(np.isfinite(estimate)) and estimate[0] == pytest.approx(known[0], abs=1.0)


def test_wrench_observer_keeps_its_last_wrench_for_an_implausible_reading(g1):
    terms, jac, known, tau = _near_straight_right_knee(g1)
    weight = g1.total_mass * G
    observer = JointTorqueWrenchObserver(g1.n_joints, 0.002, 1e6, 1e-9, max_normal_force=3.0 * weight)
    first = observer.update(terms, tau, jac)
    assert first == pytest.approx(known, abs=1.0) and observer.rejected == 0
    spike = tau.copy()
    spike[g1.joint_names.index("left_knee_joint")] += 2000.0   # an impact's finite-difference artefact
    assert observer.update(terms, spike, jac)[0] == pytest.approx(first[0]) and observer.rejected >= 1
    plain = JointTorqueWrenchObserver(g1.n_joints, 0.002, 1e6, 1e-9)
    plain.update(terms, tau, jac)
    assert abs(plain.update(terms, spike, jac)[0, 2]) > 3.0 * weight   # what it replaces


def test_ankle_ft_reading_is_compensated_for_the_foot_weight():
    measured = np.array([0.0, 0.0, 160.0, 0.0, 0.0, 0.0])
    ground = ground_wrench_from_ankle_ft(measured, 0.6, np.array([0.02, 0.0, 0.02]), np.eye(3))
    assert ground[2] == pytest.approx(160.0 + 0.6 * G)
    assert ground[4] == pytest.approx(-0.02 * 0.6 * G)  # the foot's weight ahead of the sole origin


def test_contact_hysteresis():
    det = ContactDetector(("left", "right"), on_force=50.0, off_force=20.0)
    assert det.update({"left": 100.0, "right": 30.0}) == ("left", "right")  # 30 N: still on (above off)
    assert det.update({"left": 100.0, "right": 10.0}) == ("left",)
    assert det.update({"left": 100.0, "right": 40.0}) == ("left",)         # 40 N: not yet on again
    assert det.update({"left": 100.0, "right": 60.0}) == ("left", "right")
    with pytest.raises(ValueError):
        ContactDetector(("left",), on_force=10.0, off_force=20.0)


def _standing_closed_loop(g1, tasks, seconds: float = 0.6, states: list | None = None):
    """The G1 standing under the full controller in MuJoCo for `seconds`: (simulation, controller). Every
    reading the controller got is appended to `states`."""
    from wbc_push.controller import PushRecoveryController
    from wbc_push.sim.simulation import Simulation

    sim = Simulation(g1, tasks.sim)
    ctrl = PushRecoveryController(g1, tasks.controller, sim.control_period)
    while sim.time < seconds:
        state = sim.read_state()
        if states is not None:
            states.append(state)
        sim.apply(ctrl.step(state))
        sim.step()
    return sim, ctrl


def _estimator(g1, ctrl, config, states):
    """A new `StateEstimator` with `config`, given the readings `states` (standing: no planned ZMP rate, no
    lifted foot, what the controller passed it)."""
    estimator = StateEstimator(g1, config, ctrl.control_period, ctrl.qp.contact_frames, ctrl.qp.orientation_frames)
    for state in states:
        estimator.update(state)
    return estimator


def test_state_estimate_tracks_truth_in_closed_loop(g1, tasks):
    sim, ctrl = _standing_closed_loop(g1, tasks)
    est = ctrl.last_info.estimate
    assert est.q[:3] == pytest.approx(sim.pelvis_position(), abs=2e-3)
    R_true = pin.Quaternion(*sim.data.xquat[sim.index.base_body]).toRotationMatrix()
    R_est = pin.Quaternion(est.q[6], *est.q[3:6]).toRotationMatrix()
    assert np.linalg.norm(pin.log3(R_true.T @ R_est)) < 1e-6
    assert est.com[:2] == pytest.approx(sim.true_com()[:2], abs=2e-3)
    assert est.zmp_measured == pytest.approx(sim.true_zmp(), abs=3e-3)
    assert est.grf[2] == pytest.approx(g1.total_mass * G, rel=0.01)
    assert est.stance == ("left", "right") and est.settled


def test_kalman_switches_to_steady_state_without_changing_the_estimates():
    period, z0 = 0.002, 0.66
    truth = _simulate_lipm(period, z0, 1500)
    rng = np.random.default_rng(5)
    Q, R = np.diag([1e-9, 1e-6, 1e-4]), np.diag([0.004, 0.01, 0.2]) ** 2
    steady, full = CogKalmanFilter(period, z0, Q, R), CogKalmanFilter(period, z0, Q, R)
    full_steady_never = []
    for x, _, p, xdd in truth:
        z = (x + rng.normal(0, 0.004, 2), p + rng.normal(0, 0.01, 2), xdd + rng.normal(0, 0.2, 2))
        a = steady.update(*z, np.zeros(2))
        full.steady = False  # force full covariance updates every tick
        b = full.update(*z, np.zeros(2))
        full_steady_never.append(np.max(np.abs(a - b)))
    assert steady.steady
    assert max(full_steady_never) < 1e-6


def test_kalman_steady_state_step_is_filterpys_steady_state_predict_and_update():
    period, z0 = 0.002, 0.66
    truth = _simulate_lipm(period, z0, 1500)
    rng = np.random.default_rng(7)
    kf = CogKalmanFilter(period, z0, np.diag([1e-9, 1e-6, 1e-4]), np.diag([0.004, 0.01, 0.2]) ** 2)
    reference = None
    for i, (x, _, p, xdd) in enumerate(truth):
        z = (x + rng.normal(0, 0.004, 2), p + rng.normal(0, 0.01, 2), xdd + rng.normal(0, 0.2, 2))
        u = np.array([0.01, -0.02]) * np.sin(0.01 * i)
        if kf.steady and reference is None:
            reference = _filterpy_twin(kf)       # filterpy's own filter from the switch on
        if reference is not None:
            reference.predict_steadystate(u=u.reshape(2, 1))
            reference.update_steadystate(_measurement(z))
        estimate = kf.update(*z, u)
        if reference is not None:
            np.testing.assert_allclose(estimate, reference.x.reshape(2, 3), rtol=0.0, atol=1e-12)
    assert reference is not None


def test_a_tilted_foot_does_not_anchor_the_base_while_the_other_is_flat(g1, tasks):
    import copy
    import dataclasses

    states = []
    sim, ctrl = _standing_closed_loop(g1, tasks, states=states)
    state = sim.read_state()
    roll = g1.joint_names.index("left_ankle_roll_joint")
    tilted_q = state.q.copy()
    tilted_q[roll] += 0.2                        # the left sole rolls 11° about its ankle
    flat = copy.deepcopy(ctrl.estimator).update(state)
    tilted = copy.deepcopy(ctrl.estimator).update(dataclasses.replace(state, q=tilted_q))
    # the base stays where the flat right foot says, not halfway to the rolled left sole frame
    assert np.linalg.norm(tilted.q[:3] - flat.q[:3]) < 5e-4
    # The same readings into an estimator for which every foot counts as flat (anchor_max_tilt π) and that never
    # re-anchors a slide: the rolled foot pulls the base.
    loose = _estimator(g1, ctrl, dataclasses.replace(tasks.estimation, anchor_max_tilt=np.pi, slip_tolerance=1.0),
                       states)
    np.testing.assert_array_equal(loose.anchors, ctrl.estimator.anchors)     # the same estimator until now
    moved = loose.update(dataclasses.replace(state, q=tilted_q))
    assert np.linalg.norm(moved.q[:3] - flat.q[:3]) > 2e-3


def _sideways_load(g1, state, foot: str, force: float, ticks: int, period: float) -> list:
    """`ticks` readings of the robot as in `state`, one control period apart, with the joint torques of a
    horizontal force `force` (N, along the sole's x) on `foot`'s sole added: J_aᵀ f = M_a v̇ + h_a − τ, so
    τ − J_aᵀ Δf reads as Δf more on that foot (the normal force, hence the load, unchanged)."""
    import dataclasses

    q = standing_configuration(g1)
    q[7:] = state.q
    frame = next(f.sole_frame for f in g1.feet if f.name == foot)
    terms = compute_model_terms(g1.model, None, q, np.zeros(g1.model.nv), (frame,), ())
    tau = state.tau - terms.contacts[frame].jacobian[:, 6:].T @ np.array([force, 0.0, 0.0, 0.0, 0.0, 0.0])
    return [dataclasses.replace(state, t=state.t + k * period, tau=tau) for k in range(ticks)]


@pytest.mark.parametrize("pushed", ["left", "right"])
def test_a_foot_that_slid_under_load_is_re_anchored_from_the_other(g1, tasks, pushed):
    """Both feet loaded, the anchors must agree with the legs' measured sole-to-sole vector: a foot found
    off by more than the slip tolerance slid, the one nearer its friction limit, and is re-anchored from the
    other. The left anchor is believed 11 mm from where it is; the foot that carries a horizontal load (0.3 of
    its normal force, from the joint torques, for 0.1 s) is the one moved: the left one back where it is, or
    the right one along with the left's error (the sole-to-sole vector is right either way)."""
    import copy

    sim, ctrl = _standing_closed_loop(g1, tasks)
    state = sim.read_state()
    fz = ctrl.last_info.estimate.foot_wrenches[[f.name for f in g1.feet].index(pushed), 2]
    readings = _sideways_load(g1, state, pushed, 0.3 * fz, 50, ctrl.control_period)
    truth = copy.deepcopy(ctrl.estimator)
    for reading in readings[:-1]:
        truth.update(reading)
    slipped = copy.deepcopy(truth)
    before = {f: truth.anchors[i, :2].copy() for i, f in enumerate(truth.feet)}
    error = np.array([0.0, 0.011])
    slipped.anchors[0, :2] += error                       # the left foot believed 11 mm from where it is
    est, reference = slipped.update(readings[-1]), truth.update(readings[-1])
    if pushed == "left":                                  # the left foot slid: back where the right one says
        assert est.sole_positions["left"][:2] == pytest.approx(reference.sole_positions["left"][:2], abs=5e-4)
        assert est.sole_positions["right"][:2] == pytest.approx(before["right"], abs=1e-9)
        assert est.q[:3] == pytest.approx(reference.q[:3], abs=5e-4)
    else:                                                 # the right foot slid: it follows the left's anchor
        assert est.sole_positions["left"][:2] == pytest.approx(before["left"] + error, abs=1e-9)
        assert est.sole_positions["right"][:2] == pytest.approx(reference.sole_positions["right"][:2] + error,
                                                                abs=5e-4)
    small = copy.deepcopy(ctrl.estimator)
    small.anchors[0, :2] += [0.0, 0.5 * tasks.estimation.slip_tolerance]   # within the tolerance: kept
    kept = small.update(state)
    truth = copy.deepcopy(ctrl.estimator).update(state)
    assert kept.sole_positions["left"][1] == pytest.approx(truth.sole_positions["left"][1]
                                                           + 0.5 * tasks.estimation.slip_tolerance, abs=1e-6)


@pytest.mark.slow
def test_a_foot_that_slides_during_a_noisy_push_is_the_one_re_anchored(g1, tasks):
    """A 45° push (0.2 m/s, sensor noise on) slides the unloaded right foot ~7 mm. Which foot slid is judged
    from the friction use low-pass filtered over ticks: one tick's noisy ratio picked the left foot here, and
    the COG estimate kept a 7 mm error for good. (One seed's trial; the decision, which foot slid, is
    test_a_foot_that_slid_under_load_is_re_anchored_from_the_other.)"""
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    spec = TrialSpec(push=PushRequest("pelvis", 45.0, 0.2, 0.1), seed=0, noise=True)
    run = TrialRun(spec, g1, tasks, metrics=False)
    start = run.sim.foot_positions()[1, :2]
    run.run_until(2.0)
    assert np.linalg.norm(run.sim.foot_positions()[1, :2] - start) > tasks.estimation.slip_tolerance
    errors = []
    while run.sim.time < 2.5:
        run.tick()
        errors.append(np.linalg.norm(run.controller.last_info.estimate.com[:2] - run.sim.true_com()[:2]))
    assert max(errors) < 0.003


def test_a_foot_the_controller_lifts_does_not_anchor_the_base(g1, tasks):
    """The right leg swings forward while its torques still read load (the foot peeling off, noisy sensing):
    told that the controller lifts it, the estimator keeps the base on the left foot; not told, the base
    follows the moving sole frame by ~0.1 m."""
    import copy
    import dataclasses

    sim, ctrl = _standing_closed_loop(g1, tasks)
    state = sim.read_state()
    standing = copy.deepcopy(ctrl.estimator).update(state)
    q = state.q.copy()
    q[g1.joint_names.index("right_hip_pitch_joint")] -= 0.3
    q[g1.joint_names.index("right_knee_joint")] += 0.3
    later = dataclasses.replace(state, q=q, t=state.t + 0.002)
    shifts = {}
    for lifting in (("right",), ()):
        estimator = copy.deepcopy(ctrl.estimator)
        estimator.update(state, lifting=lifting)          # the tick the controller starts lifting it
        est = estimator.update(later, lifting=lifting)
        shifts[lifting] = float(np.linalg.norm(est.q[:3] - standing.q[:3]))
    assert shifts[("right",)] < 1e-3
    assert shifts[()] > 0.05


def test_kalman_over_skipped_samples_predicts_once_per_period():
    """A stream that skipped samples: n predictions, then the update (steady and not), as filterpy does it."""
    period, z0 = 0.002, 0.66
    kf = CogKalmanFilter(period, z0, np.diag([1e-9, 1e-6, 1e-4]), np.diag([0.004, 0.01, 0.2]) ** 2)
    rng = np.random.default_rng(11)
    u = np.array([0.01, -0.02])
    for _ in range(5):
        kf.update(rng.normal(0, 0.004, 2), rng.normal(0, 0.01, 2), rng.normal(0, 0.2, 2), u)
    for steady_phase in (False, True):
        while kf.steady != steady_phase:
            kf.update(rng.normal(0, 0.004, 2), rng.normal(0, 0.01, 2), rng.normal(0, 0.2, 2), u)
        reference = _filterpy_twin(kf)
        z = rng.normal(0, 0.01, 6)
        estimate = kf.update(z[[0, 3]], z[[1, 4]], z[[2, 5]], u, periods=3)
        for _ in range(2):
            reference.x = reference.F @ reference.x + reference.B @ u.reshape(2, 1)
            if not steady_phase:
                reference.P = reference.F @ reference.P @ reference.F.T + reference.Q
        if steady_phase:
            reference.predict_steadystate(u=u.reshape(2, 1))
            reference.update_steadystate(z)
        else:
            reference.predict(u=u.reshape(2, 1))
            reference.update(z)
        np.testing.assert_allclose(estimate, reference.x.reshape(2, 3), rtol=0.0, atol=1e-12)
        with pytest.raises(AssertionError):   # one prediction would not be the same estimate
            np.testing.assert_allclose(kf.update(z[[0, 3]], z[[1, 4]], z[[2, 5]], u), estimate, atol=1e-9)


def test_wrench_observer_differentiates_over_the_time_since_the_last_sample(g1):
    """The joint accelerations are (v − v_prev) / (n T) after n periods (a stream that skipped samples)."""
    model = g1.model
    frames = tuple(f.sole_frame for f in g1.feet)
    q = standing_configuration(g1)
    v0 = np.zeros(model.nv)
    v1 = v0.copy()
    v1[6:] = 0.02 * np.random.default_rng(2).standard_normal(g1.n_joints)
    data = model.createData()
    first = compute_model_terms(model, data, q, v0, frames, ())
    jac = [first.contacts[f].jacobian for f in frames]
    tau = first.nonlinear[6:].copy()
    second = compute_model_terms(model, model.createData(), q, v1, frames, ())
    results = []
    for periods in (1, 2):
        observer = JointTorqueWrenchObserver(g1.n_joints, 0.002, cutoff_hz=1e6, damping=1e-9)
        observer.update(first, tau, jac)
        results.append(observer.update(second, tau, jac, periods=periods))
    inertial = [r - JointTorqueWrenchObserver(g1.n_joints, 0.002, cutoff_hz=1e6, damping=1e-9).update(
        second, tau, jac) for r in results]
    # the inertial part of the wrench halves over two periods
    np.testing.assert_allclose(inertial[1], 0.5 * inertial[0], rtol=1e-6, atol=1e-6)
    assert np.abs(inertial[0]).max() > 1.0
