"""Weighted QP tasks over joint accelerations a: each gives rows (A, b) of the cost w ‖A a − b‖².

Small objects with a `set_target`, in the style of mink and pink; gains and weights from tasks/*.toml.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np
import pinocchio as pin

from wbc_push.wbc.terms import ModelTerms


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (np.cross costs ~20x more on arrays this small)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


@cache
def _joint_indices(nv: int, n: int) -> np.ndarray:
    return np.arange(nv - n, nv)


class _WeightedTask:
    """A task's cost w ‖A a − b‖² adds w AᵀA to H and −w Aᵀb to g."""

    weight: float

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def add_normal_equations(self, terms: ModelTerms, H: np.ndarray, g: np.ndarray) -> None:
        A, b = self.rows(terms)
        wA_t = self.weight * A.T
        H += wA_t @ A
        g -= wA_t @ b


@dataclass
class ComTask(_WeightedTask):
    """COG tracking: J_com a + J̇_com v = c̈* + Kp (c* − c) + Kd (ċ* − ċ)."""

    weight: float
    kp: np.ndarray
    kd: np.ndarray
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    target_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    target_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def set_target(self, com: np.ndarray, velocity: np.ndarray | None = None,
                   acceleration: np.ndarray | None = None) -> None:
        self.target = np.asarray(com, float).copy()
        self.target_velocity = np.zeros(3) if velocity is None else np.asarray(velocity, float)
        self.target_acceleration = np.zeros(3) if acceleration is None else np.asarray(acceleration, float)

    measured: np.ndarray | None = None
    measured_velocity: np.ndarray | None = None

    def set_measurement(self, com: np.ndarray | None, velocity: np.ndarray | None) -> None:
        """Feed back an estimated COG (e.g. the Kalman filter's) instead of the kinematic one."""
        self.measured, self.measured_velocity = com, velocity

    def desired_acceleration(self, terms: ModelTerms) -> np.ndarray:
        com = terms.com if self.measured is None else self.measured
        velocity = terms.com_velocity if self.measured_velocity is None else self.measured_velocity
        return (self.target_acceleration + self.kp * (self.target - com)
                + self.kd * (self.target_velocity - velocity))

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        return terms.com_jacobian, self.desired_acceleration(terms) - terms.com_drift


@dataclass
class AngularMomentumTask(_WeightedTask):
    """Centroidal angular momentum: A_g,ang a + Ȧ_g,ang v = L̇* − Kd (L − L*)."""

    weight: float
    kd: float
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    target_rate: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def set_target(self, momentum: np.ndarray, rate: np.ndarray | None = None) -> None:
        self.target = np.asarray(momentum, float).copy()
        self.target_rate = np.zeros(3) if rate is None else np.asarray(rate, float)

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        rate = self.target_rate - self.kd * (terms.momentum[3:] - self.target)
        return terms.centroidal_map[3:], rate - terms.centroidal_drift[3:]


@dataclass
class OrientationTask(_WeightedTask):
    """A frame's orientation: ω̇ = Kp log(R* Rᵀ) − Kd ω (world frame)."""

    frame: str
    weight: float
    kp: np.ndarray
    kd: np.ndarray
    target: np.ndarray = field(default_factory=lambda: np.eye(3))

    def set_target(self, rotation: np.ndarray) -> None:
        self.target = np.asarray(rotation, float).copy()

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        f = terms.orientations[self.frame]
        error = pin.log3(self.target @ f.rotation.T)
        desired = self.kp * error - self.kd * f.angular_velocity
        return f.jacobian, desired - f.drift


@dataclass
class PostureTask(_WeightedTask):
    """Joint posture: a_j = Kp (q* − q) − Kd q̇ on the actuated joints."""

    weight: float
    kp: float
    kd: float
    target: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def set_target(self, q_joints: np.ndarray) -> None:
        self.target = np.asarray(q_joints, float).copy()

    def joint_accelerations(self, terms: ModelTerms) -> np.ndarray:
        """b = Kp (q* − q) − Kd q̇: the desired accelerations of the actuated joints."""
        n = self.target.size
        return self.kp * (self.target - terms.q[-n:]) - self.kd * terms.v[-n:]

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        nv = terms.v.size
        n = self.target.size
        A = np.zeros((n, nv))
        A[:, nv - n:] = np.eye(n)
        return A, self.joint_accelerations(terms)

    def add_normal_equations(self, terms: ModelTerms, H: np.ndarray, g: np.ndarray) -> None:
        n = self.target.size
        joints = _joint_indices(H.shape[0], n)
        H[joints, joints] += self.weight
        g[-n:] -= self.weight * self.joint_accelerations(terms)


@dataclass
class SwingFootTask(_WeightedTask):
    """A sole frame's pose (swing foot): p̈ = p̈* + Kp (p* − p) + Kd (ṗ* − ṗ), ω̇ = Kp log(R* Rᵀ) − Kd ω.

    Built from the frame's LOCAL Jacobian and drift (the contact terms): world rows are R J, and the
    classical linear drift adds ω × v to the spatial one.
    """

    frame: str
    weight: float
    kp: np.ndarray
    kd: np.ndarray
    active: bool = False
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def set_target(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                   rotation: np.ndarray) -> None:
        self.position, self.velocity, self.acceleration = position, velocity, acceleration
        self.rotation = rotation

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        c = terms.contacts[self.frame]
        R, J = c.rotation, c.jacobian
        A = np.empty((6, J.shape[1]))
        np.matmul(R, J[:3], out=A[:3])
        np.matmul(R, J[3:], out=A[3:])
        velocity = A @ terms.v                        # world (linear; angular)
        linear, angular = velocity[:3], velocity[3:]
        drift = R @ c.drift.reshape(2, 3).T          # world columns: spatial linear drift, angular drift
        b = np.empty(6)
        # classical linear drift: the spatial one plus ω × v (both rotate to the world alike)
        b[:3] = (self.acceleration + self.kp[:3] * (self.position - c.translation)
                 + self.kd[:3] * (self.velocity - linear) - drift[:, 0] - cross3(angular, linear))
        b[3:] = self.kp[3:] * pin.log3(self.rotation @ R.T) - self.kd[3:] * angular - drift[:, 1]
        return A, b
