"""Whole-body inverse-dynamics QP over x = (a, f): joint accelerations and stance-foot wrenches.

    min_x  Σ_k w_k ‖A_k a − b_k‖² + w_a ‖a‖² + w_f ‖f‖²
    s.t.   M_u a + h_u = J_uᵀ f                       floating-base dynamics (6 rows)
           J_i a + J̇_i v = −K_s J_i v                 stance feet do not accelerate (drift damped)
           |M_a a + h_a − J_aᵀ f| ≤ s τ_max            torque limits (τ is linear in x)
           f_z ≥ f_min, |f_x|,|f_y| ≤ μ f_z           unilateral contact, friction pyramid
           CoP = (−m_y, m_x)/f_z inside the shrunk sole, |m_z| ≤ μ r f_z
           a_min(q, v) ≤ a_j ≤ a_max(q, v)             joint position and velocity limits
τ = M_a a + h_a − J_aᵀ f is what the motors are asked for. Wrenches are in each sole frame.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from wbc_push.capturability import polygon_halfplanes
from wbc_push.references import WholeBodyReferences
from wbc_push.robot import FootSpec, RobotSpec
from wbc_push.taskfile import WbcConfig
from wbc_push.wbc.solvers import INFINITY, QpProblem, make_solver
from wbc_push.wbc.tasks import AngularMomentumTask, ComTask, OrientationTask, PostureTask, SwingFootTask
from wbc_push.wbc.terms import ModelTerms

BASE_DOFS = 6
WRENCH = 6


def contact_wrench_inequalities(foot: FootSpec, mu: float, margin: float,
                                min_normal_force: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows W (k×6) and bounds w (k) with W f ≤ w for a sole wrench f = (f_x, f_y, f_z, m_x, m_y, m_z)."""
    normals, offsets = polygon_halfplanes(foot.sole_polygon, margin)
    if np.any(offsets <= 0):
        raise ValueError(f"sole polygon of the {foot.name} foot does not contain its sole frame origin "
                         f"after a {margin} m margin")
    rows = [[0, 0, -1, 0, 0, 0], [1, 0, -mu, 0, 0, 0], [-1, 0, -mu, 0, 0, 0],
            [0, 1, -mu, 0, 0, 0], [0, -1, -mu, 0, 0, 0]]
    for (nx, ny), d in zip(normals, offsets, strict=True):
        rows.append([0, 0, -d, ny, -nx, 0])  # n · (−m_y, m_x) ≤ d f_z
    torsion = mu * float(offsets.min())
    rows += [[0, 0, -torsion, 0, 0, 1], [0, 0, -torsion, 0, 0, -1]]
    bounds = np.zeros(len(rows))
    bounds[0] = -min_normal_force
    return np.array(rows, float), bounds


@dataclass
class _Layout:
    """The problem's arrays for one stance, kept from tick to tick: each build rewrites the rows and entries
    that change (the rest, such as the contact rows, the zero blocks and the wrench regularisation, was
    written once). `H_start` is the Hessian's acceleration block before the dense tasks: the acceleration
    regularisation plus the posture weight `posture_weight` on the actuated joints."""

    nx: int
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray
    H_start: np.ndarray
    posture_weight: float


@dataclass(frozen=True)
class WbcSolution:
    """Result of one QP tick. `ok` is False when the solver failed or its answer broke a constraint."""

    ok: bool
    status: str
    acceleration: np.ndarray | None
    tau: np.ndarray | None
    wrenches: dict[str, np.ndarray] = field(default_factory=dict)
    build_time_s: float = 0.0
    solve_time_s: float = 0.0
    relaxed: bool = False        # solved only without the joint bounds (see `WholeBodyQP.solve`)


