"""Between our types and Unitree's `unitree_hg` messages: pure functions, each way, with the CRC.

State (`LowState_` -> `RobotState`): IMU quaternion (w, x, y, z), gyroscope, accelerometer; per joint of the
robot file, the motor slot `unitree.motor_index[i]`'s q, dq, tau_est. `LowState_` has no time stamp: the time
is `tick · unitree.tick_period_s` (the robot's own counter). A message whose CRC is wrong, or with a number that
is not finite, is rejected (`UnitreeMessageError`), never decoded into a state.

Command (`JointCommand` -> `LowCmd_`): `mode_pr` from the robot file, `mode_machine` echoed from the last
`LowState_`, each used slot's mode = `unitree.motor_mode` (1, enable) with q, dq, tau, kp, kd; unused slots mode
0 and zeros. `reserve[0]` carries the tick of the state the command answers (our convention, for the latency
figure; 0xFFFFFFFF: none); the CRC last. Floats are float32 on the wire.
"""

from __future__ import annotations

import math

import numpy as np

from wbc_push.bridge.unitree_crc import message_crc
from wbc_push.bridge.unitree_hg import MOTORS, IMUState_, LowCmd_, LowState_, MotorCmd_, MotorState_, pack
from wbc_push.robot import RobotSpec, UnitreeSpec
from wbc_push.types import JointCommand, RobotState

NO_ANSWER = 0xFFFFFFFF
CRC_BAD, NOT_FINITE, MODE_MACHINE = "crc", "not finite", "mode_machine"


class UnitreeMessageError(ValueError):
    """A message that is not used: `reason` is "crc", "not finite" or "mode_machine"."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


def spec_of(robot: RobotSpec) -> UnitreeSpec:
    if robot.unitree is None:
        raise ValueError(f"{robot.path}: the DDS transport needs a [unitree] table in the robot file")
    return robot.unitree


def seal(message: LowCmd_ | LowState_) -> LowCmd_ | LowState_:
    """Set the message's crc field (in place) and return it."""
    message.crc = message_crc(pack(message))
    return message


def crc_ok(message: LowCmd_ | LowState_, cls: type) -> bool:
    """Whether the message's crc field is the CRC of its fields packed as `cls`."""
    return message_crc(pack(message, cls)) == message.crc


def _rpy(quat: np.ndarray) -> list[float]:
    w, x, y, z = (float(v) for v in quat)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [roll, pitch, yaw]


def lowstate(state: RobotState, unitree: UnitreeSpec, tick: int, mode_machine: int) -> LowState_:
    """A sealed `LowState_` of `state` (what a robot publishes)."""
    slots = {slot: i for i, slot in enumerate(unitree.motor_index)}
    motors = []
    for slot in range(MOTORS):
        i = slots.get(slot)
        if i is None:
            motors.append(MotorState_(0, 0.0, 0.0, 0.0, 0.0, [0, 0], 0.0, [0, 0], 0, [0, 0, 0, 0]))
        else:
            motors.append(MotorState_(unitree.motor_mode, float(state.q[i]), float(state.dq[i]), 0.0,
                                      float(state.tau[i]), [0, 0], 0.0, [0, 0], 0, [0, 0, 0, 0]))
    imu = IMUState_([float(v) for v in state.imu_quat], [float(v) for v in state.imu_gyro],
                    [float(v) for v in state.imu_acc], _rpy(state.imu_quat), 0)
    message = LowState_([0, 0], unitree.mode_pr, mode_machine, tick & 0xFFFFFFFF, imu, motors, bytes(40),
                        [0, 0, 0, 0], 0)
    return seal(message)  # type: ignore[return-value]


def _finite(values: list[float], what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if not np.isfinite(arr).all():
        raise UnitreeMessageError(NOT_FINITE, what)
    return arr


def state_from_lowstate(message: LowState_, unitree: UnitreeSpec) -> RobotState:
    """The `RobotState` in a `LowState_` (see the module), or `UnitreeMessageError`."""
    if not crc_ok(message, LowState_):
        raise UnitreeMessageError(CRC_BAD, f"{message.crc:#010x}")
    index = unitree.motor_index
    motors = message.motor_state
    q = _finite([motors[s].q for s in index], "q")
    dq = _finite([motors[s].dq for s in index], "dq")
    tau = _finite([motors[s].tau_est for s in index], "tau_est")
    imu = message.imu_state
    quat = _finite(imu.quaternion, "imu quaternion")
    gyro = _finite(imu.gyroscope, "gyroscope")
    acc = _finite(imu.accelerometer, "accelerometer")
    return RobotState(message.tick * unitree.tick_period, q, dq, tau, quat, gyro, acc)


def lowcmd(command: JointCommand, unitree: UnitreeSpec, mode_machine: int, answers: int = -1) -> LowCmd_:
    """A sealed `LowCmd_` of `command` (what the controller writes)."""
    slots = {slot: i for i, slot in enumerate(unitree.motor_index)}
    motors = []
    for slot in range(MOTORS):
        i = slots.get(slot)
        if i is None:
            motors.append(MotorCmd_(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0))
        else:
            motors.append(MotorCmd_(unitree.motor_mode, float(command.q[i]), float(command.dq[i]),
                                    float(command.tau[i]), float(command.kp[i]), float(command.kd[i]), 0))
    answered = NO_ANSWER if answers < 0 else answers & 0xFFFFFFFF
    message = LowCmd_(unitree.mode_pr, mode_machine & 0xFF, motors, [answered, 0, 0, 0], 0)
    return seal(message)  # type: ignore[return-value]


def command_from_lowcmd(message: LowCmd_, unitree: UnitreeSpec, mode_machine: int | None = None
                        ) -> tuple[JointCommand, int]:
    """The `JointCommand` in a `LowCmd_` and the tick it answers (-1: none), or `UnitreeMessageError`; a motor
    whose mode is not `motor_mode` gets no torque (kp = kd = tau = 0). With `mode_machine` given, a command
    that does not echo it is rejected."""
    if not crc_ok(message, LowCmd_):
        raise UnitreeMessageError(CRC_BAD, f"{message.crc:#010x}")
    if mode_machine is not None and message.mode_machine != mode_machine:
        raise UnitreeMessageError(MODE_MACHINE, f"{message.mode_machine}, expected {mode_machine}")
    motors = [message.motor_cmd[s] for s in unitree.motor_index]
    enabled = np.array([m.mode == unitree.motor_mode for m in motors])
    fields = [_finite([getattr(m, name) for m in motors], name) for name in ("q", "dq", "tau", "kp", "kd")]
    q, dq, tau, kp, kd = fields
    tau, kp, kd = (np.where(enabled, v, 0.0) for v in (tau, kp, kd))
    answers = message.reserve[0]
    return JointCommand(q, dq, tau, kp, kd), (-1 if answers == NO_ANSWER else int(answers))
