"""The IMU as a real robot's reports it: an attitude filter's orientation, a mounted, biased, noisy gyro and
accelerometer.

Let R be the model's IMU frame in the world (MuJoCo's exact site orientation) and M the mounting error, the
physical sensor's frame in the model's IMU frame: M = R_x(roll_m) R_y(pitch_m). The sensor sits at R M.
Its attitude filter reports

    q = D(t) ⊗ (R M) ⊗ N,   D(t) = R_z(ψ̇ t)  (yaw drift about world z at ψ̇, from 0 at t = 0),
                             N = R_x(n_r) R_y(n_p)  (the filter's roll and pitch error),

and its rate and specific-force sensors, in its own frame,

    ω = Mᵀ ω_model + b_ω + n_ω,   a = Mᵀ a_model + b_a + n_a,   n ~ N(0, σ² I) per sample.

The roll and pitch errors n are a second-order Gauss-Markov process per axis (`AttitudeError`): with T the
sample period, τ the correlation time and a = exp(−T/τ),

    y_k = a y_{k−1} + √(1 − a²) √2 σ w_k,   n_k = a n_{k−1} + (1 − a) y_k,   w_k ~ N(0, 1),

a wandering y (std √2 σ) smoothed once more with the same time constant, started from its stationary
distribution (y ~ N(0, 2σ²), n | y ~ N(y/2, σ²/2)): n has std σ and wanders over about τ. An attitude filter
integrates the gyro and corrects it slowly with the accelerometer, so its error wanders rather than jumping
from sample to sample, and its rate is of the gyro's noise, ~σ/τ (~5 mrad/s for 0.2° over 0.75 s). A
first-order process of the same σ and τ has a rate noise of σ √(2/(τT)) per sample (0.13 rad/s, 25 times
that): fed through the leg kinematics it read as ~4 cm/s of COG velocity noise, which no robot's gyro-driven
filter produces. τ = 0 makes n white (a new draw every sample).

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


class AttitudeError:
    """The filter's roll and pitch error, a second-order Gauss-Markov process per axis (module docstring)."""

    def __init__(self, std: float, correlation_time: float, period: float, rng: np.random.Generator) -> None:
        self.std = float(std)
        self.a = math.exp(-period / correlation_time) if correlation_time > 0.0 else 0.0
        self.rng = rng
        self._n: np.ndarray | None = None
        self._y: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.std > 0.0

    def sample(self) -> np.ndarray | None:
        if not self.active:
            return None
        if self.a == 0.0:
            self._n = self.rng.normal(0.0, self.std, 2)
        elif self._n is None or self._y is None:
            self._y = self.rng.normal(0.0, math.sqrt(2.0) * self.std, 2)
            self._n = 0.5 * self._y + self.rng.normal(0.0, self.std / math.sqrt(2.0), 2)
        else:
            w = self.rng.normal(0.0, math.sqrt(2.0) * self.std, 2)
            self._y = self.a * self._y + math.sqrt(1.0 - self.a * self.a) * w
            self._n = self.a * self._n + (1.0 - self.a) * self._y
        return self._n


def yaw_of(q: np.ndarray) -> float:
    """The z-y-x yaw (rad) of a (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class ImuModel:
    """One trial's IMU errors but the filter's roll and pitch error (`AttitudeError`, which keeps a state)."""

    yaw_drift_rate: float          # rad/s
    mounting: np.ndarray           # quaternion M (w, x, y, z)
    gyro_bias: np.ndarray          # rad/s, 3
    gyro_noise: float              # rad/s (std)
    acc_bias: np.ndarray           # m/s², 3
    acc_noise: float               # m/s² (std)

    @staticmethod
    def from_params(yaw_drift_deg_per_min: float, mounting_roll_deg: float,
                    mounting_pitch_deg: float, gyro_bias: np.ndarray, gyro_noise: float, acc_bias: np.ndarray,
                    acc_noise: float) -> ImuModel:
        mount = mul(axis_quat(0, math.radians(mounting_roll_deg)), axis_quat(1, math.radians(mounting_pitch_deg)))
        return ImuModel(math.radians(yaw_drift_deg_per_min) / 60.0, mount,
                        np.asarray(gyro_bias, float), gyro_noise, np.asarray(acc_bias, float), acc_noise)

    @property
    def mounted(self) -> bool:
        return not (self.mounting[0] == 1.0 and not self.mounting[1:].any())

    def orientation(self, q_model: np.ndarray, t: float, error: np.ndarray | None) -> np.ndarray:
        """The attitude filter's quaternion at time `t` for the model's IMU orientation `q_model`, with this
        sample's roll and pitch `error` (rad; None: none)."""
        q = mul(q_model, self.mounting) if self.mounted else np.array(q_model, float)
        if self.yaw_drift_rate != 0.0:
            q = mul(axis_quat(2, self.yaw_drift_rate * t), q)
        if error is not None:
            q = mul(q, mul(axis_quat(0, float(error[0])), axis_quat(1, float(error[1]))))
        return q

    def _to_sensor(self, v: np.ndarray) -> np.ndarray:
        """Mᵀ v with MuJoCo's own rotation (plain C loops: no numpy reduction whose rounding could vary)."""
        if not self.mounted:
            return v
        inverse, out = np.zeros(4), np.zeros(3)
        mujoco.mju_negQuat(inverse, self.mounting)
        mujoco.mju_rotVecQuat(out, np.ascontiguousarray(v, dtype=float), inverse)
        return out

    def _sensed(self, v: np.ndarray, bias: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
        """Mᵀ v + b + n, n ~ N(0, noise² I): a rate or specific-force sensor's reading."""
        out = self._to_sensor(v)
        if bias.any():
            out = out + bias
        if noise > 0.0:
            out = out + rng.normal(0.0, noise, 3)
        return out

    def gyro(self, omega_model: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self._sensed(omega_model, self.gyro_bias, self.gyro_noise, rng)

    def accelerometer(self, acc_model: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self._sensed(acc_model, self.acc_bias, self.acc_noise, rng)
