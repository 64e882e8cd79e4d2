"""The estimator's numeric path as compiled kernels (numba, cached on disk): arrays in, arrays out or written in
place. `wbc_push.estimation` calls them and holds their state between ticks (anchors, loads, contacts, the
filters' arrays); the pinocchio calls and the order of the steps are there, the arithmetic here. Per-foot inputs
taken straight from pinocchio (placements, Jacobians) come as tuples of its arrays, one per foot, uncopied.

Loops throughout, no numpy calls on small arrays: in numba a slice assignment or a `@` costs seconds of compile
time, and these arrays are a few entries each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from wbc_push.wbc.assembly import matmul_into

PLAIN, EIGEN = 0, 1   # `observe_wrenches`: solved by the plain damped solve, or the caller must take the eigen path


@njit(cache=True)
def filter_wrenches(raw: np.ndarray, filtered: np.ndarray, first: bool, alpha: float, max_normal_force: float
                    ) -> int:
    """First-order low pass w ← w + α (raw − w) per foot (rows of 6), in place; a foot whose raw normal force is
    beyond ±`max_normal_force` keeps its last filtered wrench (zero at the first tick). Returns how many feet
    were rejected so."""
    rejected = 0
    for i in range(raw.shape[0] // 6):
        implausible = abs(raw[6 * i + 2]) > max_normal_force
        rejected += implausible
        for k in range(6):
            if first:
                filtered[i, k] = 0.0 if implausible else raw[6 * i + k]
            elif not implausible:
                filtered[i, k] = filtered[i, k] + alpha * (raw[6 * i + k] - filtered[i, k])
    return rejected


@njit(cache=True)
def observe_wrenches(jacobians: tuple, M: np.ndarray, nle: np.ndarray, tau: np.ndarray, v: np.ndarray,
                     v_prev: np.ndarray, has_prev: bool, period: float, damping: float, singular_value_sq: float,
                     JJt: np.ndarray, rhs: np.ndarray, raw: np.ndarray, filtered: np.ndarray, alpha: float,
                     max_normal_force: float) -> tuple[int, int]:
    """Foot wrenches from the measured joint torques (`estimation.JointTorqueWrenchObserver`): on the actuated
    rows a (the last n of nv), g = h_a − τ + M_a (v − v_prev)/T (the finite difference only with a previous v),
    JJᵀ and J g with J the feet's stacked LOCAL Jacobians' actuated columns (`jacobians`: one 6 x nv per foot;
    JJᵀ, J g written to `JJt`, `rhs`), then
    (JJᵀ + λ₀ I) f = J g by Cholesky. With `singular_value_sq` ε² > 0 the plain solve stands only when no
    direction is near singular: λ_min(JJᵀ + λ₀ I) ≥ 1/‖L⁻¹‖²_F ≥ ε²; else nothing is filtered and EIGEN is
    returned (the caller damps selectively on the eigen-decomposition, then calls `filter_wrenches`). The
    plain solve's f goes to `raw` and through `filter_wrenches`. Returns (PLAIN or EIGEN, feet rejected).
    The sums over joints in JJᵀ and J g run over the span of columns where a foot's Jacobian is not zero (its
    leg's joints; two feet's spans share none): the terms left out are zero products."""
    k, nv = 6 * len(jacobians), M.shape[0]
    n = tau.shape[0]
    off = nv - n
    g = np.empty(n)
    for j in range(n):
        g[j] = nle[off + j] - tau[j]
    if has_prev:
        dv = np.empty(nv)
        for c in range(nv):
            dv[c] = (v[c] - v_prev[c]) / period
        for j in range(n):
            total = 0.0
            for c in range(nv):
                total += M[off + j, c] * dv[c]
            g[j] += total
    first, last = np.full(len(jacobians), n), np.zeros(len(jacobians), dtype=np.int64)   # span: [first, last)
    for i in range(len(jacobians)):
        Ji = jacobians[i]
        for r in range(6):
            for j in range(n):
                if Ji[r, off + j] != 0.0:
                    first[i], last[i] = min(first[i], j), max(last[i], j + 1)
    for a in range(k):
        Ja, ra, fa = jacobians[a // 6], a % 6, a // 6
        total = 0.0
        for j in range(first[fa], last[fa]):
            total += Ja[ra, off + j] * g[j]
        rhs[a] = total
        for b in range(a, k):
            Jb, rb, fb = jacobians[b // 6], b % 6, b // 6
            total = 0.0
            for j in range(max(first[fa], first[fb]), min(last[fa], last[fb])):
                total += Ja[ra, off + j] * Jb[rb, off + j]
            JJt[a, b] = JJt[b, a] = total
    # Cholesky L Lᵀ = JJᵀ + λ₀ I
    L = np.zeros((k, k))
    for a in range(k):
        for b in range(a + 1):
            total = JJt[a, b] + (damping if a == b else 0.0)
            for c in range(b):
                total -= L[a, c] * L[b, c]
            if a == b:
                if not total > 0.0:
                    return EIGEN, 0
                L[a, a] = math.sqrt(total)
            else:
                L[a, b] = total / L[b, b]
    if singular_value_sq > 0.0:
        # ‖L⁻¹‖²_F, column by column of L⁻¹ (forward substitution on the unit vectors)
        norm = 0.0
        column = np.empty(k)
        for e in range(k):
            for a in range(k):
                total = 1.0 if a == e else 0.0
                for c in range(e, a):
                    total -= L[a, c] * column[c]
                column[a] = total / L[a, a] if a >= e else 0.0
                norm += column[a] * column[a]
        if norm * singular_value_sq > 1.0:
            return EIGEN, 0
    cholesky_solve(L, rhs, raw)
    return PLAIN, filter_wrenches(raw, filtered, not has_filtered(filtered), alpha, max_normal_force)


@njit(cache=True)
def cholesky_solve(L: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x = (L Lᵀ)⁻¹ b for a lower-triangular L: forward substitution L y = b, then back substitution Lᵀ x = y
    (b is only read, x only written)."""
    k = L.shape[0]
    y = np.empty(k)
    for a in range(k):
        total = b[a]
        for c in range(a):
            total -= L[a, c] * y[c]
        y[a] = total / L[a, a]
    for a in range(k - 1, -1, -1):
        total = y[a]
        for c in range(a + 1, k):
            total -= L[c, a] * x[c]
        x[a] = total / L[a, a]


