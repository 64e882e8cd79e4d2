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


def _usable(values: object, n: int) -> np.ndarray | None:
    """`values` as a float array of n finite entries, or None when it is not one."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None
    return arr if arr.shape == (n,) and bool(np.isfinite(arr).all()) else None


def hold_command(robot: RobotSpec, q: object, tau: object) -> JointCommand:
    """The safe command: hold the posture `q` with the joint PD at zero velocity, with the feed-forward torque
    `tau`. It has the robot file's shapes and limits whatever `q` and `tau` are: a `q` that is not n_joints
    finite numbers is replaced by the nominal posture, such a `tau` by zero torque."""
    n = robot.n_joints
    held = _usable(q, n)
    torque = _usable(tau, n)
    return clip_command(robot, robot.q_standing if held is None else held, np.zeros(n),
                        np.zeros(n) if torque is None else torque, safe=True)
