"""The estimator's numeric path as compiled kernels (numba, cached on disk): arrays in, arrays out or written in
place. `wbc_push.estimation` calls them; the math is stated here, the state machine (anchors, contacts) there.

Loops throughout, no numpy calls on small arrays: in numba a slice assignment or a `@` costs seconds of compile
time, and these arrays are a few entries each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
def observe_wrenches(J: np.ndarray, M: np.ndarray, nle: np.ndarray, tau: np.ndarray, v: np.ndarray,
                     v_prev: np.ndarray, has_prev: bool, period: float, damping: float, singular_value_sq: float,
                     JJt: np.ndarray, rhs: np.ndarray, raw: np.ndarray, filtered: np.ndarray, alpha: float,
                     max_normal_force: float) -> tuple[int, int]:
    """Foot wrenches from the measured joint torques (`estimation.JointTorqueWrenchObserver`): on the actuated
    rows a (the last n of nv), g = h_a − τ + M_a (v − v_prev)/T (the finite difference only with a previous v),
    JJᵀ and J g with J the feet's stacked LOCAL Jacobians' actuated columns (written to `JJt`, `rhs`), then
    (JJᵀ + λ₀ I) f = J g by Cholesky. With `singular_value_sq` ε² > 0 the plain solve stands only when no
    direction is near singular: λ_min(JJᵀ + λ₀ I) ≥ 1/‖L⁻¹‖²_F ≥ ε²; else nothing is filtered and EIGEN is
    returned (the caller damps selectively on the eigen-decomposition, then calls `filter_wrenches`). The
    plain solve's f goes to `raw` and through `filter_wrenches`. Returns (PLAIN or EIGEN, feet rejected)."""
    k, nv = J.shape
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
    for a in range(k):
        total = 0.0
        for j in range(n):
            total += J[a, off + j] * g[j]
        rhs[a] = total
        for b in range(a, k):
            total = 0.0
            for j in range(n):
                total += J[a, off + j] * J[b, off + j]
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
    y = np.empty(k)
    for a in range(k):
        total = rhs[a]
        for c in range(a):
            total -= L[a, c] * y[c]
        y[a] = total / L[a, a]
    for a in range(k - 1, -1, -1):
        total = y[a]
        for c in range(a + 1, k):
            total -= L[c, a] * raw[c]
        raw[a] = total / L[a, a]
    return PLAIN, filter_wrenches(raw, filtered, not has_filtered(filtered), alpha, max_normal_force)


@njit(cache=True)
def has_filtered(filtered: np.ndarray) -> bool:
    """Whether the filter holds wrenches already (a NaN in its first entry marks it empty)."""
    return not math.isnan(filtered[0, 0])


@njit(cache=True)
def zmp_from_foot_wrenches(sole_positions: np.ndarray, sole_rotations: np.ndarray, wrenches: np.ndarray,
                           min_normal_force: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """ZMP on flat ground from foot wrenches, eq. (4) generalised to both horizontal axes.

    Each foot i has its sole frame at p_i with rotation R_i and a ground wrench (f_i, m_i) in that frame,
    the moment taken about p_i. With F_i = R_i f_i and M_i = R_i m_i in the world, the CoP of foot i is
    p_i + (−M_iy, M_ix) / F_iz and the ZMP is Σ_i CoP_i F_iz / Σ_i F_iz (eq. (4): x_L + x_LCOP, etc.).
    A foot whose F_iz is not positive is left out of the ZMP: the ground cannot pull, so such a reading is an
    estimate's artefact (a wrench observer at an impact), and over a near-zero Σ F_z it would throw the ZMP
    metres away. Returns (zmp_xy, total ground force in the world, every foot); the ZMP is NaN when the Σ F_z
    of the feet it uses is below min_normal_force.
    """
    fx = fy = fz = mx = my = zx = zy = pushing = 0.0
    for i in range(sole_positions.shape[0]):
        R, w = sole_rotations[i], wrenches[i]
        foot_fz = R[2, 0] * w[0] + R[2, 1] * w[1] + R[2, 2] * w[2]
        fx += R[0, 0] * w[0] + R[0, 1] * w[1] + R[0, 2] * w[2]
        fy += R[1, 0] * w[0] + R[1, 1] * w[1] + R[1, 2] * w[2]
        fz += foot_fz
        if foot_fz > 0.0:
            pushing += foot_fz
            mx += R[0, 0] * w[3] + R[0, 1] * w[4] + R[0, 2] * w[5]
            my += R[1, 0] * w[3] + R[1, 1] * w[4] + R[1, 2] * w[5]
            zx += foot_fz * sole_positions[i, 0]
            zy += foot_fz * sole_positions[i, 1]
    total = np.empty(3)
    total[0], total[1], total[2] = fx, fy, fz
    zmp = np.empty(2)
    if pushing < min_normal_force:
        zmp[0] = zmp[1] = np.nan
    else:
        zmp[0], zmp[1] = (zx - my) / pushing, (zy + mx) / pushing
    return zmp, total
