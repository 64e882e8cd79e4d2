"""Floating-base state estimation from what a real humanoid reports (no simulator truth).

`LegKinematicsEstimator`: base orientation and angular velocity from the IMU; base position and linear
velocity from leg kinematics, anchored at the feet, which stay where they were first seen (double support).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wbc_push.robot import RobotSpec
from wbc_push.types import RobotState

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def quat_multiply(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quat_wxyz_to_matrix(quat: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = (float(c) for c in quat)
    norm = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def yaw_rotation(rotation: np.ndarray) -> np.ndarray:
    """The rotation about world z that has the same heading as `rotation`."""
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class EstimatedState:
    """Pinocchio configuration q (x, y, z, qx, qy, qz, qw, joints) and velocity v of the robot."""

    t: float
    q: np.ndarray
    v: np.ndarray
    stance: tuple[str, ...]
    sole_positions: dict[str, np.ndarray]


class LegKinematicsEstimator:
    """Base pose and twist from IMU + joint encoders, with both feet assumed fixed on flat ground."""

    def __init__(self, robot: RobotSpec) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = self.model.createData()
        imu = self.model.frames[self.model.getFrameId(robot.imu_link)]
        base = self.model.frames[self.model.getFrameId(robot.base_link)]
        if imu.parentJoint != base.parentJoint:
            raise ValueError(f"{robot.path}: sensors.imu_link '{robot.imu_link}' must be rigidly attached to "
                             f"the base '{robot.base_link}'")
        self.imu_in_base = (base.placement.inverse() * imu.placement).rotation
        qib = pin.Quaternion(self.imu_in_base)
        self._base_in_imu = (qib.w, -qib.x, -qib.y, -qib.z)  # (w, x, y, z) of the inverse rotation
        self.stance = tuple(f.name for f in robot.feet)  # both feet, always, in this estimator
        self._stance_ids = [self.model.getFrameId(f.sole_frame) for f in robot.feet]
        self.anchors: np.ndarray | None = None  # world sole positions, one row per stance foot

    def reset(self) -> None:
        self.anchors = None

    def update(self, state: RobotState) -> EstimatedState:
        w, x, y, z = quat_multiply(tuple(state.imu_quat.tolist()), self._base_in_imu)
        norm = (w * w + x * x + y * y + z * z) ** 0.5
        if not norm > 0.5:
            raise ValueError(f"IMU quaternion {state.imu_quat} is not a rotation")
        R = quat_wxyz_to_matrix((w, x, y, z))
        model, data = self.model, self.data
        q = np.empty(model.nq)
        q[:3] = 0.0
        q[3:7] = (x / norm, y / norm, z / norm, w / norm)  # Pinocchio stores (x, y, z, w)
        q[7:] = state.q
        v = np.empty(model.nv)
        v[:3] = 0.0
        v[3:6] = self.imu_in_base @ state.imu_gyro
        v[6:] = state.dq
        pin.forwardKinematics(model, data, q, v)
        stance = self.stance
        relative = np.array([pin.updateFramePlacement(model, data, fid).translation for fid in self._stance_ids])
        velocity = np.array([pin.getFrameVelocity(model, data, fid, LWA).linear for fid in self._stance_ids])
        if self.anchors is None:
            self.anchors = relative - [0.0, 0.0, relative[:, 2].mean()]
        n = len(stance)
        q[:3] = (self.anchors - relative).sum(axis=0) / n
        v[:3] = R.T @ velocity.sum(axis=0) / -n
        return EstimatedState(state.t, q, v, stance, dict(zip(stance, self.anchors.copy(), strict=True)))