class WholeBodyQP:
    """The inverse-dynamics QP with its tasks; `solve(terms, stance)` runs one tick."""

    def __init__(self, robot: RobotSpec, config: WbcConfig) -> None:
        self.robot, self.config = robot, config
        self.nv = robot.model.nv
        self.n_joints = robot.n_joints
        self.feet = {foot.name: foot for foot in robot.feet}
        self.com = ComTask(config.com.weight, config.com.kp, config.com.kd)
        self.angular_momentum = AngularMomentumTask(config.angular_momentum_weight, config.angular_momentum_kd)
        self.torso = OrientationTask(robot.torso_link, config.torso_orientation.weight,
                                     config.torso_orientation.kp, config.torso_orientation.kd)
        self.pelvis = OrientationTask(robot.base_link, config.pelvis_orientation.weight,
                                      config.pelvis_orientation.kp, config.pelvis_orientation.kd)
        self.posture = PostureTask(config.posture.weight, float(config.posture.kp[0]), float(config.posture.kd[0]))
        self.posture.set_target(robot.q_standing)
        swing = config.swing_foot
        self.swing = {foot.name: SwingFootTask(foot.sole_frame, swing.weight, swing.kp, swing.kd)
                      for foot in robot.feet}
        self.dense_tasks = [self.com, self.angular_momentum, self.torso, self.pelvis]
        n_task_rows = 12 + 6 * len(self.swing)  # COG 3, angular momentum 3, two orientations, swing feet 6
        self._task_rows = np.zeros((n_task_rows, self.nv))
        self._task_targets = np.zeros(n_task_rows)
        self._task_weights = np.zeros(n_task_rows)
        self.contact_rows = {
            name: contact_wrench_inequalities(foot, config.friction_coefficient, config.cop_margin,
                                              config.min_normal_force)
            for name, foot in self.feet.items()
        }
        self.tau_limit = config.torque_limit_scale * robot.tau_max
        self.solver = make_solver(config.solver, config.solver_eps_abs, config.solver_max_iter)
        self._layouts: dict[tuple[str, ...], _Layout] = {}

    @property
    def contact_frames(self) -> tuple[str, ...]:
        return tuple(f.sole_frame for f in self.robot.feet)

    @property
    def orientation_frames(self) -> tuple[str, ...]:
        return (self.robot.torso_link, self.robot.base_link)

    def joint_acceleration_bounds(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Acceleration bounds that keep q and v inside their limits over the configured horizon."""
        h = self.config.joint_limit_horizon
        r = self.robot
        drift = q + v * h
        pos_lo, pos_hi = (r.q_min - drift) * (2.0 / h**2), (r.q_max - drift) * (2.0 / h**2)
        vel_lo, vel_hi = (-r.v_max - v) * (1.0 / h), (r.v_max - v) * (1.0 / h)
        lower, upper = np.maximum(pos_lo, vel_lo), np.minimum(pos_hi, vel_hi)
        # Already past a limit, the two intervals do not meet: brake as hard as the velocity bound allows.
        crossed = lower > upper
        if crossed.any():
            brake = np.where(pos_hi < vel_lo, vel_lo, vel_hi)
            lower[crossed] = upper[crossed] = brake[crossed]
        return lower, upper

    def _layout(self, stance: tuple[str, ...]) -> _Layout:
        """The parts of the problem that depend only on which feet are in stance, built once."""
        layout = self._layouts.get(stance)
        if layout is not None:
            return layout
        nv, n = self.nv, self.n_joints
        nx = nv + WRENCH * len(stance)
        n_contact_rows = sum(self.contact_rows[s][0].shape[0] for s in stance)
        C = np.zeros((n + n_contact_rows, nx))
        lower = np.full(n + n_contact_rows, -INFINITY)
        upper = np.zeros(n + n_contact_rows)
        row = n
        for i, s in enumerate(stance):
            W, w = self.contact_rows[s]
            C[row: row + W.shape[0], nv + WRENCH * i: nv + WRENCH * (i + 1)] = W
            upper[row: row + W.shape[0]] = w
            row += W.shape[0]
        H = np.diag(np.concatenate([np.full(nv, self.config.acceleration_weight),
                                    np.tile(self.config.wrench_weight, len(stance))]))
        n_eq = BASE_DOFS + WRENCH * len(stance)
        layout = _Layout(nx, H, np.zeros(nx), np.zeros((n_eq, nx)), np.zeros(n_eq), C, lower, upper,
                         np.full(nx, -INFINITY), np.full(nx, INFINITY), np.zeros((n_eq - BASE_DOFS, nv)),
                         np.zeros(n_eq - BASE_DOFS), np.zeros((nv, nv)), math.nan)
        self._layouts[stance] = layout
        return layout

    def build(self, terms: ModelTerms, stance: tuple[str, ...]) -> QpProblem:
        """The problem of this tick. Its arrays are this QP's buffers for the stance: valid until the next
        build for the same stance (the solver copies what it keeps)."""
        nv, n = self.nv, self.n_joints
        layout = self._layout(stance)
        H, g = layout.H, layout.g
        # the posture task, A = [0 I] on the joints: w on H's joint diagonal, −w b on g
        if layout.posture_weight != self.posture.weight:
            layout.H_start[:] = np.diag(np.full(nv, self.config.acceleration_weight))
            layout.H_start.flat[BASE_DOFS * (nv + 1)::nv + 1] += self.posture.weight
            layout.posture_weight = self.posture.weight
        g[:BASE_DOFS] = 0.0
        g[BASE_DOFS:nv] = -self.posture.weight * self.posture.joint_accelerations(terms)

        # All dense tasks at once: H += Aᵀ W A, g −= Aᵀ W b.
        A_tasks, b_tasks, w_tasks = self._task_rows, self._task_targets, self._task_weights
        row = 0
        swinging = [task for name, task in self.swing.items() if task.active and name not in stance]
        for task in (*self.dense_tasks, *swinging):
            A_task, b_task = task.rows(terms)
            k = b_task.shape[0]
            A_tasks[row: row + k] = A_task
            b_tasks[row: row + k] = b_task
            w_tasks[row: row + k] = task.weight
            row += k
        WA_t = A_tasks[:row].T * w_tasks[:row]
        np.add(layout.H_start, WA_t @ A_tasks[:row], out=H[:nv, :nv])
        g[:nv] -= WA_t @ b_tasks[:row]

        jac = layout.jacobian
        drift = layout.drift
        for i, s in enumerate(stance):
            contact = terms.contacts[self.feet[s].sole_frame]
            jac[WRENCH * i: WRENCH * (i + 1)] = contact.jacobian
            drift[WRENCH * i: WRENCH * (i + 1)] = contact.drift
        M, h = terms.mass_matrix, terms.nonlinear
        jac_t = jac.T
        A, b = layout.A, layout.b
        A[:BASE_DOFS, :nv] = M[:BASE_DOFS]
        np.negative(jac_t[:BASE_DOFS], out=A[:BASE_DOFS, nv:])
        A[BASE_DOFS:, :nv] = jac
        np.negative(h[:BASE_DOFS], out=b[:BASE_DOFS])
        b[BASE_DOFS:] = -drift - self.config.stance_velocity_gain * (jac @ terms.v)

        C, lower, upper = layout.C, layout.lower, layout.upper
        C[:n, :nv] = M[BASE_DOFS:]
        np.negative(jac_t[BASE_DOFS:], out=C[:n, nv:])
        tau0 = h[BASE_DOFS:]
        np.subtract(-self.tau_limit, tau0, out=lower[:n])
        np.subtract(self.tau_limit, tau0, out=upper[:n])

        lb, ub = layout.lb, layout.ub
        lb[BASE_DOFS:nv], ub[BASE_DOFS:nv] = self.joint_acceleration_bounds(terms.q[7:], terms.v[BASE_DOFS:])
        return QpProblem(H, g, A, b, C, lower, upper, lb, ub)

    def torques(self, terms: ModelTerms, x: np.ndarray, problem: QpProblem) -> np.ndarray:
        """τ = M_a a + h_a − J_aᵀ f: the problem's torque rows times x, plus h_a."""
        return problem.C[: self.n_joints] @ x + terms.nonlinear[BASE_DOFS:]

    def check(self, problem: QpProblem, x: np.ndarray) -> str | None:
        """Why the solver's x must not reach the motors, or None: non-finite, or a torque or contact row broken
        by more than the task file's `check_tolerance` (relative to the bound, plus 1).

        The torque rows come first in C, so one product checks torque limits, friction, CoP and f_z ≥ f_min.
        """
        tol = self.config.check_tolerance
        Cx = problem.C @ x
        if not math.isfinite(Cx.sum()):
            return "non-finite solution"
        excess = np.maximum(Cx - problem.upper, problem.lower - Cx)   # > 0 where a row is broken
        if (excess > tol * (1.0 + np.minimum(np.abs(problem.upper), np.abs(problem.lower)))).any():
            rows = np.flatnonzero(excess > tol)
            kind = "torque limit" if rows.size and rows[0] < self.n_joints else "contact wrench cone"
            return f"{kind} violated"
        return None

    def set_references(self, references: WholeBodyReferences) -> None:
        """Every task target of this tick from `references` (the only place they are written)."""
        r = references
        self.com.set_measurement(*r.com_feedback)
        self.com.set_target(r.com.position, r.com.velocity, r.com.acceleration)
        self.angular_momentum.weight = r.momentum.weight
        self.angular_momentum.set_target(r.momentum.target, r.momentum.rate)
        self.torso.set_target(r.torso)
        self.pelvis.set_target(r.pelvis)
        swing = r.swing
        for name, task in self.swing.items():
            task.active = swing is not None and name == swing.foot
            if task.active:
                task.set_target(swing.position, swing.velocity, swing.acceleration, swing.rotation)

    def solve(self, terms: ModelTerms, references: WholeBodyReferences) -> WbcSolution:
        """One tick: the tasks take `references`, the problem is built at `terms` for the references' stance
        and solved; an answer that breaks a torque or contact row is reported, not returned.

        A joint past its position limit, or fast near it (an impact pushes an ankle roll over it), asks for a
        braking acceleration its torque limit may not give: the problem has no solution. It is then solved
        once more without the joint bounds (torque and contact rows unchanged); the command is clipped to the
        position and velocity limits anyway (`wbc_push.command`)."""
        start = time.perf_counter()
        self.set_references(references)
        stance = references.stance
        problem = self.build(terms, stance)
        build_time = time.perf_counter() - start
        result = self.solver.solve(problem)
        relaxed = False
        if not result.solved or result.x is None:
            problem.lb[BASE_DOFS:self.nv], problem.ub[BASE_DOFS:self.nv] = -INFINITY, INFINITY
            first = result
            result = self.solver.solve(problem)
            result = dataclasses.replace(result, solve_time_s=first.solve_time_s + result.solve_time_s)
            relaxed = True
        if not result.solved or result.x is None:
            return WbcSolution(False, result.status, None, None, build_time_s=build_time,
                               solve_time_s=result.solve_time_s)
        x = result.x
        violation = self.check(problem, x)
        if violation is not None:
            self.solver.reset()
            return WbcSolution(False, violation, None, None, build_time_s=build_time,
                               solve_time_s=result.solve_time_s)
        tau = self.torques(terms, x, problem)
        wrenches = {s: x[self.nv + WRENCH * i: self.nv + WRENCH * (i + 1)].copy() for i, s in enumerate(stance)}
        return WbcSolution(True, result.status, x[: self.nv].copy(), tau, wrenches, build_time, result.solve_time_s,
                           relaxed)
