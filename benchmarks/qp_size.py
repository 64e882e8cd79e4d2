"""Which size of the whole-body QP is cheapest for warm-started ProxQP, measured on the controller's own problems.

The controller's problem (`wbc_push.wbc.qp`) is over x = (a, f) with the 6 floating-base rows
A_u x = M_u a − J_uᵀ f = −h_u among its equalities. Those rows can instead be solved for 6 of the variables,
a block z of x (the rest y), and substituted:

    A_u,z z + A_u,y y = b_u   =>   z = t₀ + T y,   T = −A_u,z⁻¹ A_u,y,   t₀ = A_u,z⁻¹ b_u

    H_r = H_yy + Tᵀ (H_zz T + H_zy) + H_zyᵀ T,   g_r = g_y + Tᵀ (g_z + H_zz t₀) + H_zyᵀ t₀
    A_r = A_y + A_z T,  b_r = b − A_z t₀  (the other equality rows),  C_r = C_y + C_z T,  bounds − C_z t₀

Every y then satisfies the base rows, so the reduced problem has the same minimiser. Two blocks are measured:
``base`` (z = the base accelerations, A_u,z = M_uu, the composite inertia at the base) and ``last_wrench``
(z = the last stance foot's wrench, A_u,z = −J_uᵀ of that sole: in single support no wrench is left).

The problems come from a closed loop with MuJoCo (standing after 200 ticks; the walking single-support ticks
of a 4-step walk). Each formulation's sequence is solved by its own warm-started `ProxsuiteSolver` (the
controller's, with the task file's tolerance), tick by tick in turns, who goes first rotating. Reported per
formulation: the median of the reduction (the compiled kernel below) and of the solve, in µs; ProxQP's mean
iterations; and the largest difference of the accelerations and wrenches from the full problem's answer.
Same for two ProxQP settings on the full problem: the PrimalLDLT backend, and the joint bounds as rows of C
instead of box constraints.

    .venv/bin/python benchmarks/qp_size.py --robot g1 [--ticks N] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import proxsuite
from numba import njit

from wbc_push.controller import PushRecoveryController
from wbc_push.robot import load_robot
from wbc_push.sim.simulation import Simulation
from wbc_push.taskfile import TaskConfig, load_tasks
from wbc_push.wbc.assembly import BASE_DOFS, WRENCH
from wbc_push.wbc.solvers import INFINITY, ProxsuiteSolver, QpProblem

WARMUP = 200


@njit(cache=True)
def eliminate(H: np.ndarray, g: np.ndarray, A: np.ndarray, b: np.ndarray, C: np.ndarray, lower: np.ndarray,
              upper: np.ndarray, block: np.ndarray, rest: np.ndarray, Hr: np.ndarray, gr: np.ndarray,
              Ar: np.ndarray, br: np.ndarray, Cr: np.ndarray, lower_r: np.ndarray, upper_r: np.ndarray,
              T: np.ndarray, t0: np.ndarray) -> None:
    """The reduced problem of the module docstring, the first `block.size` rows of A solved for x[block]."""
    nz, ny = block.size, rest.size
    B = np.empty((nz, nz))
    R = np.empty((nz, ny + 1))
    for i in range(nz):
        for k in range(nz):
            B[i, k] = A[i, block[k]]
        for j in range(ny):
            R[i, j] = -A[i, rest[j]]
        R[i, ny] = b[i]
    X = np.linalg.solve(B, R)
    for i in range(nz):
        for j in range(ny):
            T[i, j] = X[i, j]
        t0[i] = X[i, ny]
    P = np.empty((nz, ny))
    for k in range(nz):
        for j in range(ny):
            P[k, j] = H[block[k], rest[j]]
        for m in range(nz):
            c = H[block[k], block[m]]
            for j in range(ny):
                P[k, j] += c * T[m, j]
    for i in range(ny):
        for j in range(i, ny):
            Hr[i, j] = H[rest[i], rest[j]]
    for k in range(nz):
        for i in range(ny):
            c, d = T[k, i], H[block[k], rest[i]]
            for j in range(i, ny):
                Hr[i, j] += c * P[k, j] + d * T[k, j]
    for i in range(ny):
        for j in range(i + 1, ny):
            Hr[j, i] = Hr[i, j]
    Ht0 = np.empty(nz)
    for k in range(nz):
        s = g[block[k]]
        for m in range(nz):
            s += H[block[k], block[m]] * t0[m]
        Ht0[k] = s
    for j in range(ny):
        s = g[rest[j]]
        for k in range(nz):
            s += T[k, j] * Ht0[k] + H[block[k], rest[j]] * t0[k]
        gr[j] = s
    for r in range(nz, A.shape[0]):
        br[r - nz] = _reduce_row(A, r, block, rest, T, t0, Ar, r - nz, b[r])
    for r in range(C.shape[0]):
        shift = _reduce_row(C, r, block, rest, T, t0, Cr, r, 0.0)
        lower_r[r], upper_r[r] = lower[r] + shift, upper[r] + shift


@njit(cache=True)
def _reduce_row(M: np.ndarray, row: int, block: np.ndarray, rest: np.ndarray, T: np.ndarray, t0: np.ndarray,
                out: np.ndarray, out_row: int, value: float) -> float:
    """out[out_row] = M[row, rest] + M[row, block] T; returns value − M[row, block] t₀."""
    for j in range(rest.size):
        out[out_row, j] = M[row, rest[j]]
    for k in range(block.size):
        c = M[row, block[k]]
        if c == 0.0:
            continue
        value -= c * t0[k]
        for j in range(rest.size):
            out[out_row, j] += c * T[k, j]
    return value


@dataclass
class Reduction:
    """Buffers of one reduced problem shape, and x = (y, t₀ + T y) back."""

    block: np.ndarray
    rest: np.ndarray
    problem: QpProblem
    T: np.ndarray
    t0: np.ndarray

    @classmethod
    def of(cls, p: QpProblem, block: np.ndarray) -> Reduction:
        nx = p.H.shape[0]
        rest = np.setdiff1d(np.arange(nx), block)
        ny, n_eq, n_in = rest.size, p.A.shape[0] - block.size, p.C.shape[0]
        reduced = QpProblem(np.zeros((ny, ny)), np.zeros(ny), np.zeros((n_eq, ny)), np.zeros(n_eq),
                            np.zeros((n_in, ny)), np.zeros(n_in), np.zeros(n_in), p.lb[rest], p.ub[rest])
        return cls(block, rest, reduced, np.zeros((block.size, ny)), np.zeros(block.size))

    def reduce(self, p: QpProblem) -> QpProblem:
        r = self.problem
        eliminate(p.H, p.g, p.A, p.b, p.C, p.lower, p.upper, self.block, self.rest, r.H, r.g, r.A, r.b, r.C,
                  r.lower, r.upper, self.T, self.t0)
        r.lb[:], r.ub[:] = p.lb[self.rest], p.ub[self.rest]
        return r

    def expand(self, y: np.ndarray) -> np.ndarray:
        x = np.empty(self.rest.size + self.block.size)
        x[self.rest] = y
        x[self.block] = self.t0 + self.T @ y
        return x


def base_block(p: QpProblem) -> np.ndarray:
    return np.arange(BASE_DOFS)


def last_wrench_block(p: QpProblem) -> np.ndarray:
    nx = p.H.shape[0]
    return np.arange(nx - WRENCH, nx)


class Eliminated:
    """A formulation: the 6 base rows solved for `block_of(problem)`, then a warm-started ProxQP."""

    def __init__(self, block_of: Any, eps_abs: float, max_iter: int) -> None:
        self.block_of, self.solver = block_of, ProxsuiteSolver(eps_abs, max_iter)
        self.reductions: dict[int, Reduction] = {}

    def solve(self, p: QpProblem) -> tuple[np.ndarray, float, float, int]:
        """(x, reduction s, solve s, iterations)."""
        start = time.perf_counter()
        nx = p.H.shape[0]
        reduction = self.reductions.get(nx)
        if reduction is None:
            reduction = self.reductions[nx] = Reduction.of(p, self.block_of(p))
        reduced = reduction.reduce(p)
        mid = time.perf_counter()
        result = self.solver.solve(reduced)
        end = time.perf_counter()
        if not result.solved:
            raise RuntimeError(f"the reduced problem was not solved: {result.status}")
        return reduction.expand(result.x), mid - start, end - mid, result.iterations


class Full:
    """The problem as built, through ProxQP with some of its settings changed (`backend`, `box`)."""

    def __init__(self, eps_abs: float, max_iter: int, backend: Any = None, box: bool = True) -> None:
        self.eps_abs, self.max_iter = eps_abs, max_iter
        self.backend = proxsuite.proxqp.dense.DenseBackend.Automatic if backend is None else backend
        self.box, self.qp, self.dims = box, None, None

    def _rows(self, p: QpProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """C, l, u with the finite box bounds as rows of C when `box` is off."""
        if self.box:
            return p.C, p.lower, p.upper
        bounded = np.nonzero((p.lb > -INFINITY) | (p.ub < INFINITY))[0]
        E = np.zeros((bounded.size, p.H.shape[0]))
        E[np.arange(bounded.size), bounded] = 1.0
        return np.vstack([p.C, E]), np.concatenate([p.lower, p.lb[bounded]]), np.concatenate([p.upper,
                                                                                              p.ub[bounded]])

    def solve(self, p: QpProblem) -> tuple[np.ndarray, float, float, int]:
        start = time.perf_counter()
        C, lo, up = self._rows(p)
        box = (p.lb, p.ub) if self.box else ()
        mid = time.perf_counter()
        dims = (p.H.shape[0], p.A.shape[0], C.shape[0])
        if self.dims != dims:
            qp = proxsuite.proxqp.dense.QP(*dims, self.box, proxsuite.proxqp.dense.HessianType.Dense,
                                           self.backend)
            qp.settings.eps_abs, qp.settings.max_iter = self.eps_abs, self.max_iter
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.init(p.H, p.g, p.A, p.b, C, lo, up, *box)
            self.qp, self.dims = qp, dims
        else:
            self.qp.update(p.H, p.g, p.A, p.b, C, lo, up, *box, update_preconditioner=False)
        self.qp.solve()
        end = time.perf_counter()
        if self.qp.results.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
            raise RuntimeError(f"not solved: {self.qp.results.info.status}")
        return self.qp.results.x.copy(), mid - start, end - mid, int(self.qp.results.info.iter)


def record(robot_name: str, tasks: TaskConfig, walking: bool, ticks: int) -> list[QpProblem]:
    """Copies of the problems the controller builds in closed loop (see the module docstring)."""
    robot = load_robot(robot_name)
    sim = Simulation(robot, tasks.sim)
    ctrl = PushRecoveryController(robot, tasks.controller, sim.control_period)
    problems: list[QpProblem] = []
    build = ctrl.qp.build

    def recording(terms: Any, stance: tuple[str, ...]) -> QpProblem:
        p = build(terms, stance)
        if ctrl.stats.ticks > WARMUP and (not walking or len(stance) == 1):
            problems.append(QpProblem(*(np.array(getattr(p, f.name)) for f in fields(QpProblem))))
        return p

    ctrl.qp.build = recording
    if walking:
        for _ in range(round(tasks.trial.settle / sim.control_period)):
            sim.apply(ctrl.step(sim.read_state()))
            sim.step()
        ctrl.walk(4)
    limit = sim.time + 30.0
    while len(problems) < ticks and sim.time < limit:
        sim.apply(ctrl.step(sim.read_state()))
        sim.step()
    return problems


def measure(problems: list[QpProblem], eps_abs: float, max_iter: int) -> dict[str, dict[str, float]]:
    dense = proxsuite.proxqp.dense
    makers = {
        "full": lambda: Full(eps_abs, max_iter),
        "base": lambda: Eliminated(base_block, eps_abs, max_iter),
        "last_wrench": lambda: Eliminated(last_wrench_block, eps_abs, max_iter),
        "full_primal_ldlt": lambda: Full(eps_abs, max_iter, dense.DenseBackend.PrimalLDLT),
        "full_bounds_as_rows": lambda: Full(eps_abs, max_iter, box=False),
    }
    solvers = {name: make() for name, make in makers.items()}
    names = list(solvers)
    samples: dict[str, list[tuple[float, float, int]]] = {name: [] for name in names}
    worst = {name: [0.0, 0.0] for name in names}
    nv = None
    for k, p in enumerate(problems):
        answers = {}
        order = names[k % len(names):] + names[:k % len(names)]
        for name in order:
            x, reduce_s, solve_s, iterations = solvers[name].solve(p)
            answers[name] = x
            samples[name].append((reduce_s, solve_s, iterations))
        nv = p.H.shape[0] - WRENCH * ((p.A.shape[0] - BASE_DOFS) // WRENCH)
        for name in names:
            d = np.abs(answers[name] - answers["full"])
            worst[name] = [max(worst[name][0], float(d[:nv].max())), max(worst[name][1], float(d[nv:].max()))]
    out = {}
    for name in names:
        s = np.array(samples[name])
        out[name] = {"reduce_median_us": float(np.median(s[:, 0]) * 1e6),
                     "solve_median_us": float(np.median(s[:, 1]) * 1e6),
                     "total_median_us": float(np.median(s[:, 0] + s[:, 1]) * 1e6),
                     "iterations_mean": float(s[:, 2].mean()),
                     "max_acceleration_difference": worst[name][0], "max_wrench_difference": worst[name][1]}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="g1", help="robot file name or path (default: g1)")
    parser.add_argument("--tasks", default="default", help="task file name or path (default: default)")
    parser.add_argument("--ticks", type=int, default=1000, help="problems per case")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args(argv)
    tasks = load_tasks(args.tasks)
    wbc = tasks.controller.wbc
    out: dict[str, Any] = {}
    for case, walking in (("standing", False), ("walking_single_support", True)):
        problems = record(args.robot, tasks, walking, args.ticks)
        out[case] = {"problems": len(problems), "dims": [problems[0].H.shape[0], problems[0].A.shape[0],
                                                         problems[0].C.shape[0]],
                     "formulations": measure(problems, wbc.solver_eps_abs, wbc.solver_max_iter)}
    if args.json:
        print(json.dumps(out))
        return 0
    for case, c in out.items():
        n, n_eq, n_in = c["dims"]
        print(f"{case}: {c['problems']} problems, full problem {n} variables, {n_eq} equalities, {n_in} rows of C")
        header = ("formulation", "reduce", "solve", "total", "iter", "max|da|", "max|df|")
        print(f"  {header[0]:<20} " + " ".join(f"{h:>8}" for h in header[1:]))
        for name, f in c["formulations"].items():
            print(f"  {name:<20} {f['reduce_median_us']:8.1f} {f['solve_median_us']:8.1f} {f['total_median_us']:8.1f} "
                  f"{f['iterations_mean']:8.2f} {f['max_acceleration_difference']:8.1e} "
                  f"{f['max_wrench_difference']:8.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
