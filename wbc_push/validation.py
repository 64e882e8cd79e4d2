"""The controller's door: every sample checked before a stage sees it.

`checked_state` takes whatever came in as a `RobotState` and gives back one whose arrays are float arrays
(array-likes converted once) of the robot file's shapes: `q`, `dq`, `tau` of `n_joints` entries, `imu_quat`
4 (w, x, y, z), `imu_gyro` 3, `imu_acc` 3, `foot_wrenches` (n_feet, 6) or None; every number finite; the IMU
quaternion's norm within `stream.quaternion_norm_tolerance` of 1. `StreamClock` checks the time stamps: a
sample less than `stream.min_step_periods` control periods after the last accepted one (or at or before it)
is rejected; one more than `stream.max_gap_s` after it, or that far before it (a clock that restarted), is a
stream interruption: it becomes the new time base, and the next sample it accepts tells the controller to
start its stages afresh.

A rejection raises `RejectedSampleError`: its `kind` (invalid, stale, interruption) picks the controller's counter,
its `reason` is one of `REASONS` (a fixed set: the keys of `ControllerStats.failure_reasons` stay few), and
its `detail` says what came in, for the log.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numba import njit

from wbc_push.robot import RobotSpec
from wbc_push.taskfile import StreamConfig
from wbc_push.types import RobotState

INVALID, STALE, INTERRUPTION = "invalid", "stale", "interruption"

ARRAY_FIELDS = ("q", "dq", "tau", "imu_quat", "imu_gyro", "imu_acc", "foot_wrenches")

NOT_A_STATE = "not a RobotState"
T_NOT_REAL = "t: not a real number"
T_NOT_FINITE = "t: not finite"
QUATERNION_NORM = "imu_quat: norm too far from 1"
TIME_WENT_BACK = "stale: time went back"
TIME_STILL = "stale: time did not advance"
TIME_STEP_SHORT = "stale: time step shorter than stream.min_step_periods"
GAP = "stream interruption: gap longer than stream.max_gap_s"
CLOCK_BACK = "stream interruption: time went back by more than stream.max_gap_s"


def _field_reasons(name: str) -> tuple[str, str, str]:
    """The rejections of one array field: not numbers, wrong shape, not finite."""
    return f"{name}: not an array of real numbers", f"{name}: wrong shape", f"{name}: not finite"


REASONS: dict[str, str] = {
    NOT_A_STATE: INVALID, T_NOT_REAL: INVALID, T_NOT_FINITE: INVALID, QUATERNION_NORM: INVALID,
    **{reason: INVALID for name in ARRAY_FIELDS for reason in _field_reasons(name)},
    TIME_WENT_BACK: STALE, TIME_STILL: STALE, TIME_STEP_SHORT: STALE,
    GAP: INTERRUPTION, CLOCK_BACK: INTERRUPTION,
}
"""Every reason a sample is rejected for, with its kind."""

_REAL_KINDS = frozenset("iuf")   # signed and unsigned integers, floats (not bool, complex, strings, objects)


class RejectedSampleError(ValueError):
    """A sample the controller does not use: `kind` and `reason` (see `REASONS`), `detail` for the log."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason, self.kind, self.detail = reason, REASONS[reason], detail
        super().__init__(f"{reason} ({detail})" if detail else reason)


def _real_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """`value` as a new float array of `shape`, every entry finite; else `RejectedSampleError`."""
    not_real, wrong_shape, not_finite = _field_reasons(name)
    try:
        raw = np.asarray(value)
    except Exception as exc:  # ragged lists, objects whose __array__ raises: not an array of numbers either way
        raise RejectedSampleError(not_real, f"{type(value).__name__}: {type(exc).__name__}") from None
    if raw.dtype.kind not in _REAL_KINDS:
        raise RejectedSampleError(not_real, f"{type(value).__name__} of dtype {raw.dtype}")
    if raw.shape != shape:
        raise RejectedSampleError(wrong_shape, f"shape {raw.shape}, expected {shape}")
    with np.errstate(over="ignore"):     # a long double beyond float range becomes inf, and is rejected next
        arr = np.array(raw, dtype=float)
    if not np.isfinite(arr).all():
        raise RejectedSampleError(not_finite, f"{int(np.count_nonzero(~np.isfinite(arr)))} of {arr.size} entries")
    return arr


def _time(value: object) -> float:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise RejectedSampleError(T_NOT_REAL, type(value).__name__)
    try:
        t = float(value)
    except (OverflowError, ValueError, TypeError):
        raise RejectedSampleError(T_NOT_REAL, type(value).__name__) from None
    if not math.isfinite(t):
        raise RejectedSampleError(T_NOT_FINITE, repr(t))
    return t


