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
from wbc_push.estimation_kernels import zmp_from_foot_wrenches
from wbc_push.references import WholeBodyReferences
from wbc_push.robot import FootSpec, RobotSpec
from wbc_push.taskfile import WbcConfig
from wbc_push.wbc import assembly
from wbc_push.wbc.solvers import INFINITY, QpProblem, make_solver
from wbc_push.wbc.tasks import AngularMomentumTask, ComTask, OrientationTask, PostureTask, SwingFootTask
from wbc_push.wbc.terms import ModelTerms

BASE_DOFS = assembly.BASE_DOFS
WRENCH = assembly.WRENCH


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
    expected: PlannedReading | None = None   # what the sensors should read if the robot follows this solution


@dataclass(frozen=True)
class PlannedReading:
    """What the stance feet and the pelvis IMU would measure if the robot moved as the solution plans, with no
    external force: the planned ground force (world), its ZMP, and the IMU's classical linear acceleration
    (world). Push sensing compares the measured CMP − ZMP with the one these give (`cmp.expected_separation`)."""

    zmp: np.ndarray                # (x, y)
    force: np.ndarray              # (3,) Σ of the stance wrenches' forces, world
    imu_acceleration: np.ndarray   # (3,) world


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
        imu = robot.model.frames[robot.model.getFrameId(robot.imu_link)]
        base = robot.model.frames[robot.model.getFrameId(robot.base_link)]
        self.imu_offset = np.array((base.placement.inverse() * imu.placement).translation)  # in the base frame
        self.solver = make_solver(config.solver, config.solver_eps_abs, config.solver_max_iter)
        self._layouts: dict[tuple[str, ...], _Layout] = {}

    @property
    def contact_frames(self) -> tuple[str, ...]:
        return tuple(f.sole_frame for f in self.robot.feet)

    @property
    def orientation_frames(self) -> tuple[str, ...]:
        return (self.robot.torso_link, self.robot.base_link)

    def joint_acceleration_bounds(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Acceleration bounds that keep q and v inside their limits over the configured horizon
        (`assembly.joint_acceleration_bounds`)."""
        r = self.robot
        lower, upper = np.empty(q.size), np.empty(q.size)
        assembly.joint_acceleration_bounds(np.asarray(q, float), np.asarray(v, float), r.q_min, r.q_max, r.v_max,
                                           self.config.joint_limit_horizon, lower, upper)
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
        """The problem of this tick (`assembly.build_problem`). Its arrays are this QP's buffers for the stance:
        valid until the next build for the same stance (the solver copies what it keeps)."""
        nv = self.nv
        layout = self._layout(stance)
        if layout.posture_weight != self.posture.weight:
            layout.H_start[:] = np.diag(np.full(nv, self.config.acceleration_weight))
            layout.H_start.flat[BASE_DOFS * (nv + 1)::nv + 1] += self.posture.weight
            layout.posture_weight = self.posture.weight
        jac, drift = layout.jacobian, layout.drift
        for i, s in enumerate(stance):
            contact = terms.contacts[self.feet[s].sole_frame]
            jac[WRENCH * i: WRENCH * (i + 1)] = contact.jacobian
            drift[WRENCH * i: WRENCH * (i + 1)] = contact.drift
        swinging = [task for name, task in self.swing.items() if task.active and name not in stance]
        swing = swinging[0] if swinging else next(iter(self.swing.values()))
        foot = terms.contacts[swing.frame]
        com, torso, pelvis, momentum, posture = self.com, self.torso, self.pelvis, self.angular_momentum, self.posture
        com_now, com_velocity = com.feedback(terms)
        t_torso, t_pelvis = terms.orientations[torso.frame], terms.orientations[pelvis.frame]
        r = self.robot
        assembly.build_problem(
            layout.H_start, layout.H, layout.g, layout.A, layout.b, layout.C, layout.lower, layout.upper,
            layout.lb, layout.ub, self._task_rows, self._task_targets, self._task_weights,
            terms.q, terms.v, terms.mass_matrix, terms.nonlinear, jac, drift, self.config.stance_velocity_gain,
            self.tau_limit,
            terms.com_jacobian, terms.com_drift, com_now, com_velocity, com.targets(), com.kp, com.kd,
            com.weight,
            terms.centroidal_map, terms.centroidal_drift, terms.momentum, momentum.target, momentum.target_rate,
            float(momentum.kd), float(momentum.weight),
            t_torso.jacobian, t_torso.drift, t_torso.rotation, t_torso.angular_velocity, torso.target, torso.kp,
            torso.kd, torso.weight,
            t_pelvis.jacobian, t_pelvis.drift, t_pelvis.rotation, t_pelvis.angular_velocity, pelvis.target,
            pelvis.kp, pelvis.kd, pelvis.weight,
            bool(swinging), foot.jacobian, foot.drift, foot.rotation, foot.translation, swing.targets(),
            swing.rotation, swing.kp, swing.kd, swing.weight,
            posture.target, posture.kp, posture.kd, posture.weight,
            r.q_min, r.q_max, r.v_max, self.config.joint_limit_horizon)
        return QpProblem(layout.H, layout.g, layout.A, layout.b, layout.C, layout.lower, layout.upper, layout.lb,
                         layout.ub)

    def torques(self, terms: ModelTerms, x: np.ndarray, problem: QpProblem) -> np.ndarray:
        """τ = M_a a + h_a − J_aᵀ f: the problem's torque rows times x, plus h_a."""
        return self._finish(terms, x, problem)[0]

    def check(self, problem: QpProblem, x: np.ndarray, terms: ModelTerms | None = None) -> str | None:
        """Why the solver's x must not reach the motors, or None: non-finite, or a torque or contact row broken
        by more than the task file's `check_tolerance` (relative to the bound, plus 1).

        The torque rows come first in C, so one product checks torque limits, friction, CoP and f_z ≥ f_min.
        """
        return self._finish(terms, x, problem)[1]

    def _finish(self, terms: ModelTerms | None, x: np.ndarray, problem: QpProblem) -> tuple[np.ndarray, str | None]:
        """τ and the check's verdict from one product C x (`assembly.torques_and_check`)."""
        nle = terms.nonlinear if terms is not None else np.zeros(self.nv)
        tau, row = assembly.torques_and_check(problem.C, problem.lower, problem.upper, x, nle, self.n_joints,
                                              self.config.check_tolerance)
        if row == -1:
            return tau, None
        if row == -2:
            return tau, "non-finite solution"
        return tau, "torque limit violated" if row < self.n_joints else "contact wrench cone violated"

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
        tau, violation = self._finish(terms, x, problem)
        if violation is not None:
            self.solver.reset()
            return WbcSolution(False, violation, None, None, build_time_s=build_time,
                               solve_time_s=result.solve_time_s)
        wrenches = {s: x[self.nv + WRENCH * i: self.nv + WRENCH * (i + 1)].copy() for i, s in enumerate(stance)}
        acceleration = x[: self.nv].copy()
        return WbcSolution(True, result.status, acceleration, tau, wrenches, build_time, result.solve_time_s,
                           relaxed, self.planned_reading(terms, acceleration, wrenches))

    def planned_reading(self, terms: ModelTerms, acceleration: np.ndarray, wrenches: dict[str, np.ndarray]
                        ) -> PlannedReading | None:
        """The sensors' reading this solution plans (`PlannedReading`); None without a stance foot.

        The ZMP and force are eq. (4) over the planned sole wrenches. The IMU, at r in the base frame, has the
        classical acceleration R (a + ω × v + α × r + ω × (ω × r)), with (v, ω) the base's velocity and (a, α)
        its planned spatial acceleration, both in the base frame (the free flyer's first six entries)."""
        if not wrenches:
            return None
        contacts = [terms.contacts[self.feet[s].sole_frame] for s in wrenches]
        zmp, force = zmp_from_foot_wrenches(tuple(c.translation for c in contacts), tuple(c.rotation for c in contacts),
                                            tuple(wrenches.values()))
        vx, vy, vz, wx, wy, wz = terms.v[:6].tolist()
        ax, ay, az, bx, by, bz = acceleration[:6].tolist()
        rx, ry, rz = self.imu_offset.tolist()
        ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx      # ω × r
        local = np.array([ax + (wy * vz - wz * vy) + (by * rz - bz * ry) + (wy * uz - wz * uy),
                          ay + (wz * vx - wx * vz) + (bz * rx - bx * rz) + (wz * ux - wx * uz),
                          az + (wx * vy - wy * vx) + (bx * ry - by * rx) + (wx * uy - wy * ux)])
        rotation = terms.orientations[self.robot.base_link].rotation
        return PlannedReading(zmp, force, rotation @ local)
