"""QP backends for  min ½ xᵀHx + gᵀx  s.t.  A x = b,  l ≤ C x ≤ u,  lb ≤ x ≤ ub.

`ProxsuiteSolver` (default) keeps one dense ProxQP problem and warm-starts it from the previous tick;
`QpsolversSolver` routes the same problem through qpsolvers to compare other solvers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import proxsuite
import qpsolvers

INFINITY = 1e20
_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_STATUS_NAMES = {status: name for name, status in proxsuite.proxqp.QPSolverOutput.__members__.items()}


@dataclass(frozen=True)
class QpProblem:
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


@dataclass(frozen=True)
class QpResult:
    x: np.ndarray | None
    solved: bool
    status: str
    solve_time_s: float
    iterations: int = 0


class ProxsuiteSolver:
    """Dense ProxQP with box constraints, warm-started between ticks of the same dimensions."""

    name = "proxsuite"

    def __init__(self, eps_abs: float, max_iter: int) -> None:
        self.eps_abs, self.max_iter = eps_abs, max_iter
        self._qp = None
        self._dims: tuple[int, int, int] | None = None
        self.retries = 0      # warm-started solves that failed and were solved again from scratch

    def reset(self) -> None:
        self._qp, self._dims = None, None

    def _fresh(self, p: QpProblem, dims: tuple[int, int, int]) -> None:
        qp = proxsuite.proxqp.dense.QP(*dims, True)
        qp.settings.eps_abs = self.eps_abs
        qp.settings.max_iter = self.max_iter
        qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        qp.init(p.H, p.g, p.A, p.b, p.C, p.lower, p.upper, p.lb, p.ub)
        self._qp, self._dims = qp, dims

    def solve(self, p: QpProblem) -> QpResult:
        dims = (p.H.shape[0], p.A.shape[0], p.C.shape[0])
        start = time.perf_counter()
        warm = self._dims == dims
        if warm:
            # The preconditioner from the first tick is kept: consecutive problems have the same scaling,
            # and recomputing it every tick doubles the solve time for identical answers.
            self._qp.update(p.H, p.g, p.A, p.b, p.C, p.lower, p.upper, p.lb, p.ub, update_preconditioner=False)
        else:
            self._fresh(p, dims)
        self._qp.solve()
        if warm and self._qp.results.info.status != _SOLVED:
            # When the problem has changed a lot since that first tick (a capture step), the warm start with
            # its preconditioner can end in a false "infeasible": solve it once more from scratch.
            self.retries += 1
            self._fresh(p, dims)
            self._qp.solve()
        elapsed = time.perf_counter() - start
        results = self._qp.results
        status = results.info.status
        ok = status == _SOLVED
        if not ok:
            self.reset()  # never warm-start from a failed iterate
        name = _STATUS_NAMES.get(status)
        return QpResult(results.x.copy() if ok else None, ok, name if name is not None else str(status), elapsed,
                        results.info.iter)


class QpsolversSolver:
    """Any solver qpsolvers knows, for comparison; no warm start."""

    def __init__(self, name: str) -> None:
        if name not in qpsolvers.available_solvers:
            raise ValueError(f"QP solver '{name}' is not installed; available: {qpsolvers.available_solvers}")
        self.name = name

    def reset(self) -> None:
        pass

    def solve(self, p: QpProblem) -> QpResult:
        finite_u, finite_l = p.upper < INFINITY, p.lower > -INFINITY
        G = np.vstack([p.C[finite_u], -p.C[finite_l]])
        h = np.concatenate([p.upper[finite_u], -p.lower[finite_l]])
        start = time.perf_counter()
        x = qpsolvers.solve_qp(p.H, p.g, G, h, p.A, p.b, p.lb, p.ub, solver=self.name)
        elapsed = time.perf_counter() - start
        ok = x is not None and bool(np.all(np.isfinite(x)))
        return QpResult(x if ok else None, ok, "solved" if ok else "failed", elapsed)


def make_solver(name: str, eps_abs: float, max_iter: int) -> ProxsuiteSolver | QpsolversSolver:
    """ProxQP (warm-started, with the task file's tolerance and iteration limit) or a qpsolvers backend."""
    return ProxsuiteSolver(eps_abs, max_iter) if name == "proxsuite" else QpsolversSolver(name)
