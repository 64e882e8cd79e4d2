"""Weighted QP tasks over joint accelerations a: each gives rows (A, b) of the cost w ‖A a − b‖².

Small objects with a `set_target`, in the style of mink and pink; gains and weights from tasks/*.toml. Their
rows are computed by the compiled kernels of `wbc.assembly`, the same that assemble the QP.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np

from wbc_push.wbc import assembly
from wbc_push.wbc.terms import ModelTerms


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

    def feedback(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        """The COG and its rate fed back: the estimate set, else the kinematic one."""
        com = terms.com if self.measured is None else self.measured
        velocity = terms.com_velocity if self.measured_velocity is None else self.measured_velocity
        return com, velocity

    def targets(self) -> np.ndarray:
        """Rows c*, ċ*, c̈*."""
        return np.array([self.target, self.target_velocity, self.target_acceleration], float)

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        A, b = np.empty((3, terms.v.size)), np.empty(3)
        assembly.com_rows(terms.com_jacobian, terms.com_drift, *self.feedback(terms), self.targets(), self.kp,
                          self.kd, A, b)
        return A, b

    def desired_acceleration(self, terms: ModelTerms) -> np.ndarray:
        """c̈* + Kp (c* − c) + Kd (ċ* − ċ)."""
        return self.rows(terms)[1] + terms.com_drift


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
        A, b = np.empty((3, terms.v.size)), np.empty(3)
        assembly.momentum_rows(terms.centroidal_map, terms.centroidal_drift, terms.momentum, self.target,
                               self.target_rate, float(self.kd), A, b)
        return A, b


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
        A, b = np.empty((3, terms.v.size)), np.empty(3)
        assembly.orientation_rows(f.jacobian, f.drift, f.rotation, f.angular_velocity, self.target, self.kp,
                                  self.kd, A, b)
        return A, b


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
        out = np.empty(self.target.size)
        assembly.posture_accelerations(self.target, terms.q, terms.v, self.kp, self.kd, out)
        return out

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

    def targets(self) -> np.ndarray:
        """Rows p*, ṗ*, p̈*."""
        return np.array([self.position, self.velocity, self.acceleration], float)

    def rows(self, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        c = terms.contacts[self.frame]
        A, b = np.empty((6, terms.v.size)), np.empty(6)
        assembly.swing_rows(c.jacobian, c.drift, c.rotation, c.translation, terms.v, self.position, self.velocity,
                            self.acceleration, self.rotation, self.kp, self.kd, A, b)
        return A, b
