"""The whole-body QP's assembly as one compiled kernel (numba, cached on disk): arrays in, the problem's arrays
written in place. `wbc.qp.WholeBodyQP.build` gathers the tick's model terms and task targets and calls it;
the formulation is the one in `wbc.qp`'s docstring, the tasks' rows those of `wbc.tasks`.

With x = (a, f) over nv accelerations and 6 wrench entries per stance foot:

    H = H₀ + Σ_k w_k A_kᵀ A_k  (acceleration block),   g = −w_p b_p (posture) − Σ_k w_k A_kᵀ b_k
    A = [[M_u, −J_uᵀ], [J, 0]],   b = [−h_u; −J̇v − K_s J v]
    C = [[M_a, −J_aᵀ], [contact rows]],   −s τ_max − h_a ≤ M_a a − J_aᵀ f ≤ s τ_max − h_a
    lb ≤ a_j ≤ ub  from the joint position and velocity limits over a horizon

(u: the 6 floating-base rows, a: the actuated ones). The contact rows of C and their bounds, the zero blocks
and the wrench regularisation of H depend only on the stance: written once per stance, not here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BASE_DOFS = 6
WRENCH = 6


@njit(cache=True)
def matmul_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A B, by loops (small matrices: numba's BLAS-backed `@` costs seconds of compile time)."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            total = 0.0
            for k in range(A.shape[1]):
                total += A[i, k] * B[k, j]
            out[i, j] = total


@njit(cache=True)
def copy_into(src: np.ndarray, src_row: int, dst: np.ndarray, dst_row: int, dst_col: int, rows: int) -> None:
    """dst[dst_row + i, dst_col + j] = src[src_row + i, j] for `rows` rows (loops: a slice assignment costs
    numba seconds of compile time)."""
    for i in range(rows):
        for j in range(src.shape[1]):
            dst[dst_row + i, dst_col + j] = src[src_row + i, j]


@njit(cache=True)
def matvec_into(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """out = A x, by loops."""
    for i in range(A.shape[0]):
        total = 0.0
        for k in range(A.shape[1]):
            total += A[i, k] * x[k]
        out[i] = total


@njit(cache=True)
def rotation_error(target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """log(R* Rᵀ): the rotation vector from R to the target R*, in the world."""
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = target[i, 0] * R[j, 0] + target[i, 1] * R[j, 1] + target[i, 2] * R[j, 2]
    return log3(E)


@njit(cache=True)
def log3(R: np.ndarray) -> np.ndarray:
    """The rotation vector θu of a rotation matrix (pinocchio's `log3`: θ = acos((tr R − 1)/2), then
    θ/(2 sin θ) (R − Rᵀ)∨, the series 1/2 below θ ≈ 6e-6, the explicit formula within 1e-2 of π)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr >= 3.0:
        tr, theta = 3.0, 0.0
    elif tr <= -1.0:
        tr, theta = -1.0, math.pi
    else:
        theta = math.acos((tr - 1.0) / 2.0)
    out = np.empty(3)
    if theta >= math.pi - 1e-2:
        cphi = -(tr - 1.0) / 2.0
        beta = theta * theta / (1.0 + cphi)
        for i in range(3):
            j, k = (i + 2) % 3, (i + 1) % 3      # (2, 1), (0, 2), (1, 0)
            tmp = (R[i, i] + cphi) * beta
            out[i] = (1.0 if R[j, k] > R[k, j] else -1.0) * (math.sqrt(tmp) if tmp > 0.0 else 0.0)
        return out
    t = (theta / math.sin(theta) if theta > 6.0554544523933395e-06 else 1.0) / 2.0
    out[0] = t * (R[2, 1] - R[1, 2])
    out[1] = t * (R[0, 2] - R[2, 0])
    out[2] = t * (R[1, 0] - R[0, 1])
    return out


@njit(cache=True)
def com_rows(J: np.ndarray, drift: np.ndarray, com: np.ndarray, velocity: np.ndarray, target: np.ndarray,
             kp: np.ndarray, kd: np.ndarray, A: np.ndarray, b: np.ndarray) -> None:
    """COG tracking: A = J_com, b = c̈* + Kp (c* − c) + Kd (ċ* − ċ) − J̇_com v (`target` rows: c*, ċ*, c̈*)."""
    copy_into(J, 0, A, 0, 0, 3)
    for i in range(3):
        b[i] = target[2, i] + kp[i] * (target[0, i] - com[i]) + kd[i] * (target[1, i] - velocity[i]) - drift[i]


