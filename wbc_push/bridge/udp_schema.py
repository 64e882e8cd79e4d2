"""Our joint-stream wire format over UDP, version 1 (`docs/stream.md` is its reference).

Every packet is little-endian: a 32-byte header, a payload of float64s, a CRC-32 trailer.

    header   magic "WBCS" (4 bytes) | version u16 = 1 | kind u8 (1 state, 2 command) | flags u8 = 0 |
             robot id u32 | session u32 | sequence u32 | stamp f64 | joint count u16 | reserved u16 = 0
    state    t f64 | imu quaternion 4 f64 (w, x, y, z) | gyro 3 f64 | accelerometer 3 f64 |
             q n f64 | dq n f64 | tau n f64                                       (8 (11 + 3n) bytes)
    command  answers i32 (the sequence of the state it was computed from, -1: none) | command flags u32
             (bit 0: the controller's safe command) | q, dq, tau, kp, kd n f64 each  (8 + 40 n bytes)
    trailer  CRC-32 (zlib's, CRC-32/ISO-HDLC: reflected 0x04C11DB7, init and final xor 0xFFFFFFFF) of every
             byte before it, u32

`robot id` is `robot_id(robot)`: the CRC-32 of the robot's name and joint names, so a packet from another
robot, or from the same robot with other joints, is told apart. `session` is a random number the sender
draws at start; `sequence` counts its packets from 0 (modulo 2³²). `stamp` is the sender's monotonic clock.

A decoder accepts a packet only when every rule holds (length exactly header + payload + 4, magic, version,
kind, flags and reserved zero, robot id, joint count, CRC, every float finite); otherwise it raises
`PacketError` with the rule broken as `reason`, and nothing of the packet is used. `SequenceFilter` then
drops a packet of the current session whose sequence is not ahead of the last accepted one (out of order or
repeated); a packet of another session starts a new count (the sender restarted).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

from wbc_push.robot import RobotSpec
from wbc_push.types import JointCommand, RobotState

MAGIC = b"WBCS"
VERSION = 1
KIND_STATE, KIND_COMMAND = 1, 2
HEADER = struct.Struct("<4sHBBIIIdHH")
TRAILER = struct.Struct("<I")
COMMAND_HEAD = struct.Struct("<iI")
SAFE_FLAG = 1
MAX_JOINTS = 256      # a joint count beyond this is not a robot (and keeps a packet within one datagram)

# The reasons a packet is dropped (`PacketError.reason`, `LinkStats.dropped`).
SHORT, LENGTH, MAGIC_BAD, VERSION_BAD, KIND_BAD, FLAGS_BAD = "short", "length", "magic", "version", "kind", "flags"
ROBOT_BAD, JOINTS_BAD, CRC_BAD, NOT_FINITE, OUT_OF_ORDER = "robot", "joint count", "crc", "not finite", "out of order"
REASONS = (SHORT, LENGTH, MAGIC_BAD, VERSION_BAD, KIND_BAD, FLAGS_BAD, ROBOT_BAD, JOINTS_BAD, CRC_BAD, NOT_FINITE,
           OUT_OF_ORDER)


class PacketError(ValueError):
    """A packet that breaks a rule of the schema: `reason` is one of `REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


@dataclass(frozen=True)
class Header:
    kind: int
    robot_id: int
    session: int
    sequence: int
    stamp: float
    joints: int


def robot_id(robot: RobotSpec) -> int:
    """The CRC-32 of the robot's name and its joint names, in order, joined by newlines (UTF-8)."""
    return zlib.crc32("\n".join((robot.name, *robot.joint_names)).encode())


def state_size(n: int) -> int:
    return HEADER.size + 8 * (11 + 3 * n) + TRAILER.size


def command_size(n: int) -> int:
    return HEADER.size + COMMAND_HEAD.size + 8 * 5 * n + TRAILER.size


def _seal(body: bytes) -> bytes:
    return body + TRAILER.pack(zlib.crc32(body))


def encode_state(state: RobotState, robot: int, session: int, sequence: int, stamp: float) -> bytes:
    """One state packet (see the module); `robot` is `robot_id(...)`."""
    n = len(state.q)
    head = HEADER.pack(MAGIC, VERSION, KIND_STATE, 0, robot, session, sequence & 0xFFFFFFFF, stamp, n, 0)
    payload = np.concatenate(([state.t], state.imu_quat, state.imu_gyro, state.imu_acc, state.q, state.dq,
                              state.tau)).astype("<f8")
    return _seal(head + payload.tobytes())


def encode_command(command: JointCommand, robot: int, session: int, sequence: int, stamp: float,
                   answers: int = -1) -> bytes:
    """One command packet (see the module)."""
    n = len(command.q)
    head = HEADER.pack(MAGIC, VERSION, KIND_COMMAND, 0, robot, session, sequence & 0xFFFFFFFF, stamp, n, 0)
    flags = SAFE_FLAG if command.safe_fallback else 0
    payload = np.concatenate((command.q, command.dq, command.tau, command.kp, command.kd)).astype("<f8")
    return _seal(head + COMMAND_HEAD.pack(max(-1, min(answers, 2**31 - 1)), flags) + payload.tobytes())


def _header(data: bytes, kind: int, robot: int, joints: int, size: int) -> Header:
    """The header of `data`, every rule of the header, the length and the CRC checked."""
    if len(data) < HEADER.size + TRAILER.size:
        raise PacketError(SHORT, f"{len(data)} bytes")
    magic, version, got_kind, flags, got_robot, session, sequence, stamp, n, reserved = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(MAGIC_BAD, repr(magic))
    if version != VERSION:
        raise PacketError(VERSION_BAD, str(version))
    if got_kind != kind:
        raise PacketError(KIND_BAD, str(got_kind))
    if flags or reserved:
        raise PacketError(FLAGS_BAD, f"{flags}, {reserved}")
    if got_robot != robot:
        raise PacketError(ROBOT_BAD, f"{got_robot:#010x}, expected {robot:#010x}")
    if n != joints:
        raise PacketError(JOINTS_BAD, f"{n}, expected {joints}")
    if len(data) != size:
        raise PacketError(LENGTH, f"{len(data)} bytes, expected {size}")
    (crc,) = TRAILER.unpack_from(data, size - TRAILER.size)
    if crc != zlib.crc32(memoryview(data)[: size - TRAILER.size]):
        raise PacketError(CRC_BAD)
    return Header(kind, robot, session, sequence, stamp, n)


def _floats(data: bytes, offset: int, count: int) -> np.ndarray:
    values = np.frombuffer(data, dtype="<f8", count=count, offset=offset).astype(float)
    if not np.isfinite(values).all():
        raise PacketError(NOT_FINITE, f"{int(np.count_nonzero(~np.isfinite(values)))} of {count}")
    return values


def decode_state(data: bytes, robot: int, joints: int) -> tuple[Header, RobotState]:
    """A state packet's header and state, or `PacketError` (see the module)."""
    header = _header(data, KIND_STATE, robot, joints, state_size(joints))
    v = _floats(data, HEADER.size, 11 + 3 * joints)
    n = joints
    state = RobotState(float(v[0]), v[11: 11 + n], v[11 + n: 11 + 2 * n], v[11 + 2 * n: 11 + 3 * n],
                       v[1:5], v[5:8], v[8:11])
    if not np.isfinite(header.stamp):
        raise PacketError(NOT_FINITE, "stamp")
    return header, state


def decode_command(data: bytes, robot: int, joints: int) -> tuple[Header, int, JointCommand]:
    """A command packet's header, the sequence it answers and the command, or `PacketError`."""
    header = _header(data, KIND_COMMAND, robot, joints, command_size(joints))
    answers, flags = COMMAND_HEAD.unpack_from(data, HEADER.size)
    if flags & ~SAFE_FLAG:
        raise PacketError(FLAGS_BAD, f"command flags {flags}")
    if not np.isfinite(header.stamp):
        raise PacketError(NOT_FINITE, "stamp")
    v = _floats(data, HEADER.size + COMMAND_HEAD.size, 5 * joints)
    q, dq, tau, kp, kd = (v[i * joints: (i + 1) * joints] for i in range(5))
    return header, answers, JointCommand(q, dq, tau, kp, kd, safe_fallback=bool(flags & SAFE_FLAG))


class SequenceFilter:
    """Accepts packets whose sequence moves forward within a session (see the module)."""

    def __init__(self) -> None:
        self.session: int | None = None
        self.last = 0
        self.sessions = 0          # sessions seen (a restarted sender adds one)

    def accept(self, header: Header) -> bool:
        if header.session != self.session:
            self.session, self.last = header.session, header.sequence
            self.sessions += 1
            return True
        ahead = (header.sequence - self.last) & 0xFFFFFFFF
        if ahead == 0 or ahead >= 2**31:       # repeated, or behind (modulo 2^32)
            return False
        self.last = header.sequence
        return True
