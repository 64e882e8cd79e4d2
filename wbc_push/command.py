"""The last line before the motors: every command finite and inside the robot file's limits."""

from __future__ import annotations

import numpy as np
from numba import njit

from wbc_push.robot import RobotSpec
from wbc_push.types import JointCommand


@njit(cache=True)
def _clipped(q: np.ndarray, dq: np.ndarray, tau: np.ndarray, q_min: np.ndarray, q_max: np.ndarray,
             v_max: np.ndarray, tau_max: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """min(max(q, q_min), q_max), likewise dq within ±v_max and τ within ±τ_max; and whether all were finite."""
    n = q.shape[0]
    q_out, dq_out, tau_out = np.empty(n), np.empty(n), np.empty(n)
    total = 0.0
    for j in range(n):
        total += q[j] + dq[j] + tau[j]
        q_out[j] = min(max(q[j], q_min[j]), q_max[j])
        dq_out[j] = min(max(dq[j], -v_max[j]), v_max[j])
        tau_out[j] = min(max(tau[j], -tau_max[j]), tau_max[j])
    return q_out, dq_out, tau_out, np.isfinite(total)


@njit(cache=True)
def _integrated(q: np.ndarray, dq: np.ndarray, a: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """q + q̇ T + ½ a T², q̇ + a T."""
    n = q.shape[0]
    q_out, dq_out = np.empty(n), np.empty(n)
    for j in range(n):
        q_out[j] = q[j] + dq[j] * period + 0.5 * a[j] * period * period
        dq_out[j] = dq[j] + a[j] * period
    return q_out, dq_out


def clip_command(robot: RobotSpec, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, safe: bool) -> JointCommand:
    """A `JointCommand` with every field finite and inside the joint, velocity and effort limits, with the
    robot file's kp, kd. A non-finite entry (never expected here) becomes the nominal posture, zero velocity,
    zero torque, and the command is marked safe."""
    q, dq, tau = (np.asarray(x, dtype=float) for x in (q, dq, tau))
    clipped_q, clipped_dq, clipped_tau, finite = _clipped(q, dq, tau, robot.q_min, robot.q_max, robot.v_max,
                                                          robot.tau_max)
    if not finite:
        clipped_q, clipped_dq, clipped_tau, _ = _clipped(
            np.where(np.isfinite(q), q, robot.q_standing), np.where(np.isfinite(dq), dq, 0.0),
            np.where(np.isfinite(tau), tau, 0.0), robot.q_min, robot.q_max, robot.v_max, robot.tau_max)
        safe = True
    return JointCommand(clipped_q, clipped_dq, clipped_tau, robot.kp, robot.kd, safe_fallback=safe)


def integrate_command(robot: RobotSpec, q: np.ndarray, dq: np.ndarray, acceleration: np.ndarray,
                      tau: np.ndarray, period: float) -> JointCommand:
    """The QP's answer as a command: q, dq advanced by the joint accelerations a over one control period,
    q + dq T + ½ a T², dq + a T; τ as solved; clipped to the limits."""
    return clip_command(robot, *_integrated(q, dq, acceleration, period), tau, safe=False)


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
