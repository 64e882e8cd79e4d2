"""LIPM capturability bounds used to report push envelopes (DESIGN: "Trials and benchmarks").

With ω = √(g/z0), a push that leaves the COG at rest over its ground projection with speed ΔV is capturable
with N steps iff ΔV ≤ ω·d_N, where d_0 = r is the distance from the COG's ground projection to the edge of
the support polygon along the push direction and d_N = r + l_max Σ_{i=1..N} e^{−iωΔt}.
"""

from __future__ import annotations

import numpy as np

from wbc_push.physics import GRAVITY


def lipm_omega(cog_height: float, gravity: float = GRAVITY) -> float:
    """ω = √(g / z0), the LIPM's natural frequency (eq. (1) of the paper)."""
    if cog_height <= 0:
        raise ValueError(f"COG height must be positive, got {cog_height}")
    return float(np.sqrt(gravity / cog_height))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (Andrew's monotone chain)."""
    # plain floats: the controller calls this with a handful of points, where numpy scalars cost far more
    pts = sorted(set(map(tuple, np.asarray(points, float).reshape(-1, 2).tolist())))
    if len(pts) < 3:
        return np.array(pts, float).reshape(-1, 2)

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def polygon_halfplanes(polygon: np.ndarray, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals N (k×2) and offsets d (k) with N p ≤ d inside a CCW convex polygon shrunk by margin."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", normals, polygon) - margin
    return normals, offsets


def distance_to_edge(point: np.ndarray, direction_rad: float, polygon: np.ndarray) -> float:
    """Distance from `point` (inside the CCW convex `polygon`) to its boundary along `direction_rad`.

    Negative when the point is already outside in that direction (then the 0-step bound is 0).
    """
    d = np.array([np.cos(direction_rad), np.sin(direction_rad)])
    normals, offsets = polygon_halfplanes(polygon)
    along = normals @ d
    slack = offsets - normals @ point
    forward = along > 1e-12
    return float(np.min(slack[forward] / along[forward]))


def capture_distance(r: float, max_step_length: float, omega: float, step_time: float, n_steps: int) -> float:
    """d_N = r + l_max Σ_{i=1..N} e^{−iωΔt}."""
    i = np.arange(1, n_steps + 1)
    return float(max(r, 0.0) + max_step_length * np.sum(np.exp(-i * omega * step_time)))


def bound_delta_v(r: float, omega: float, max_step_length: float = 0.0, step_time: float = 1.0,
                  n_steps: int = 0) -> float:
    """ΔV_N = ω·d_N: the largest impulse/mass the LIPM can capture with N steps."""
    return omega * capture_distance(r, max_step_length, omega, step_time, n_steps)
