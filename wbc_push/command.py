"""The last line before the motors: every command finite and inside the robot file's limits."""

from __future__ import annotations

import math

import numpy as np

from wbc_push.robot import RobotSpec
from wbc_push.types import JointCommand


def clip_command(robot: RobotSpec, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, safe: bool) -> JointCommand:
    """A `JointCommand` with every field finite and inside the joint, velocity and effort limits, with the
    robot file's kp, kd. A non-finite entry (never expected here) becomes the nominal posture, zero velocity,
    zero torque, and the command is marked safe."""
    if not math.isfinite(q.sum() + dq.sum() + tau.sum()):
        q = np.where(np.isfinite(q), q, robot.q_standing)
        dq = np.where(np.isfinite(dq), dq, 0.0)
        tau = np.where(np.isfinite(tau), tau, 0.0)
        safe = True
    return JointCommand(np.minimum(np.maximum(q, robot.q_min), robot.q_max),
                        np.minimum(np.maximum(dq, -robot.v_max), robot.v_max),
                        np.minimum(np.maximum(tau, -robot.tau_max), robot.tau_max), robot.kp, robot.kd,
                        safe_fallback=safe)


def integrate_command(robot: RobotSpec, q: np.ndarray, dq: np.ndarray, acceleration: np.ndarray,
                      tau: np.ndarray, period: float) -> JointCommand:
    """The QP's answer as a command: q, dq advanced by the joint accelerations a over one control period,
    q + dq T + ½ a T², dq + a T; τ as solved; clipped to the limits."""
    return clip_command(robot, q + dq * period + 0.5 * acceleration * period * period, dq + acceleration * period,
                        tau, safe=False)


def hold_command(robot: RobotSpec, q: np.ndarray, tau: np.ndarray) -> JointCommand:
    """The safe command: hold the measured posture `q` (the nominal one where `q` is not finite) with the
    joint PD at zero velocity, with the feed-forward torque `tau`."""
    q = q if np.all(np.isfinite(q)) else robot.q_standing
    return clip_command(robot, q, np.zeros(robot.n_joints), tau, safe=True)