@njit(cache=True)
def has_filtered(filtered: np.ndarray) -> bool:
    """Whether the filter holds wrenches already (a NaN in its first entry marks it empty)."""
    return not math.isnan(filtered[0, 0])


@njit(cache=True)
def zmp_from_foot_wrenches(sole_positions: np.ndarray, sole_rotations: np.ndarray, wrenches: np.ndarray,
                           min_normal_force: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """ZMP on flat ground from foot wrenches, eq. (4) generalised to both horizontal axes.

    Each foot i has its sole frame at p_i with rotation R_i (rows of arrays, or tuples) and a ground wrench
    (f_i, m_i) in that frame, the moment taken about p_i. With F_i = R_i f_i and M_i = R_i m_i in the world, the
    CoP of foot i is p_i + (−M_iy, M_ix) / F_iz and the ZMP is Σ_i CoP_i F_iz / Σ_i F_iz (eq. (4): x_L + x_LCOP,
    etc.). A foot whose F_iz is not positive is left out of the ZMP: the ground cannot pull, so such a reading
    is an estimate's artefact (a wrench observer at an impact), and over a near-zero Σ F_z it would throw the
    ZMP metres away. Returns (zmp_xy, total ground force in the world, every foot); the ZMP is NaN when the
    Σ F_z of the feet it uses is below min_normal_force.
    """
    fx = fy = fz = mx = my = zx = zy = pushing = 0.0
    for i in range(len(sole_positions)):
        R, w = sole_rotations[i], wrenches[i]
        foot_fz = R[2, 0] * w[0] + R[2, 1] * w[1] + R[2, 2] * w[2]
        fx += R[0, 0] * w[0] + R[0, 1] * w[1] + R[0, 2] * w[2]
        fy += R[1, 0] * w[0] + R[1, 1] * w[1] + R[1, 2] * w[2]
        fz += foot_fz
        if foot_fz > 0.0:
            pushing += foot_fz
            mx += R[0, 0] * w[3] + R[0, 1] * w[4] + R[0, 2] * w[5]
            my += R[1, 0] * w[3] + R[1, 1] * w[4] + R[1, 2] * w[5]
            zx += foot_fz * sole_positions[i][0]
            zy += foot_fz * sole_positions[i][1]
    total = np.empty(3)
    total[0], total[1], total[2] = fx, fy, fz
    zmp = np.empty(2)
    if pushing < min_normal_force:
        zmp[0] = zmp[1] = np.nan
    else:
        zmp[0], zmp[1] = (zx - my) / pushing, (zy + mx) / pushing
    return zmp, total


@njit(cache=True)
def base_state(imu_quat: np.ndarray, base_in_imu: np.ndarray, imu_in_base: np.ndarray, imu_gyro: np.ndarray,
               joint_q: np.ndarray, joint_v: np.ndarray, q: np.ndarray, v: np.ndarray, R: np.ndarray) -> float:
    """The floating base from the IMU, with the base position and linear velocity left at zero (the leg odometry
    writes them): the base's (w, x, y, z) quaternion q_b = q_imu ⊗ q_base_in_imu (Hamilton product), normalised,
    its rotation matrix into `R`; q = (0, 0, 0, x, y, z, w, joint_q) (Pinocchio's order), v = (0, 0, 0,
    R_imu_in_base ω_imu, joint_v). Returns ‖q_b‖ before normalising (not a rotation when far from 1)."""
    aw, ax, ay, az = imu_quat[0], imu_quat[1], imu_quat[2], imu_quat[3]
    bw, bx, by, bz = base_in_imu[0], base_in_imu[1], base_in_imu[2], base_in_imu[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    norm = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    q[0] = q[1] = q[2] = 0.0
    q[3], q[4], q[5], q[6] = x, y, z, w
    for j in range(joint_q.shape[0]):
        q[7 + j] = joint_q[j]
    v[0] = v[1] = v[2] = 0.0
    for a in range(3):
        v[3 + a] = imu_in_base[a, 0] * imu_gyro[0] + imu_in_base[a, 1] * imu_gyro[1] + imu_in_base[a, 2] * imu_gyro[2]
    for j in range(joint_v.shape[0]):
        v[6 + j] = joint_v[j]
    return norm


@njit(cache=True)
def leg_odometry(t: float, soles: tuple, sole_velocities: tuple, R: np.ndarray, anchors: np.ndarray,
                 load_share: np.ndarray, friction_use: np.ndarray, stance: np.ndarray, slip: np.ndarray,
                 flat_cosine: float, slip_load_share: float, slip_tolerance: float, slip_memory: float,
                 q: np.ndarray, v: np.ndarray) -> None:
    """The base position q[:3] and linear velocity v[:3] (base frame) from the leg kinematics, in place.

    Foot i's sole is at r_i from the base (world axes: `soles`, one 4x4 homogeneous placement per foot, the base
    at the origin) and moves at ṙ_i (the base fixed: `sole_velocities`, linear); its anchor a_i is where
    it stands in the world (`anchors`, rows; NaN in the first: none yet, then a_i = r_i − z̄ with z̄ the soles'
    mean height). The base is p = Σ w_i (a_i − r_i) and ṗ = −Σ w_i ṙ_i, v[:3] = Rᵀ ṗ, over the feet in
    `stance`: all feet in stance weigh by their `load_share` s_i, only the flat ones (sole z axis cosine to the
    world's ≥ `flat_cosine`) when any is, w_i = s_i / Σ s (equal when Σ s ≤ 1e-9); fewer feet weigh alike.

    With all feet in stance a foot carrying w_i < `slip_load_share` follows the others (its anchor's x, y set to
    p + r_i). Else, two feet: when the anchors' sole-to-sole vector (x, y) is more than `slip_tolerance` off the
    legs' r_0 − r_1, a foot slid: the one that slid last (`slip` = [foot, time], foot −1: none) if t is within
    `slip_memory` of then, else the one with the larger `friction_use`; its anchor's x, y are set to
    a_held + r_slid − r_held, `slip` to [slid, t], and p is taken again."""
    n = len(soles)
    relative, tilt_cosine, velocity = np.empty((n, 3)), np.empty(n), np.empty((n, 3))
    for i in range(n):
        tilt_cosine[i] = soles[i][2, 2]
        for a in range(3):
            relative[i, a], velocity[i, a] = soles[i][a, 3], sole_velocities[i][a]
    if math.isnan(anchors[0, 0]):
        mean_z = 0.0
        for i in range(n):
            mean_z += relative[i, 2]
        mean_z = mean_z / n
        for i in range(n):
            anchors[i, 0], anchors[i, 1], anchors[i, 2] = relative[i, 0], relative[i, 1], relative[i, 2] - mean_z
    count = 0
    for i in range(n):
        count += stance[i]
    w = np.empty(n)
    if count == n:
        any_flat = False
        for i in range(n):
            any_flat = any_flat or tilt_cosine[i] >= flat_cosine
        total = 0.0
        for i in range(n):
            w[i] = load_share[i] * (tilt_cosine[i] >= flat_cosine) if any_flat else load_share[i]
            total += w[i]
        for i in range(n):
            w[i] = w[i] / total if total > 1e-9 else 1.0 / n
    else:
        for i in range(n):
            w[i] = 1.0 if stance[i] else 0.0
    p = np.zeros(3)
    pd = np.zeros(3)
    for a in range(3):
        for i in range(n):
            if stance[i]:
                p[a] += w[i] * (anchors[i, a] - relative[i, a])
                pd[a] += w[i] * velocity[i, a]
        if count == n:
            pd[a] = -pd[a]
        else:
            p[a] = p[a] * (1.0 / count)
            pd[a] = pd[a] * (-1.0 / count)
    if count == n:
        any_light = False
        for i in range(n):
            if w[i] < slip_load_share:
                any_light = True
                anchors[i, 0], anchors[i, 1] = p[0] + relative[i, 0], p[1] + relative[i, 1]
        if not any_light and n == 2:
            dx = (relative[0, 0] - relative[1, 0]) - (anchors[0, 0] - anchors[1, 0])
            dy = (relative[0, 1] - relative[1, 1]) - (anchors[0, 1] - anchors[1, 1])
            if math.hypot(dx, dy) > slip_tolerance:
                if slip[0] >= 0 and t - slip[1] <= slip_memory:
                    slid = int(slip[0])
                else:
                    slid = 0 if friction_use[0] > friction_use[1] else 1
                held = 1 - slid
                slip[0], slip[1] = slid, t
                for a in range(2):
                    anchors[slid, a] = anchors[held, a] + relative[slid, a] - relative[held, a]
                for a in range(3):
                    p[a] = w[0] * (anchors[0, a] - relative[0, a]) + w[1] * (anchors[1, a] - relative[1, a])
    for a in range(3):
        q[a] = p[a]
        v[a] = R[0, a] * pd[0] + R[1, a] * pd[1] + R[2, a] * pd[2]


@njit(cache=True)
def contact_hysteresis(normal_forces: np.ndarray, in_contact: np.ndarray, on_force: float, off_force: float
                       ) -> None:
    """Contact per foot with hysteresis, in place: a foot in contact leaves it below `off_force`, a foot out of
    contact enters it above `on_force`."""
    for i in range(normal_forces.shape[0]):
        if in_contact[i] and normal_forces[i] < off_force:
            in_contact[i] = False
        elif not in_contact[i] and normal_forces[i] > on_force:
            in_contact[i] = True


@njit(cache=True)
def update_contacts(wrenches: np.ndarray, positions: tuple, rotations: tuple, lifting: np.ndarray,
                    friction_alpha: float, on_force: float, off_force: float, reanchor_distance: float,
                    friction_use: np.ndarray, load_share: np.ndarray, in_contact: np.ndarray, stance: np.ndarray,
                    anchors: np.ndarray) -> int:
    """Loads, friction use and contacts from the foot wrenches (sole frames; `rotations`, `positions` the soles'
    world placements, one per foot), in place.

    Per foot the world normal force f_z = (R e_z)·f; its load max(f_z, 0), `load_share` the loads over their sum
    (equal below 1e-6 N); `friction_use` low-passed (α = `friction_alpha`) toward |f_xy| / max(f_z^sole, 1e-6);
    `in_contact` by `contact_hysteresis`. The new `stance`: the feet in contact and not `lifting`; else the last
    stance's feet not lifting; else the feet in contact; unchanged when that is none. A foot entering the stance
    is anchored at its sole's (x, y, 0) unless that is within `reanchor_distance` of its old anchor. Returns the
    stance as a bit mask, Σ 2^i over the feet i in it."""
    n = wrenches.shape[0]
    forces = np.empty(n)
    total = 0.0
    for i in range(n):
        Ri = rotations[i]
        forces[i] = Ri[2, 0] * wrenches[i, 0] + Ri[2, 1] * wrenches[i, 1] + Ri[2, 2] * wrenches[i, 2]
        total += max(forces[i], 0.0)
        ratio = math.hypot(wrenches[i, 0], wrenches[i, 1]) / max(wrenches[i, 2], 1e-6)
        friction_use[i] = friction_use[i] + friction_alpha * (ratio - friction_use[i])
    for i in range(n):
        load_share[i] = max(forces[i], 0.0) / total if total > 1e-6 else 1.0 / n
    contact_hysteresis(forces, in_contact, on_force, off_force)
    new = np.empty(n, dtype=np.bool_)
    contact_free = planted_free = 0
    for i in range(n):
        contact_free += in_contact[i] and not lifting[i]
        planted_free += stance[i] and not lifting[i]
    for i in range(n):
        if contact_free:
            new[i] = in_contact[i] and not lifting[i]
        elif planted_free:
            new[i] = stance[i] and not lifting[i]
        else:
            new[i] = in_contact[i]
    any_new = False
    for i in range(n):
        any_new = any_new or new[i]
    mask = 0
    for i in range(n):
        if any_new:
            if new[i] and not stance[i]:
                pi = positions[i]
                dx, dy = pi[0] - anchors[i, 0], pi[1] - anchors[i, 1]
                if math.sqrt(dx * dx + dy * dy) > reanchor_distance:
                    anchors[i, 0], anchors[i, 1], anchors[i, 2] = pi[0], pi[1], 0.0
            stance[i] = new[i]
        mask += (1 << i) if stance[i] else 0
    return mask


@njit(cache=True)
def ground_reaction_and_imu(wrenches: np.ndarray, positions: tuple, rotations: tuple, com: np.ndarray,
                            R: np.ndarray, imu_in_base: np.ndarray, imu_acc: np.ndarray, acc_alpha: float,
                            zmp: np.ndarray, grf: np.ndarray, com_acc: np.ndarray, acc_filtered: np.ndarray) -> None:
    """The measured ZMP and ground force (`zmp_from_foot_wrenches`; in flight, Σ f_z below its minimum, the ZMP
    is put under the COG `com`, where the LIPM's is), the horizontal acceleration the IMU feels,
    (R R_imu_in_base a_imu)_xy (specific force: gravity drops out of x, y), and its low pass `acc_filtered`
    ← a + α (a_new − a) (NaN in `acc_filtered`: none yet, it starts at a_new); all written in place."""
    measured, total = zmp_from_foot_wrenches(positions, rotations, wrenches)
    if math.isfinite(measured[0] + measured[1]):
        zmp[0], zmp[1] = measured[0], measured[1]
    else:
        zmp[0], zmp[1] = com[0], com[1]
    grf[0], grf[1], grf[2] = total[0], total[1], total[2]
    in_base = np.empty(3)
    for a in range(3):
        in_base[a] = imu_in_base[a, 0] * imu_acc[0] + imu_in_base[a, 1] * imu_acc[1] + imu_in_base[a, 2] * imu_acc[2]
    first = math.isnan(acc_filtered[0])
    for a in range(2):
        com_acc[a] = R[a, 0] * in_base[0] + R[a, 1] * in_base[1] + R[a, 2] * in_base[2]
        if first:
            acc_filtered[a] = com_acc[a]
        else:
            acc_filtered[a] = acc_filtered[a] + acc_alpha * (com_acc[a] - acc_filtered[a])


@njit(cache=True)
def _product_transposed(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A Bᵀ."""
    for r in range(A.shape[0]):
        for c in range(out.shape[1]):
            total = 0.0
            for k in range(A.shape[1]):
                total += A[r, k] * B[c, k]
            out[r, c] = total


@njit(cache=True)
def _predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, B: np.ndarray, Q: np.ndarray, u: np.ndarray,
             covariance: bool) -> None:
    """The Kalman prediction x ← F x + B u and, with `covariance`, P ← F P Fᵀ + Q, in place."""
    n = x.shape[0]
    new = np.empty(n)
    for r in range(n):
        fx = 0.0
        for c in range(n):
            fx += F[r, c] * x[c]
        bu = 0.0
        for c in range(u.shape[0]):
            bu += B[r, c] * u[c]
        new[r] = fx + bu
    for r in range(n):
        x[r] = new[r]
    if covariance:
        FP = np.empty((n, n))
        matmul_into(F, P, FP)
        _product_transposed(FP, F, P)
        for r in range(n):
            for c in range(n):
                P[r, c] += Q[r, c]


@njit(cache=True)
def kalman_step(arrays: tuple, u: np.ndarray, com: np.ndarray, zmp: np.ndarray, acc: np.ndarray, periods: int,
                tolerance: float, out: np.ndarray) -> None:
    """One sample of `estimation.CogKalmanFilter` (its docstring has the model), in place on its `arrays` (x, P, K,
    F, B, H, Q, R, steady_step, flags); the state x (per axis k: COG, COG rate, ZMP at 3k..3k+2) also into `out`
    (axes as rows). `flags` = [initialised, steady].

    The measurement z = (com_k, zmp_k, acc_k) per axis. The first sample only initialises: x = (com, 0, zmp) per
    axis, P = diag(R₀₀, R₀₀, R₁₁) per axis. Later ones predict `periods` − 1 times without the measurement
    (x ← F x + B u, and P ← F P Fᵀ + Q until steady), then:
    - until steady, filterpy's predict and update: the prediction, y = z − H x, S = H P Hᵀ + R,
      K = P Hᵀ S⁻¹ (S = L Lᵀ by Cholesky), x ← x + K y, P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ (Joseph form); when K
      changed by less than `tolerance` max|K| entrywise the gain has converged: `steady_step` ←
      [(I − KH) F, (I − KH) B, K] and steady;
    - steady: filterpy's steady-state predict and update folded into x ← (I − KH) F x + (I − KH) B u + K z."""
    x, P, K, F, B, H, Q, R, steady_step, flags = arrays
    n, m, axes = x.shape[0], H.shape[0], u.shape[0]
    z = np.empty(m)
    for k in range(axes):
        z[3 * k], z[3 * k + 1], z[3 * k + 2] = com[k], zmp[k], acc[k]
    if not flags[0]:
        for r in range(n):
            for c in range(n):
                P[r, c] = 0.0
        for k in range(axes):
            x[3 * k], x[3 * k + 1], x[3 * k + 2] = com[k], 0.0, zmp[k]
            P[3 * k, 3 * k] = P[3 * k + 1, 3 * k + 1] = R[3 * k, 3 * k]
            P[3 * k + 2, 3 * k + 2] = R[3 * k + 1, 3 * k + 1]
        flags[0] = 1
    else:
        transient = flags[1] == 0   # the covariance is propagated until steady
        for _ in range(periods - 1):
            _predict(x, P, F, B, Q, u, transient)
        if not transient:
            new = np.empty(n)
            for r in range(n):
                total = 0.0
                for c in range(n):
                    total += steady_step[r, c] * x[c]
                for c in range(axes):
                    total += steady_step[r, n + c] * u[c]
                for c in range(m):
                    total += steady_step[r, n + axes + c] * z[c]
                new[r] = total
            for r in range(n):
                x[r] = new[r]
        else:
            _predict(x, P, F, B, Q, u, transient)
            PHt = np.empty((n, m))
            _product_transposed(P, H, PHt)
            S = np.empty((m, m))
            matmul_into(H, PHt, S)
            for r in range(m):
                for c in range(m):
                    S[r, c] += R[r, c]
            # Cholesky S = L Lᵀ, then each row of K solves S k = (P Hᵀ) row (S is symmetric)
            L = np.zeros((m, m))
            for a in range(m):
                for b in range(a + 1):
                    total = S[a, b]
                    for c in range(b):
                        total -= L[a, c] * L[b, c]
                    L[a, b] = math.sqrt(total) if a == b else total / L[b, b]
            change = size = 0.0
            y = np.empty(m)
            for r in range(n):
                cholesky_solve(L, PHt[r], y)
                for a in range(m):
                    change = max(change, abs(y[a] - K[r, a]))
                    size = max(size, abs(y[a]))
                    K[r, a] = y[a]
            innovation = np.empty(m)
            for a in range(m):
                total = z[a]
                for c in range(n):
                    total -= H[a, c] * x[c]
                innovation[a] = total
            for r in range(n):
                total = 0.0
                for a in range(m):
                    total += K[r, a] * innovation[a]
                x[r] += total
            closed = np.empty((n, n))
            matmul_into(K, H, closed)
            for r in range(n):
                for c in range(n):
                    closed[r, c] = (1.0 if r == c else 0.0) - closed[r, c]
            CP = np.empty((n, n))
            matmul_into(closed, P, CP)
            _product_transposed(CP, closed, P)
            KR = np.empty((n, m))
            matmul_into(K, R, KR)
            KRK = np.empty((n, n))
            _product_transposed(KR, K, KRK)
            for r in range(n):
                for c in range(n):
                    P[r, c] += KRK[r, c]
            if change < tolerance * size:
                CF = np.empty((n, n))
                matmul_into(closed, F, CF)
                CB = np.empty((n, axes))
                matmul_into(closed, B, CB)
                for r in range(n):
                    for c in range(n):
                        steady_step[r, c] = CF[r, c]
                    for c in range(axes):
                        steady_step[r, n + c] = CB[r, c]
                    for c in range(m):
                        steady_step[r, n + axes + c] = K[r, c]
                flags[1] = 1
    for r in range(n):
        out[r // 3, r % 3] = x[r]


@njit(cache=True)
def contacts_and_cog(wrenches: np.ndarray, positions: tuple, rotations: tuple, lifting: np.ndarray,
                     friction_alpha: float, on_force: float, off_force: float, reanchor_distance: float,
                     friction_use: np.ndarray, load_share: np.ndarray, in_contact: np.ndarray, stance: np.ndarray,
                     anchors: np.ndarray, com: np.ndarray, R: np.ndarray, imu_in_base: np.ndarray,
                     imu_acc: np.ndarray, acc_alpha: float, acc_filtered: np.ndarray, kalman: tuple,
                     zmp_rate: np.ndarray, periods: int, tolerance: float, zmp: np.ndarray, grf: np.ndarray,
                     cog: np.ndarray) -> int:
    """The estimator's steps after the foot wrenches, in one call: `update_contacts` (returns its stance mask),
    `ground_reaction_and_imu` (the ZMP, the ground force and the IMU's horizontal acceleration, low-passed), then
    `kalman_step` on the COG (from `com`), that ZMP and that acceleration, with the ZMP rate as its input."""
    mask = update_contacts(wrenches, positions, rotations, lifting, friction_alpha, on_force, off_force,
                           reanchor_distance, friction_use, load_share, in_contact, stance, anchors)
    com_acc = np.empty(2)
    ground_reaction_and_imu(wrenches, positions, rotations, com, R, imu_in_base, imu_acc, acc_alpha, zmp, grf,
                            com_acc, acc_filtered)
    kalman_step(kalman, zmp_rate, com, zmp, com_acc, periods, tolerance, cog)
    return mask


@njit(cache=True)
def state_rows(cog: np.ndarray, com: np.ndarray, com_velocity: np.ndarray) -> np.ndarray:
    """`estimation.EstimatedState`'s rows: [[x, y, z_com], [ẋ, ẏ, ż_com], [x_zmp, y_zmp, 0]] from the filter's
    (2, 3) state (rows x, y; columns COG, COG rate, ZMP) and the kinematic COG height and its rate."""
    rows = np.empty((3, 3))
    for a in range(2):
        for c in range(3):
            rows[c, a] = cog[a, c]
    rows[0, 2], rows[1, 2], rows[2, 2] = com[2], com_velocity[2], 0.0
    return rows
