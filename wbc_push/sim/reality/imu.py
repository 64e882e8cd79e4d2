"""The IMU as a real robot's reports it: an attitude filter's orientation, a mounted, biased, noisy gyro and
accelerometer.

Let R be the model's IMU frame in the world (MuJoCo's exact site orientation) and M the mounting error, the
physical sensor's frame in the model's IMU frame: M = R_x(roll_m) R_y(pitch_m). The sensor sits at R M.
Its attitude filter reports

    q = D(t) ⊗ (R M) ⊗ N,   D(t) = R_z(ψ̇ t)  (yaw drift about world z at ψ̇, from 0 at t = 0),
                             N = R_x(n_r) R_y(n_p), n_r, n_p ~ N(0, σ²) per sample (roll and pitch noise),

and its rate and specific-force sensors, in its own frame,

    ω = Mᵀ ω_model + b_ω + n_ω,   a = Mᵀ a_model + b_a + n_a,   n ~ N(0, σ² I) per sample.

The controller still assumes the sensor is the model's IMU frame: the mounting error, drift, biases and
noise reach it as they would on a robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np


def axis_quat(axis: int, angle: float) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation by `angle` (rad) about body axis `axis` (0 x, 1 y, 2 z)."""
    q = np.zeros(4)
    q[0] = math.cos(0.5 * angle)
    q[1 + axis] = math.sin(0.5 * angle)
    return q


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def yaw_of(q: np.ndarray) -> float:
    """The z-y-x yaw (rad) of a (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class ImuModel:
    """One trial's IMU errors (see the module docstring); `rng` draws the per-sample noise."""

    roll_pitch_noise: float        # rad (std)
    yaw_drift_rate: float          # rad/s
    mounting: np.ndarray           # quaternion M (w, x, y, z)
    gyro_bias: np.ndarray          # rad/s, 3
    gyro_noise: float              # rad/s (std)
    acc_bias: np.ndarray           # m/s², 3
    acc_noise: float               # m/s² (std)

    @staticmethod
    def from_params(roll_pitch_noise_rad: float, yaw_drift_deg_per_min: float, mounting_roll_deg: float,
                    mounting_pitch_deg: float, gyro_bias: np.ndarray, gyro_noise: float, acc_bias: np.ndarray,
                    acc_noise: float) -> ImuModel:
        mount = mul(axis_quat(0, math.radians(mounting_roll_deg)), axis_quat(1, math.radians(mounting_pitch_deg)))
        return ImuModel(roll_pitch_noise_rad, math.radians(yaw_drift_deg_per_min) / 60.0, mount,
                        np.asarray(gyro_bias, float), gyro_noise, np.asarray(acc_bias, float), acc_noise)

    @property
    def mounted(self) -> bool:
        return not (self.mounting[0] == 1.0 and not self.mounting[1:].any())

    def orientation(self, q_model: np.ndarray, t: float, rng: np.random.Generator) -> np.ndarray:
        """The attitude filter's quaternion at time `t` for the model's IMU orientation `q_model`."""
        q = mul(q_model, self.mounting) if self.mounted else np.array(q_model, float)
        if self.yaw_drift_rate != 0.0:
            q = mul(axis_quat(2, self.yaw_drift_rate * t), q)
        if self.roll_pitch_noise > 0.0:
            n = rng.normal(0.0, self.roll_pitch_noise, 2)
            q = mul(q, mul(axis_quat(0, n[0]), axis_quat(1, n[1])))
        return q

    def _to_sensor(self, v: np.ndarray) -> np.ndarray:
        if not self.mounted:
            return v
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.mounting)
        return R.reshape(3, 3).T @ v

    def gyro(self, omega_model: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = self._to_sensor(omega_model)
        if self.gyro_bias.any():
            out = out + self.gyro_bias
        if self.gyro_noise > 0.0:
            out = out + rng.normal(0.0, self.gyro_noise, 3)
        return out

    def accelerometer(self, acc_model: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = self._to_sensor(acc_model)
        if self.acc_bias.any():
            out = out + self.acc_bias
        if self.acc_noise > 0.0:
            out = out + rng.normal(0.0, self.acc_noise, 3)
        return out
