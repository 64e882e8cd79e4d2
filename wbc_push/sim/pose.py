"""Where a simulated robot starts, and the start heading frame the harness measures in.

A real IMU's yaw at start is arbitrary, so a trial may start the robot at any heading and horizontal position
(`StartPose`). The harness then speaks the robot's language, not the world's: push directions are relative
to the initial heading (0° = forward along the robot's initial facing, 90° = toward its left), and what it
measures (logs, distances, directions) is expressed in the start heading frame: x along the initial facing,
y to its left, z up, origin where the base started.

The zero pose is the identity bit for bit: every conversion returns its input's values unchanged (no
rotation by cos 0 / sin 0, no subtraction of 0), so trials at yaw 0 from the origin compute exactly what they
did before starting poses existed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StartPose:
    """A start heading (yaw about world z, degrees, counter-clockwise) and the base's horizontal position (m)."""

    yaw_deg: float = 0.0
    x: float = 0.0
    y: float = 0.0

    def __post_init__(self) -> None:
        for name in ("yaw_deg", "x", "y"):
            value = getattr(self, name)
            if isinstance(value, bool) or not math.isfinite(float(value)):
                raise ValueError(f"start pose: {name} must be a finite number, got {value!r}")

    @property
    def rotated(self) -> bool:
        return self.yaw_deg != 0.0

    @property
    def moved(self) -> bool:
        return self.x != 0.0 or self.y != 0.0

    def rotation(self) -> np.ndarray:
        """R_z(yaw) as a 2x2 matrix: heading-frame vectors to world vectors (horizontal part)."""
        a = math.radians(self.yaw_deg)
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s], [s, c]])

    def quaternion(self) -> np.ndarray:
        """The yaw as a unit quaternion (w, x, y, z)."""
        half = 0.5 * math.radians(self.yaw_deg)
        return np.array([math.cos(half), 0.0, 0.0, math.sin(half)])

    def world_direction_deg(self, heading_deg: float) -> float:
        """A direction in the start heading frame as a world direction (degrees)."""
        return heading_deg + self.yaw_deg if self.rotated else heading_deg

    def heading_direction_deg(self, world_deg: float) -> float:
        """A world direction (degrees, as atan2 gives it: in [-180, 180]) in the start heading frame, in the
        same range."""
        if not self.rotated or not math.isfinite(world_deg):
            return world_deg
        return math.degrees(math.atan2(math.sin(math.radians(world_deg - self.yaw_deg)),
                                       math.cos(math.radians(world_deg - self.yaw_deg))))

    def to_world_vectors(self, v: np.ndarray) -> np.ndarray:
        """Vectors (last axis: x, y[, z]) from the heading frame to the world: R_z(yaw) v."""
        v = np.asarray(v, dtype=float)
        if not self.rotated:
            return v.copy()
        out = v.copy()
        out[..., :2] = v[..., :2] @ self.rotation().T
        return out

    def to_heading_vectors(self, v: np.ndarray) -> np.ndarray:
        """World vectors (last axis: x, y[, z]) in the heading frame: R_z(yaw)ᵀ v (velocities, momenta,
        displacements; anything without an origin)."""
        v = np.asarray(v, dtype=float)
        if not self.rotated:
            return v.copy()
        out = v.copy()
        out[..., :2] = v[..., :2] @ self.rotation()
        return out

    def to_heading_positions(self, p: np.ndarray) -> np.ndarray:
        """World points (last axis: x, y[, z]) in the heading frame, relative to the start position:
        R_z(yaw)ᵀ (p − start)."""
        p = np.asarray(p, dtype=float)
        if self.moved:
            p = p.copy()
            p[..., 0] -= self.x
            p[..., 1] -= self.y
        return self.to_heading_vectors(p)
