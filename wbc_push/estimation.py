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


def quat_wxyz_to_matrix(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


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
        self.sole_ids = {f.name: self.model.getFrameId(f.sole_frame) for f in robot.feet}
        self.anchors: dict[str, np.ndarray] | None = None

    def reset(self) -> None:
        self.anchors = None

    def update(self, state: RobotState) -> EstimatedState:
        R = quat_wxyz_to_matrix(state.imu_quat) @ self.imu_in_base.T
        q = np.zeros(self.model.nq)
        q[3:7] = pin.Quaternion(R).coeffs()
        q[7:] = state.q
        v = np.zeros(self.model.nv)
        v[3:6] = self.imu_in_base @ state.imu_gyro
        v[6:] = state.dq
        pin.forwardKinematics(self.model, self.data, q, v)
        relative, velocity = {}, {}
        for name, fid in self.sole_ids.items():
            relative[name] = pin.updateFramePlacement(self.model, self.data, fid).translation.copy()
            velocity[name] = pin.getFrameVelocity(self.model, self.data, fid, LWA).linear.copy()
        if self.anchors is None:
            height = -np.mean([p[2] for p in relative.values()])
            self.anchors = {name: p + np.array([0.0, 0.0, height]) for name, p in relative.items()}
        stance = tuple(relative)
        base = np.mean([self.anchors[s] - relative[s] for s in stance], axis=0)
        base_velocity_world = -np.mean([velocity[s] for s in stance], axis=0)
        q[:3] = base
        v[:3] = R.T @ base_velocity_world
        soles = {s: self.anchors[s].copy() for s in stance}
        return EstimatedState(state.t, q, v, stance, soles)
