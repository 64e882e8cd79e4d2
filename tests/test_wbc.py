"""The whole-body QP on the real G1 model: limits, contact constraints, failures, solver backends."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from wbc_push.capturability import polygon_halfplanes
from wbc_push.references import ComReference, MomentumReference, SwingReference, WholeBodyReferences
from wbc_push.robot import standing_configuration
from wbc_push.wbc.qp import WholeBodyQP, contact_wrench_inequalities
from wbc_push.wbc.terms import compute_model_terms

STANCE = ("left", "right")


def _terms(g1, qp, rng=None, joint_noise=0.0, velocity_noise=0.0):
    q = standing_configuration(g1)
    v = np.zeros(g1.model.nv)
    if rng is not None:
        q[7:] += joint_noise * rng.standard_normal(g1.n_joints)
        q[7:] = np.clip(q[7:], g1.q_min, g1.q_max)
        v[6:] = velocity_noise * rng.standard_normal(g1.n_joints)
    return compute_model_terms(g1.model, g1.model.createData(), q, v, qp.contact_frames, qp.orientation_frames)


def _references(terms, com=None, stance=STANCE):
    """Stand on `stance` with the COG at `com` (default: where it is), upright, no swing foot."""
    target = ComReference.at_rest(terms.com if com is None else com)
    return WholeBodyReferences(target, (terms.com, terms.com_velocity), stance, None, np.eye(3), np.eye(3),
                               MomentumReference.off(), None, target.position[:2])


def _standing_qp(g1, config):
    return WholeBodyQP(g1, config)


def test_standing_solution_carries_the_weight(g1, tasks):
    qp = _standing_qp(g1, tasks.wbc)
    terms = _terms(g1, qp)
    sol = qp.solve(terms, _references(terms))
    assert sol.ok, sol.status
    total_fz = sum(w[2] for w in sol.wrenches.values())
    assert total_fz == pytest.approx(g1.total_mass * 9.81, rel=0.02)
    assert np.max(np.abs(sol.acceleration)) < 1.0


def _assert_contact_wrenches_feasible(g1, config, wrenches, tol=1e-5):
    for name, f in wrenches.items():
        foot = next(ft for ft in g1.feet if ft.name == name)
        fx, fy, fz, mx, my, _ = f
        assert fz >= config.min_normal_force - tol
        assert abs(fx) <= config.friction_coefficient * fz + tol
        assert abs(fy) <= config.friction_coefficient * fz + tol
        cop = np.array([-my / fz, mx / fz])
        normals, offsets = polygon_halfplanes(foot.sole_polygon, config.cop_margin)
        assert np.all(normals @ cop <= offsets + tol), f"CoP {cop} outside the {name} sole"


def test_torque_limits_hold_when_the_com_task_demands_more(g1, tasks):
    """Ask the COG to jump 1 m sideways at once: the QP must stay inside the torque and contact limits."""
    qp = _standing_qp(g1, tasks.wbc)
    terms = _terms(g1, qp)
    references = _references(terms, terms.com + np.array([0.0, 1.0, -0.3]))
    qp.com.kp = np.full(3, 5000.0)
    qp.set_references(references)
    unconstrained = qp.com.desired_acceleration(terms)
    assert np.linalg.norm(unconstrained) > 1000.0
    sol = qp.solve(terms, references)
    assert sol.ok, sol.status
    limit = tasks.wbc.torque_limit_scale * g1.tau_max
    assert np.all(np.abs(sol.tau) <= limit + 1e-5)
    assert np.any(np.abs(sol.tau) >= limit - 1e-3), "the task should have driven some joint to its limit"
    _assert_contact_wrenches_feasible(g1, tasks.wbc, sol.wrenches)


def test_cop_in_sole_and_friction_in_pyramid_for_random_states(g1, tasks):
    rng = np.random.default_rng(7)
    qp = _standing_qp(g1, tasks.wbc)
    base_terms = _terms(g1, qp)
    solved = 0
    for _ in range(20):
        terms = _terms(g1, qp, rng, joint_noise=0.05, velocity_noise=0.5)
        sol = qp.solve(terms, _references(terms, base_terms.com + rng.normal(0.0, 0.1, 3)))
        if sol.ok:
            solved += 1
            _assert_contact_wrenches_feasible(g1, tasks.wbc, sol.wrenches)
    assert solved >= 15


def test_contact_rows_encode_the_cop_edges(g1):
    foot = g1.feet[0]
    W, w = contact_wrench_inequalities(foot, mu=0.5, margin=0.0, min_normal_force=1.0)
    fz = 100.0
    inside = np.array([0.0, 0.0, fz, 0.0, -0.1 * fz, 0.0])   # CoP x = −m_y / f_z = 0.1 < 0.12
    outside = np.array([0.0, 0.0, fz, 0.0, -0.13 * fz, 0.0])  # CoP x = 0.13 > 0.12
    assert np.all(W @ inside <= w + 1e-12)
    assert np.any(W @ outside > w)


def test_infeasible_problem_is_reported_not_returned(g1, tasks):
    # 1000 N under each foot of a 33 kg robot, with the legs' torque limits: no (a, f) satisfies that.
    impossible = dataclasses.replace(tasks.wbc, min_normal_force=1000.0, torque_limit_scale=0.1)
    qp = _standing_qp(g1, impossible)
    terms = _terms(g1, qp)
    sol = qp.solve(terms, _references(terms))
    assert not sol.ok
    assert "INFEASIBLE" in sol.status
    assert sol.tau is None and sol.acceleration is None


def test_a_joint_past_its_limit_whose_brake_the_torques_cannot_give_is_solved_without_the_joint_bounds(g1, tasks):
    """An impact has pushed the right ankle roll 2 cm past its limit at 5 rad/s: the acceleration that brings
    it back within the horizon needs more than its 35 N m, so the whole problem has no solution. The answer
    comes from the problem without the joint bounds, marked relaxed, inside every torque and contact row."""
    qp = _standing_qp(g1, tasks.wbc)
    i = g1.joint_names.index("right_ankle_roll_joint")
    q, v = standing_configuration(g1), np.zeros(g1.model.nv)
    q[7 + i], v[6 + i] = g1.q_max[i] + 0.02, 5.0
    terms = compute_model_terms(g1.model, g1.model.createData(), q, v, qp.contact_frames, qp.orientation_frames)
    references = _references(terms)
    qp.set_references(references)
    assert not qp.solver.solve(qp.build(terms, STANCE)).solved        # the full problem: no solution
    sol = qp.solve(terms, references)
    assert sol.ok and sol.relaxed
    assert np.all(np.abs(sol.tau) <= tasks.wbc.torque_limit_scale * g1.tau_max + 1e-6)
    # ... while a state inside the limits is solved with them
    calm = _terms(g1, qp)
    assert not qp.solve(calm, _references(calm)).relaxed


def _single_support_references(terms):
    """Stand on the left foot with the COG over its sole centre; the right sole held 2 cm above where it is."""
    left, right = terms.contacts["left_sole"].translation, terms.contacts["right_sole"].translation
    target = ComReference.at_rest(np.array([left[0] + 0.035, left[1], terms.com[2]]))
    swing = SwingReference("right", right + np.array([0.0, 0.0, 0.02]), np.zeros(3), np.zeros(3), np.eye(3))
    return WholeBodyReferences(target, (terms.com, terms.com_velocity), ("left",), swing, np.eye(3), np.eye(3),
                               MomentumReference.off(), None, target.position[:2])


@pytest.mark.filterwarnings("ignore::qpsolvers.warnings.SparseConversionWarning")
def test_clarabel_through_qpsolvers_agrees_with_proxsuite(g1, tasks):
    """The same problems through our warm-started ProxQP and through Clarabel (an interior-point solver, via
    qpsolvers): standing, and on one foot with a torque limit active.

    Tolerances: ProxQP stops at `solver_eps_abs` (1e-6) on its primal and dual residuals, Clarabel at ~1e-8.
    The accelerations carry the tasks' weights (Hessian eigenvalues from 1e-4 up), so 1e-6 residuals move them
    by well under 1e-5 (measured: 5e-7). The contact wrenches are pinned by the floating-base equations, except
    for the split of the load between two feet: along that internal force only the f_z regularisation (1e-6)
    curves the cost, so it is where the two optima part (measured: 0.02 N, 2e-3 N m in the leg torques). On
    one foot there is no split and the torques agree as closely as the accelerations (measured: 7e-6 N m)."""
    proxqp = _standing_qp(g1, tasks.wbc)
    clarabel = _standing_qp(g1, dataclasses.replace(tasks.wbc, solver="clarabel"))
    assert proxqp.solver.name == "proxsuite" and clarabel.solver.name == "clarabel"
    terms = _terms(g1, proxqp, np.random.default_rng(3), joint_noise=0.02, velocity_noise=0.2)
    limit = tasks.wbc.torque_limit_scale * g1.tau_max
    for references, wrench_tol, tau_tol in ((_references(terms), 0.1, 0.02),
                                            (_single_support_references(terms), 1e-4, 1e-4)):
        a, b = proxqp.solve(terms, references), clarabel.solve(terms, references)
        assert a.ok and b.ok, (a.status, b.status)
        assert a.acceleration == pytest.approx(b.acceleration, abs=1e-5)
        assert a.tau == pytest.approx(b.tau, abs=tau_tol)
        assert set(a.wrenches) == set(b.wrenches) == set(references.stance)
        for foot in references.stance:
            assert a.wrenches[foot] == pytest.approx(b.wrenches[foot], abs=wrench_tol)
        # the net ground wrench is the floating base's: both feet's together agree as closely as on one foot
        net = [sum(s.wrenches.values()) for s in (a, b)]
        assert net[0][:3] == pytest.approx(net[1][:3], abs=1e-3)
    # (on one foot some joint works at its limit: an active inequality, not only the equality-bound optimum)
    assert np.any(np.abs(b.tau) >= limit - 1e-3)


def test_joint_acceleration_bounds_stop_at_the_limit(g1, tasks):
    qp = WholeBodyQP(g1, tasks.wbc)
    h = tasks.wbc.joint_limit_horizon
    q = g1.q_max - 1e-3
    v = np.full(g1.n_joints, 1.0)
    lower, upper = qp.joint_acceleration_bounds(q, v)
    assert np.all(lower <= upper)
    assert np.all(q + v * h + 0.5 * upper * h * h <= g1.q_max + 1e-9)
    past = g1.q_max + 0.01
    lower, upper = qp.joint_acceleration_bounds(past, np.zeros(g1.n_joints))
    assert np.all(upper < 0.0)  # already past the limit: only braking back is allowed


def test_model_terms_mass_matrix_is_the_full_symmetric_crba(g1):
    """The terms take pinocchio's M as it comes (no symmetrisation): it must be the whole matrix."""
    rng = np.random.default_rng(3)
    q = pin.integrate(g1.model, standing_configuration(g1), rng.normal(0.0, 0.3, g1.model.nv))
    v = rng.normal(0.0, 1.0, g1.model.nv)
    terms = compute_model_terms(g1.model, None, q, v, ("left_sole",), ())
    upper = pin.crba(g1.model, g1.model.createData(), q).copy()
    reference = np.triu(upper) + np.triu(upper, 1).T
    np.testing.assert_allclose(terms.mass_matrix, reference, atol=1e-10)