@njit(cache=True)
def momentum_rows(Ag: np.ndarray, Ag_drift: np.ndarray, momentum: np.ndarray, target: np.ndarray,
                  rate: np.ndarray, kd: float, A: np.ndarray, b: np.ndarray) -> None:
    """Centroidal angular momentum: A = A_g,ang, b = L̇* − Kd (L − L*) − Ȧ_g,ang v."""
    copy_into(Ag, 3, A, 0, 0, 3)
    for i in range(3):
        b[i] = rate[i] - kd * (momentum[3 + i] - target[i]) - Ag_drift[3 + i]


@njit(cache=True)
def posture_accelerations(target: np.ndarray, q: np.ndarray, v: np.ndarray, kp: float, kd: float,
                          out: np.ndarray) -> None:
    """Joint posture: a_j = Kp (q* − q) − Kd q̇ on the actuated joints (the last entries of q and v)."""
    n = target.shape[0]
    for j in range(n):
        out[j] = kp * (target[j] - q[q.shape[0] - n + j]) - kd * v[v.shape[0] - n + j]


@njit(cache=True)
def orientation_rows(J: np.ndarray, drift: np.ndarray, rotation: np.ndarray, angular_velocity: np.ndarray,
                     target: np.ndarray, kp: np.ndarray, kd: np.ndarray, A: np.ndarray, b: np.ndarray) -> None:
    """A frame's orientation task: A = J (world angular), b = Kp log(R* Rᵀ) − Kd ω − J̇v."""
    error = rotation_error(target, rotation)
    copy_into(J, 0, A, 0, 0, 3)
    for i in range(3):
        b[i] = kp[i] * error[i] - kd[i] * angular_velocity[i] - drift[i]


@njit(cache=True)
def swing_rows(J: np.ndarray, drift: np.ndarray, R: np.ndarray, p: np.ndarray, v: np.ndarray,
               position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, rotation: np.ndarray,
               kp: np.ndarray, kd: np.ndarray, A: np.ndarray, b: np.ndarray) -> None:
    """A sole's pose (swing foot) from its LOCAL Jacobian and drift: world rows R J; p̈ = p̈* + Kp (p* − p)
    + Kd (ṗ* − ṗ) − (R J̇v_lin + ω × ṗ) (the classical linear drift), ω̇ = Kp log(R* Rᵀ) − Kd ω − R J̇v_ang."""
    matmul_into(R, J[:3], A[:3])
    matmul_into(R, J[3:], A[3:])
    world = np.empty(6)
    matvec_into(A, v, world)
    drift_lin, drift_ang = np.empty(3), np.empty(3)
    matvec_into(R, drift[:3], drift_lin)
    matvec_into(R, drift[3:], drift_ang)
    lx, ly, lz, ax, ay, az = world[0], world[1], world[2], world[3], world[4], world[5]
    cross = (ay * lz - az * ly, az * lx - ax * lz, ax * ly - ay * lx)
    error = rotation_error(rotation, R)
    for i in range(3):
        b[i] = (acceleration[i] + kp[i] * (position[i] - p[i]) + kd[i] * (velocity[i] - world[i]) - drift_lin[i]
                - cross[i])
        b[3 + i] = kp[3 + i] * error[i] - kd[3 + i] * world[3 + i] - drift_ang[i]


@njit(cache=True)
def joint_acceleration_bounds(q: np.ndarray, v: np.ndarray, q_min: np.ndarray, q_max: np.ndarray,
                              v_max: np.ndarray, horizon: float, lower: np.ndarray, upper: np.ndarray) -> None:
    """Accelerations that keep q and v inside their limits over `horizon` h: max/min of (q_lim − q − v h) 2/h²
    and (±v_max − v)/h; already past a limit (the two intervals do not meet) both bounds brake as hard as the
    velocity bound allows."""
    h = horizon
    for j in range(q.shape[0]):
        drift = q[j] + v[j] * h
        pos_lo, pos_hi = (q_min[j] - drift) * (2.0 / h**2), (q_max[j] - drift) * (2.0 / h**2)
        vel_lo, vel_hi = (-v_max[j] - v[j]) * (1.0 / h), (v_max[j] - v[j]) * (1.0 / h)
        lo, hi = max(pos_lo, vel_lo), min(pos_hi, vel_hi)
        if lo > hi:
            lo = hi = vel_lo if pos_hi < vel_lo else vel_hi
        lower[j], upper[j] = lo, hi