@njit(cache=True)
def _finite_quaternion_norm(q: np.ndarray, dq: np.ndarray, tau: np.ndarray, quat: np.ndarray, gyro: np.ndarray,
                            acc: np.ndarray) -> float:
    """The quaternion's norm when every entry of the six arrays is finite, else NaN."""
    total = 0.0
    for arr in (q, dq, tau, quat, gyro, acc):
        for x in arr:
            total += 0.0 * x          # NaN for any NaN or infinity
    return math.sqrt(quat[0] ** 2 + quat[1] ** 2 + quat[2] ** 2 + quat[3] ** 2) + total


def _float_vector(value: object, size: int) -> bool:
    return type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,)


def checked_state(state: object, robot: RobotSpec, stream: StreamConfig) -> RobotState:
    """`state` with float arrays of the robot file's shapes, every number finite and the IMU quaternion's norm
    plausible (see the module docstring); anything else raises `RejectedSampleError`. The time is not compared
    with earlier samples here (`StreamClock`).

    A sample of float64 arrays of the right shapes, without foot wrenches, is checked in one pass (copies, one
    compiled test for finiteness and the quaternion's norm); anything else, or anything that pass finds wrong,
    goes through the checks field by field, which give the reason."""
    n = robot.n_joints
    if (type(state) is RobotState and type(state.t) is float and math.isfinite(state.t)
            and state.foot_wrenches is None and _float_vector(state.q, n) and _float_vector(state.dq, n)
            and _float_vector(state.tau, n) and _float_vector(state.imu_quat, 4)
            and _float_vector(state.imu_gyro, 3) and _float_vector(state.imu_acc, 3)):
        q, dq, tau = state.q.copy(), state.dq.copy(), state.tau.copy()
        quat, gyro, acc = state.imu_quat.copy(), state.imu_gyro.copy(), state.imu_acc.copy()
        if abs(_finite_quaternion_norm(q, dq, tau, quat, gyro, acc) - 1.0) <= stream.quaternion_norm_tolerance:
            return RobotState(state.t, q, dq, tau, quat, gyro, acc, None)
    return _checked_by_field(state, robot, stream)


def _checked_by_field(state: object, robot: RobotSpec, stream: StreamConfig) -> RobotState:
    if not isinstance(state, RobotState):
        raise RejectedSampleError(NOT_A_STATE, type(state).__name__)
    n = robot.n_joints
    t = _time(state.t)
    q = _real_array("q", state.q, (n,))
    dq = _real_array("dq", state.dq, (n,))
    tau = _real_array("tau", state.tau, (n,))
    quat = _real_array("imu_quat", state.imu_quat, (4,))
    gyro = _real_array("imu_gyro", state.imu_gyro, (3,))
    acc = _real_array("imu_acc", state.imu_acc, (3,))
    wrenches = None
    if state.foot_wrenches is not None:
        wrenches = _real_array("foot_wrenches", state.foot_wrenches, (len(robot.feet), 6))
    with np.errstate(over="ignore"):
        norm = float(np.linalg.norm(quat))
    if not abs(norm - 1.0) <= stream.quaternion_norm_tolerance:
        raise RejectedSampleError(QUATERNION_NORM, f"norm {norm:.6g}")
    return RobotState(t, q, dq, tau, quat, gyro, acc, wrenches)


class StreamClock:
    """The time base of the sample stream (see the module docstring): `advance(t)` accepts a sample's time or
    raises `RejectedSampleError`; it returns True for the first sample accepted after an interruption."""

    def __init__(self, stream: StreamConfig, control_period: float) -> None:
        self.max_gap = stream.max_gap
        self.min_step = stream.min_step_periods * control_period
        self.reset()

    def reset(self) -> None:
        self.last_t: float | None = None    # the last accepted sample's time, or the last interruption's
        self.interrupted = False

    def advance(self, t: float) -> bool:
        last = self.last_t
        if last is not None:
            dt = t - last
            if not -self.max_gap <= dt <= self.max_gap:
                self.last_t, self.interrupted = t, True
                raise RejectedSampleError(GAP if dt > 0 else CLOCK_BACK, f"t = {t:.6g} s, {dt:+.6g} s from the last")
            if dt < 0.0:
                raise RejectedSampleError(TIME_WENT_BACK, f"t = {t:.6g} s, {dt:+.6g} s from the last")
            if dt == 0.0:
                raise RejectedSampleError(TIME_STILL, f"t = {t:.6g} s")
            if dt < self.min_step:
                raise RejectedSampleError(TIME_STEP_SHORT, f"t = {t:.6g} s, {dt:+.6g} s from the last")
        self.last_t = t
        restart, self.interrupted = self.interrupted, False
        return restart
