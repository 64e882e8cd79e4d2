"""Pure functions of the runner's safety: the damping command, the ramp-in blend, the client-side terminations.

Damping: kp = 0, kd = the robot file's `drive.damping_kd`, q = the measured posture (or the nominal one when
none is known; with kp = 0 it only has to be inside the limits), dq = 0, tau = 0: the drive then applies
τ = −kd·dq_meas, slowing every joint without holding a posture.

Ramp-in: over α ∈ [0, 1] the command goes from the measured posture q₀ to the controller's command c,
    q = (1 − α) q₀ + α c.q,  dq = α c.dq,  tau = (τ₀ + (1 − τ₀) α) c.tau,  kp = (g₀ + (1 − g₀) α) kp_robot,
    kd = kd_robot,
g₀ = `runner.ramp_gain_start`, τ₀ = `runner.ramp_torque_start`; then clipped to the limits like every command.

Terminations (unitree_sdk2's G1 client-side checks): IMU tilt acos(R_zz) = acos(1 − 2(x² + y²)) for the
quaternion (w, x, y, z) beyond `max_tilt_rad`; any |dq| beyond `max_joint_velocity_radps`; ‖gyro‖ beyond
`max_body_rate_radps`.
"""

from __future__ import annotations

import math

import numpy as np

from wbc_push.bridge.config import RunnerConfig
from wbc_push.command import clip_command
from wbc_push.robot import RobotSpec
from wbc_push.types import JointCommand, RobotState


def damping_command(robot: RobotSpec, q: np.ndarray | None) -> JointCommand:
    """kp = 0, kd = `drive.damping_kd`, q = `q` (or the nominal posture), dq = 0, tau = 0 (see the module)."""
    n = robot.n_joints
    held = robot.q_standing if q is None or not np.isfinite(q).all() else q
    held = np.minimum(np.maximum(held, robot.q_min), robot.q_max)
    return JointCommand(held.copy(), np.zeros(n), np.zeros(n), np.zeros(n), robot.drive.damping_kd.copy(),
                        safe_fallback=True)


def ramp_command(robot: RobotSpec, q0: np.ndarray, target: JointCommand, alpha: float,
                 gain_start: float, torque_start: float) -> JointCommand:
    """The ramp-in blend at α (clamped to [0, 1]) from the measured posture `q0` to `target`."""
    a = min(max(alpha, 0.0), 1.0)
    command = clip_command(robot, (1.0 - a) * q0 + a * target.q, a * target.dq,
                           (torque_start + (1.0 - torque_start) * a) * target.tau, safe=target.safe_fallback)
    kp = (gain_start + (1.0 - gain_start) * a) * robot.kp
    return JointCommand(command.q, command.dq, command.tau, kp, robot.kd.copy(), command.safe_fallback)


def tilt(quat: np.ndarray) -> float:
    """Angle between the IMU's z axis and world z, rad, for a unit quaternion (w, x, y, z)."""
    _, x, y, _ = (float(v) for v in quat)
    return math.acos(min(max(1.0 - 2.0 * (x * x + y * y), -1.0), 1.0))


TILT, JOINT_SPEED, BODY_RATE = "termination: tilt", "termination: joint speed", "termination: body rate"


def termination(state: RobotState, config: RunnerConfig) -> str | None:
    """The first client-side termination `state` meets (see the module), or None."""
    if tilt(state.imu_quat) > config.max_tilt_rad:
        return TILT
    if float(np.max(np.abs(state.dq))) > config.max_joint_velocity_radps:
        return JOINT_SPEED
    if float(np.linalg.norm(state.imu_gyro)) > config.max_body_rate_radps:
        return BODY_RATE
    return None