@njit(cache=True)
def build_problem(H_start: np.ndarray, H: np.ndarray, g: np.ndarray, A: np.ndarray, b: np.ndarray, C: np.ndarray,
                  lower: np.ndarray, upper: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                  task_A: np.ndarray, task_b: np.ndarray, task_w: np.ndarray,
                  q: np.ndarray, v: np.ndarray, M: np.ndarray, nle: np.ndarray,
                  stance_J: np.ndarray, stance_drift: np.ndarray, stance_gain: float, tau_limit: np.ndarray,
                  com_J: np.ndarray, com_drift: np.ndarray, com: np.ndarray, com_velocity: np.ndarray,
                  com_target: np.ndarray, com_kp: np.ndarray, com_kd: np.ndarray, com_weight: float,
                  Ag: np.ndarray, Ag_drift: np.ndarray, momentum: np.ndarray, momentum_target: np.ndarray,
                  momentum_rate: np.ndarray, momentum_kd: float, momentum_weight: float,
                  torso_J: np.ndarray, torso_drift: np.ndarray, torso_rotation: np.ndarray, torso_omega: np.ndarray,
                  torso_target: np.ndarray, torso_kp: np.ndarray, torso_kd: np.ndarray, torso_weight: float,
                  pelvis_J: np.ndarray, pelvis_drift: np.ndarray, pelvis_rotation: np.ndarray,
                  pelvis_omega: np.ndarray, pelvis_target: np.ndarray, pelvis_kp: np.ndarray, pelvis_kd: np.ndarray,
                  pelvis_weight: float,
                  swing: bool, swing_J: np.ndarray, swing_drift: np.ndarray, swing_R: np.ndarray, swing_p: np.ndarray,
                  swing_target: np.ndarray, swing_rotation: np.ndarray, swing_kp: np.ndarray, swing_kd: np.ndarray,
                  swing_weight: float,
                  posture_target: np.ndarray, posture_kp: float, posture_kd: float, posture_weight: float,
                  q_min: np.ndarray, q_max: np.ndarray, v_max: np.ndarray, horizon: float) -> None:
    """The problem's arrays in place (module docstring). The dense tasks' rows are stacked in `task_A`,
    `task_b`, `task_w` (COG 3, angular momentum 3, torso 3, pelvis 3, then the swing foot's 6 when `swing`):

    - COG: J_com a = c̈* + Kp (c* − c) + Kd (ċ* − ċ) − J̇_com v (`com_target` rows: c*, ċ*, c̈*; `com`,
      `com_velocity` the fed-back estimate);
    - angular momentum: A_g,ang a = L̇* − Kd (L − L*) − Ȧ_g,ang v;
    - torso and pelvis orientation (`orientation_rows`), the swing foot (`swing_rows`, `swing_target` rows:
      p*, ṗ*, p̈*);
    - posture: a_j = Kp (q* − q) − Kd q̇ on the actuated joints, its weight already on `H_start`'s diagonal.
    """
    nv = M.shape[0]
    n = nv - BASE_DOFS
    n_wrench = stance_J.shape[0]
    # the dense tasks' rows
    com_rows(com_J, com_drift, com, com_velocity, com_target, com_kp, com_kd, task_A[0:3], task_b[0:3])
    momentum_rows(Ag, Ag_drift, momentum, momentum_target, momentum_rate, momentum_kd, task_A[3:6], task_b[3:6])
    orientation_rows(torso_J, torso_drift, torso_rotation, torso_omega, torso_target, torso_kp, torso_kd,
                     task_A[6:9], task_b[6:9])
    orientation_rows(pelvis_J, pelvis_drift, pelvis_rotation, pelvis_omega, pelvis_target, pelvis_kp, pelvis_kd,
                     task_A[9:12], task_b[9:12])
    for i in range(3):
        task_w[i], task_w[3 + i], task_w[6 + i], task_w[9 + i] = com_weight, momentum_weight, torso_weight, \
            pelvis_weight
    n_rows = 12
    if swing:
        swing_rows(swing_J, swing_drift, swing_R, swing_p, v, swing_target[0], swing_target[1], swing_target[2],
                   swing_rotation, swing_kp, swing_kd, task_A[12:18], task_b[12:18])
        for i in range(12, 18):
            task_w[i] = swing_weight
        n_rows = 18
    # H += Aᵀ W A, g −= Aᵀ W b; the posture's −w b on the joints
    wb = np.zeros(nv)
    for i in range(nv):
        for j in range(i, nv):
            H[i, j] = H_start[i, j]
    for k in range(n_rows):
        w, bk = task_w[k], task_b[k]
        for i in range(nv):
            wa = w * task_A[k, i]
            if wa == 0.0:        # (a task's Jacobian is zero on the joints that do not move its frame)
                continue
            wb[i] += wa * bk
            for j in range(i, nv):
                H[i, j] += wa * task_A[k, j]
    for i in range(nv):
        for j in range(i + 1, nv):
            H[j, i] = H[i, j]
    posture = np.empty(n)
    posture_accelerations(posture_target, q, v, posture_kp, posture_kd, posture)
    for i in range(BASE_DOFS):
        g[i] = -wb[i]
    for j in range(n):
        g[BASE_DOFS + j] = -posture_weight * posture[j] - wb[BASE_DOFS + j]
    # floating-base dynamics and the stance feet
    Jv = np.empty(n_wrench)
    matvec_into(stance_J, v, Jv)
    copy_into(M, 0, A, 0, 0, BASE_DOFS)
    copy_into(stance_J, 0, A, BASE_DOFS, 0, n_wrench)
    copy_into(M, BASE_DOFS, C, 0, 0, n)
    for i in range(BASE_DOFS):
        b[i] = -nle[i]
        for k in range(n_wrench):
            A[i, nv + k] = -stance_J[k, i]
    for k in range(n_wrench):
        b[BASE_DOFS + k] = -stance_drift[k] - stance_gain * Jv[k]
    # torque rows
    for j in range(n):
        for k in range(n_wrench):
            C[j, nv + k] = -stance_J[k, BASE_DOFS + j]
        tau0 = nle[BASE_DOFS + j]
        lower[j] = -tau_limit[j] - tau0
        upper[j] = tau_limit[j] - tau0
    joint_acceleration_bounds(q[q.shape[0] - n:], v[BASE_DOFS:], q_min, q_max, v_max, horizon,
                              lb[BASE_DOFS:nv], ub[BASE_DOFS:nv])


