"""N-step capture plans in the LIPM, with the legs' limits: the footholds and swing times of a recovery, and the
largest push such a plan can still catch (the honest capturability bound the envelopes report against).

Per step k, the stance foot's ankle holds the ZMP p_k at the point of its sole nearest the capture point (the
best it can do against the divergence), and the capture point at the swing's landing after T_k is

    ξ_{k+1} = p_k + (ξ_k − p_k) e^{ω T_k}.

The swing foot lands at ξ_{k+1} clamped to the step limits about the stance foot (`stepping.limit_step`: the
step length, and a lateral band on the swing side: the legs never cross). The robot is captured once ξ lies
in the two soles' hull after a landing (or before any step, standing). Otherwise the feet alternate: the
foot that just landed carries the next swing of the other. The first swing may be under way already
(walking: `time_left` of it); later swings take `step_time`.

This greedy plan (each foothold as near the capture point as the legs allow) is one strategy, so the bound
from it is what that strategy achieves in the LIPM: it counts what the usual ω·(r + l Σ e^{−iωT}) formula
does not, that a side push toward a stance foot cannot be caught by a crossing step, and that the foot
carrying the robot cannot take the first step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from wbc_push.capturability import convex_hull, polygon_halfplanes
from wbc_push.stepping import StepLimits, limit_step
from wbc_push.types import lateral_sign, other_foot


@dataclass(frozen=True)
class PlannedStep:
    """One step of a plan: `foot` lands with its sole centre at `centre` (x, y, world) after `duration` s
    (from the previous landing; the first from now)."""

    foot: str
    centre: np.ndarray
    duration: float


@dataclass(frozen=True)
class CapturePlan:
    steps: tuple[PlannedStep, ...]
    captured: bool
    capture_point: np.ndarray      # ξ after the last step (or now, without one)


def nearest_in_polygon(point: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """The point of a convex CCW polygon nearest to `point` (itself when inside)."""
    normals, offsets = polygon_halfplanes(polygon)
    if np.all(normals @ point <= offsets + 1e-12):
        return point.copy()
    best, best_d = polygon[0], math.inf
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = b - a
        s = float(np.clip((point - a) @ edge / max(float(edge @ edge), 1e-18), 0.0, 1.0))
        candidate = a + s * edge
        d = float(np.linalg.norm(point - candidate))
        if d < best_d:
            best, best_d = candidate, d
    return np.asarray(best, float)


def _inside(point: np.ndarray, polygon: np.ndarray) -> bool:
    normals, offsets = polygon_halfplanes(polygon)
    return bool(np.all(normals @ point <= offsets + 1e-12))


def _best(plans: list[CapturePlan], sole: Callable[[np.ndarray], np.ndarray]) -> CapturePlan:
    """The plan that catches ξ in the fewest steps, else the one whose ξ ends nearest its last sole."""
    return min(plans, key=lambda p: (not p.captured, len(p.steps) if p.captured else 0, _shortfall(p, sole)))


def plan_capture(xi: np.ndarray, centres: Mapping[str, np.ndarray], sole: Callable[[np.ndarray], np.ndarray],
                 omega: float, limits: StepLimits, step_time: float, max_steps: int,
                 swing: str | None = None, time_left: float | None = None,
                 heading: np.ndarray | None = None, earliest: float | None = None) -> CapturePlan:
    """The greedy plan of at most `max_steps` steps (see the module docstring) from capture point `xi`.

    `centres`: the feet's sole centres (x, y, world); `sole(centre)`: the sole polygon (CCW corners, world) of a
    foot whose centre is there; `swing`: the foot in the air (None: both on the ground, and the first swing is
    whichever foot's plan catches ξ in fewer steps, or ends nearer its support); `time_left` of that swing
    (default `step_time`); `earliest`: the swing may land this soon instead (re-timed), the best of five
    landing times from it to `time_left` is taken; `heading`: the 2x2 rotation from the heading frame to the
    world."""
    feet = {f: np.asarray(c, float)[:2].copy() for f, c in centres.items()}
    xi = np.asarray(xi, float)[:2].copy()
    if swing is None:
        if _inside(xi, convex_hull(np.vstack([sole(c) for c in feet.values()]))):
            return CapturePlan((), True, xi)
        return _best([plan_capture(xi, feet, sole, omega, limits, step_time, max_steps, f, step_time, heading)
                      for f in ("left", "right")], sole)
    if earliest is not None and time_left is not None and earliest < time_left:
        return _best([plan_capture(xi, feet, sole, omega, limits, step_time, max_steps, swing, float(t), heading)
                      for t in np.linspace(earliest, time_left, 5)], sole)
    steps: list[PlannedStep] = []
    duration = step_time if time_left is None else max(time_left, 0.0)
    captured = False
    for _ in range(max_steps):
        stance = other_foot(swing)
        p = nearest_in_polygon(xi, sole(feet[stance]))
        xi = p + (xi - p) * math.exp(omega * duration)
        landing = limit_step(xi, feet[stance], lateral_sign(swing), limits, heading)
        feet[swing] = landing
        steps.append(PlannedStep(swing, landing.copy(), duration))
        if _inside(xi, convex_hull(np.vstack([sole(c) for c in feet.values()]))):
            captured = True
            break
        swing, duration = stance, step_time
    return CapturePlan(tuple(steps), captured, xi)


def _shortfall(plan: CapturePlan, sole: Callable[[np.ndarray], np.ndarray]) -> float:
    """How far ξ ends from the last landed sole (0 when captured)."""
    if plan.captured or not plan.steps:
        return 0.0
    last = plan.steps[-1]
    return float(np.linalg.norm(plan.capture_point - nearest_in_polygon(plan.capture_point, sole(last.centre))))


def capturable_delta_v(com: np.ndarray, velocity: np.ndarray, direction: np.ndarray, omega: float,
                       plan: Callable[[np.ndarray], CapturePlan], high: float = 4.0, tolerance: float = 1e-3
                       ) -> float:
    """The largest ΔV along the unit vector `direction` (an impulse on a COG at `com` moving at `velocity`,
    x, y) whose capture point ξ = c + (ċ + ΔV u) / ω the planner `plan(ξ)` catches: the first failure on a
    0.05 m/s grid from 0, refined by bisection to `tolerance` (for the greedy plan, catching is not strictly
    monotone in ΔV). 0 when the unpushed state is not caught."""
    c, v, u = (np.asarray(a, float)[:2] for a in (com, velocity, direction))

    def caught(dv: float) -> bool:
        return plan(c + (v + dv * u) / omega).captured

    if not caught(0.0):
        return 0.0
    coarse, dv = 0.05, 0.0
    while dv + coarse <= high and caught(dv + coarse):
        dv += coarse
    low, up = dv, min(dv + coarse, high)
    while up - low > tolerance:
        mid = 0.5 * (low + up)
        low, up = (mid, up) if caught(mid) else (low, mid)
    return low