def test_swing_foot_rows_give_the_world_frame_acceleration_of_the_sole(g1):
    """With zero gains and zero target, A a − b is the sole's classical acceleration in the world frame
    (linear, angular), as pinocchio computes it for any (q, v, a)."""
    from wbc_push.wbc.tasks import SwingFootTask

    rng = np.random.default_rng(5)
    q = pin.integrate(g1.model, standing_configuration(g1), rng.normal(0.0, 0.3, g1.model.nv))
    v, a = rng.normal(0.0, 1.0, g1.model.nv), rng.normal(0.0, 3.0, g1.model.nv)
    terms = compute_model_terms(g1.model, None, q, v, ("left_sole",), ())
    task = SwingFootTask("left_sole", 1.0, np.zeros(6), np.zeros(6))
    task.set_target(np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3))
    A, b = task.rows(terms)
    data = g1.model.createData()
    pin.forwardKinematics(g1.model, data, q, v, a)
    fid = g1.model.getFrameId("left_sole")
    expected = pin.getFrameClassicalAcceleration(g1.model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(A @ a - b, np.concatenate([expected.linear, expected.angular]), atol=1e-8)


def _warm_start_sequence():
    """tests/data/make_warm_start_sequence.py (it reads and writes the stored sequence) as a module."""
    path = Path(__file__).parent / "data" / "make_warm_start_sequence.py"
    spec = importlib.util.spec_from_file_location("make_warm_start_sequence", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_warm_start_that_fails_is_solved_again_from_scratch(g1, tasks):
    """A stored sequence of QP inputs (tests/data/warm_start_sequence.json.gz, after a walking capture step of the
    demo's walking push): warm-started with the first tick's preconditioner, ProxQP reported feasible problems
    of it infeasible. Replayed through a new QP, those solves are retried from scratch (`retries`), and every
    tick returns a solution (none would have given the safe command), the one a fresh solver finds."""
    sequence = _warm_start_sequence()
    data = sequence.load()
    qp, solutions, retries = sequence.replay(data, g1, tasks)
    assert qp.solver.retries == retries[-1] > 0, "the stored sequence no longer fails a warm start: record it again"
    assert all(s.ok for s in solutions), [s.status for s in solutions if not s.ok]
    retried = [k for k in range(1, len(retries)) if retries[k] > retries[k - 1]]
    assert retried and retries[0] == 0
    for k in retried:
        fresh = WholeBodyQP(g1, tasks.wbc)
        expected = fresh.solve(sequence.terms(data, k, g1, fresh), sequence.references(data, k))
        assert expected.ok and fresh.solver.retries == 0
        np.testing.assert_allclose(solutions[k].acceleration, expected.acceleration, atol=1e-9)
        np.testing.assert_allclose(solutions[k].tau, expected.tau, atol=1e-9)


@pytest.mark.slow
def test_the_walking_push_whose_warm_starts_fail_reaches_the_motors_without_a_safe_command(g1, tasks):
    # Walking, pushed from the front early in a step (the demo's walking push): the capture step's problems
    # were reported infeasible twice by the warm-started solver with the first tick's preconditioner,
    # although feasible (a fresh solver solves them); each gave a safe command. (The stored sequence of the
    # test above is recorded from this trial.)
    from wbc_push.analysis.reproduce import push_phase
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    push = PushRequest("pelvis", 180.0, 0.3, 0.1)
    run = TrialRun(TrialSpec(gait="walk", steps=6, phase=push_phase(tasks, 0.5), push=push), g1, tasks, metrics=False)
    run.run_until(3.9)
    assert run.controller.locomotion.capture_steps and not run.fell
    assert run.controller.qp.solver.retries > 0
    assert run.controller.stats.qp_failures == 0


def test_a_reused_problem_equals_a_fresh_one_after_other_stances_and_a_new_posture_weight(g1, tasks):
    """`build` rewrites its per-stance buffers in place: what another stance's build or an earlier tick left
    in them, or a changed posture weight, must not leak into the next problem."""
    rng = np.random.default_rng(3)
    reused = _standing_qp(g1, tasks.wbc)
    for stance in (STANCE, ("left",), STANCE):
        reused.build(_terms(g1, reused, rng, 0.05, 0.5), stance)
    reused.posture.weight *= 3.0
    fresh = _standing_qp(g1, tasks.wbc)
    fresh.posture.weight = reused.posture.weight
    terms = _terms(g1, fresh, rng, 0.05, 0.5)
    for stance in (STANCE, ("left",)):
        expected, got = fresh.build(terms, stance), reused.build(terms, stance)
        for field in dataclasses.fields(expected):
            assert np.array_equal(getattr(expected, field.name), getattr(got, field.name)), (stance, field.name)


def test_the_planned_reading_is_the_imu_acceleration_pinocchio_gives_for_the_planned_motion(g1, tasks):
    """`planned_reading`'s IMU acceleration (a rigid-body formula on the base) equals pinocchio's classical
    acceleration of the IMU frame for (q, v, a); its force and ZMP are the planned wrenches' (eq. 4)."""
    qp = _standing_qp(g1, tasks.wbc)
    rng = np.random.default_rng(3)
    terms = _terms(g1, qp, rng, joint_noise=0.05, velocity_noise=0.5)
    terms.v[:6] = rng.standard_normal(6) * 0.4
    terms = compute_model_terms(g1.model, g1.model.createData(), terms.q, terms.v, qp.contact_frames,
                                qp.orientation_frames)
    sol = qp.solve(terms, _references(terms))
    assert sol.ok, sol.status
    data = g1.model.createData()
    pin.forwardKinematics(g1.model, data, terms.q, terms.v, sol.acceleration)
    imu = g1.model.getFrameId(g1.imu_link)
    expected = pin.getFrameClassicalAcceleration(g1.model, data, imu, pin.LOCAL_WORLD_ALIGNED).linear
    reading = sol.expected
    assert reading.imu_acceleration == pytest.approx(expected, abs=1e-9)
    frames = {f.name: f.sole_frame for f in g1.feet}
    world = sum(terms.contacts[frames[name]].rotation @ w[:3] for name, w in sol.wrenches.items())
    assert reading.force == pytest.approx(world, abs=1e-9)
    soles = [terms.contacts[f.sole_frame] for f in g1.feet]
    lo = min(s.translation[0] for s in soles) - 0.1
    hi = max(s.translation[0] for s in soles) + 0.15
    assert lo < reading.zmp[0] < hi
