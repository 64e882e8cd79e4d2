"""Statistics of randomised trials: success rates with Wilson intervals, binned success, a logistic fit.

- Wilson score interval for k successes in n Bernoulli trials (z = 1.96 for 95 %):
      centre = (p̂ + z²/2n) / (1 + z²/n),  half = z √(p̂(1 − p̂)/n + z²/4n²) / (1 + z²/n),  p̂ = k/n.
  Unlike p̂ ± z√(p̂(1−p̂)/n) it stays in [0, 1] and does not collapse to a point at 0 or n successes.
- Logistic fit of failure against one parameter x (standardised, u = (x − x̄)/s):
      P(fail | u) = 1 / (1 + exp(−(a + b u))),
  by Newton's method on the log-likelihood with a small ridge λ on b (finite under perfect separation); b is
  the change in the log-odds of failure per standard deviation of x, its standard error from the inverse
  Hessian (the Wald interval b ± 1.96 SE). One parameter at a time: with hundreds of trials and tens of
  parameters drawn independently, the univariate slopes are what the draws can support.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

Z95 = 1.959963984540054          # the 97.5 % quantile of the standard normal
LEG_WORDS = ("hip", "knee", "ankle")


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (see the module docstring); (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class LogisticFit:
    """P(fail) = σ(a + b u), u the standardised parameter (see the module docstring)."""

    intercept: float
    slope: float            # log-odds of failure per standard deviation
    slope_se: float
    mean: float
    std: float

    @property
    def z(self) -> float:
        return self.slope / self.slope_se if self.slope_se > 0 else 0.0

    @property
    def interval(self) -> tuple[float, float]:
        return self.slope - Z95 * self.slope_se, self.slope + Z95 * self.slope_se


def logistic_fit(x: np.ndarray, failed: np.ndarray, ridge: float = 1e-3, iterations: int = 50) -> LogisticFit | None:
    """The univariate logistic fit of `failed` (0/1) on `x`; None when x is constant or the outcome is."""
    x, y = np.asarray(x, float), np.asarray(failed, float)
    std = float(x.std())
    if x.size < 3 or std <= 0.0 or y.min() == y.max():
        return None
    u = (x - x.mean()) / std
    A = np.column_stack([np.ones_like(u), u])
    w = np.zeros(2)
    penalty = np.diag([0.0, ridge])
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(A @ w)))
        gradient = A.T @ (y - p) - penalty @ w
        hessian = (A * (p * (1 - p))[:, None]).T @ A + penalty
        step = np.linalg.solve(hessian, gradient)
        w = w + step
        if np.max(np.abs(step)) < 1e-10:
            break
    p = 1.0 / (1.0 + np.exp(-(A @ w)))
    covariance = np.linalg.inv((A * (p * (1 - p))[:, None]).T @ A + penalty)
    return LogisticFit(float(w[0]), float(w[1]), float(math.sqrt(max(covariance[1, 1], 0.0))), float(x.mean()), std)


def binned_success(x: np.ndarray, recovered: np.ndarray, bins: int = 4) -> list[tuple[float, float, int, int]]:
    """Success per quantile bin of `x`: (low edge, high edge, recovered, n) for each of `bins` bins."""
    x, ok = np.asarray(x, float), np.asarray(recovered, bool)
    edges = np.quantile(x, np.linspace(0.0, 1.0, bins + 1))
    out = []
    for i in range(bins):
        inside = (x >= edges[i]) & ((x <= edges[i + 1]) if i == bins - 1 else (x < edges[i + 1]))
        out.append((float(edges[i]), float(edges[i + 1]), int(ok[inside].sum()), int(inside.sum())))
    return out


def features(rows: Sequence[Mapping[str, str]], parameter_columns: Sequence[str]) -> dict[str, np.ndarray]:
    """The quantities the sensitivity is fitted on, per trial: every drawn per-trial parameter and every
    per-axis one as it is, per-joint parameters as their mean over the leg joints (`*.legs_mean`) and over
    all joints (`*.mean`), per-link ones as their mean (`*.mean`), and the push's ΔV fraction (or ΔV)."""
    columns = list(parameter_columns)
    groups: dict[str, list[str]] = {}
    singles: list[str] = []
    for name in columns:
        table, key, *rest = name.split(".")
        if not rest or (len(rest) == 1 and rest[0] in ("x", "y", "z")):
            singles.append(name)
        else:
            groups.setdefault(f"{table}.{key}", []).append(name)
    values = {name: np.array([float(r[name]) for r in rows]) for name in columns}
    out = {name: values[name] for name in singles}
    for base, names in groups.items():
        out[f"{base}.mean"] = np.mean([values[n] for n in names], axis=0)
        legs = [n for n in names if any(w in n.rsplit(".", 1)[-1] for w in LEG_WORDS)]
        if legs and len(legs) < len(names) and base.startswith(("actuator", "joint_torque")):
            out[f"{base}.legs_mean"] = np.mean([values[n] for n in legs], axis=0)
    fractions = [r.get("dv_fraction", "") for r in rows]
    if all(fractions):
        out["push.dv_fraction"] = np.array([float(f) for f in fractions])
    out["push.dv_mps"] = np.array([float(r["dv_mps"]) for r in rows])
    return out
