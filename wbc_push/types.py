"""Data crossing module lines: what the robot reports, what the controller commands, what a push is.

Quaternions are (w, x, y, z) at every public boundary (MuJoCo and Unitree order). A biped's feet are
named "left" (+y of the heading frame) and "right".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def other_foot(foot: str) -> str:
    """The other foot: "left" <-> "right"."""
    return "right" if foot == "left" else "left"


def lateral_sign(foot: str) -> float:
    """The side a foot is on, across the heading: +1 for the left foot, -1 for the right."""
    return 1.0 if foot == "left" else -1.0


@dataclass(frozen=True)
class RobotState:
    """One sample of what a real humanoid's sensors report, and nothing else.

    Joint arrays are in the robot file's order (for the G1, the Unitree motor index).
    `foot_wrenches` is (2, 6) [force; torque] for (left, right) in each sole frame, measured at the
    ankle F/T sensors and expressed at the sole frame origin, or None when the robot has no such sensors.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    imu_quat: np.ndarray  # (w, x, y, z), IMU frame in the world
    imu_gyro: np.ndarray  # rad/s, IMU frame
    imu_acc: np.ndarray   # m/s^2 specific force, IMU frame
    foot_wrenches: np.ndarray | None = None


@dataclass(frozen=True)
class JointCommand:
    """Per-motor command: τ_motor = tau + kp (q − q_meas) + kd (dq − dq_meas), clipped to ±effort."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    safe_fallback: bool = False


@dataclass(frozen=True)
class PushSpec:
    """An external push: a constant world force on `point` (body frame) of `body` for `duration` s."""

    body: str
    point: np.ndarray
    force: np.ndarray
    start: float
    duration: float

    @staticmethod
    def from_delta_v(body: str, direction_deg: float, dv: float, mass: float, start: float,
                     duration: float, point: np.ndarray | None = None) -> PushSpec:
        """A horizontal push whose impulse / mass is `dv`; 0° pushes toward +x, 90° toward +y."""
        angle = np.deg2rad(direction_deg)
        magnitude = dv * mass / duration
        force = magnitude * np.array([np.cos(angle), np.sin(angle), 0.0])
        return PushSpec(body, np.zeros(3) if point is None else np.asarray(point, float), force, start, duration)

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration
