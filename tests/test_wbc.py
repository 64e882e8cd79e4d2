"""The whole-body QP on the real G1 model: limits, contact constraints, failures, solver backends."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from wbc_push.capturability import polygon_halfplanes
from wbc_push.references import ComReference, MomentumReference, WholeBodyReferences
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


def test_qpsolvers_backend_agrees_with_proxsuite(g1, tasks):
    import qpsolvers

    name = qpsolvers.available_solvers[0]
    a = _standing_qp(g1, tasks.wbc)
    b = _standing_qp(g1, dataclasses.replace(tasks.wbc, solver=name))
    terms = _terms(g1, a, np.random.default_rng(3), joint_noise=0.02, velocity_noise=0.2)
    sa, sb = a.solve(terms, _references(terms)), b.solve(terms, _references(terms))
    assert sa.ok and sb.ok
    # Same optimum up to solver tolerance; the wrench split between the feet is only weakly regularised,
    # so torques agree to a few hundredths of a newton-metre, accelerations closely.
    assert sa.acceleration == pytest.approx(sb.acceleration, abs=1e-3)
    assert sa.tau == pytest.approx(sb.tau, abs=0.05)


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
    from wbc_push.wbc.tasks import SwingFootTask, cross3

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
    np.testing.assert_allclose(cross3(np.array([1.0, 2.0, 3.0]), np.array([-2.0, 0.5, 4.0])),
                               np.cross([1.0, 2.0, 3.0], [-2.0, 0.5, 4.0]))


def test_a_warm_start_that_fails_is_solved_again_from_scratch(g1, tasks):
    # Walking, pushed from the front early in a step (the demo's walking push): the capture step's problems
    # were reported infeasible twice by the warm-started solver with the first tick's preconditioner,
    # although feasible (a fresh solver solves them); each gave a safe command.
    from wbc_push.analysis.reproduce import push_phase
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    push = PushRequest("pelvis", 180.0, 0.3, 0.1)
    run = TrialRun(TrialSpec(gait="walk", steps=6, phase=push_phase(tasks, 0.5), push=push), g1, tasks, metrics=False)
    run.run_until(3.9)
    assert run.controller.locomotion.capture_steps and not run.fell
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