@njit(cache=True)
def torques_and_check(C: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray, nle: np.ndarray,
                      n_joints: int, tolerance: float) -> tuple[np.ndarray, int]:
    """τ = M_a a + h_a − J_aᵀ f (the torque rows of C times x, plus h_a), and whether x breaks a row of C by more
    than `tolerance` relative to its bound, plus 1: −1 for none, −2 when C x is not finite, else the first row
    broken by more than `tolerance` (the torque rows come first, then the contact rows)."""
    Cx = np.empty(C.shape[0])
    matvec_into(C, x, Cx)
    tau = np.empty(n_joints)
    total = 0.0
    for i in range(Cx.shape[0]):
        total += Cx[i]
    for j in range(n_joints):
        tau[j] = Cx[j] + nle[nle.shape[0] - n_joints + j]
    if not math.isfinite(total):
        return tau, -2
    broken = False
    for i in range(Cx.shape[0]):
        excess = max(Cx[i] - upper[i], lower[i] - Cx[i])
        if excess > tolerance * (1.0 + min(abs(upper[i]), abs(lower[i]))):
            broken = True
            break
    if not broken:
        return tau, -1
    for i in range(Cx.shape[0]):
        if max(Cx[i] - upper[i], lower[i] - Cx[i]) > tolerance:
            return tau, i
    return tau, -1
