"""Unitree's unitree_hg messages: packed layout against an independent `struct` layout, the CRC against its
check value and a bitwise reference, our fast (de)serialisation against cyclonedds's own, the mapping to and
from our types, and the two DDS endpoints talking over real Cyclone DDS on `lo`."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("cyclonedds")

from wbc_push import load_robot
from wbc_push.bridge import unitree_crc as crc
from wbc_push.bridge import unitree_map as um
from wbc_push.bridge.unitree_hg import (
    MOTORS,
    LowCmd_,
    LowState_,
    c_layout,
    flat_values,
    pack,
    unpack,
    unpack_values,
)
from wbc_push.command import hold_command
from wbc_push.types import RobotState

# Written from Unitree's unitree_hg IDL (its field order, natural alignment), not from our layout code.
LOWCMD = "<2B2x" + "B3x5fI" * 35 + "5I"
LOWSTATE = "<2I2B2xI" + "13fh2x" + "B3x4f2hf7I" * 35 + "40B5I"
FAST = settings(max_examples=80, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


def at(fmt: str) -> int:
    """The offset right after `fmt` (a prefix of an independent format), as `struct` lays it out."""
    return struct.calcsize(fmt)


def independent_offsets() -> dict[str, int]:
    cmd_motor = "B3x5fI"
    state_motor = "B3x4f2hf7I"
    out = {"LowCmd_.mode_machine": at("<B"), "LowCmd_.motor_cmd[0].mode": at("<2B2x"),
           "LowCmd_.crc": at("<2B2x" + cmd_motor * 35 + "4I"), "LowCmd_.reserve": at("<2B2x" + cmd_motor * 35),
           "LowState_.mode_pr": at("<2I"), "LowState_.tick": at("<2I2B2x"),
           "LowState_.imu_state.temperature": at("<2I2B2xI13f"), "LowState_.motor_state[0].mode": at("<2I2B2xI13fh2x"),
           "LowState_.wireless_remote": at("<2I2B2xI13fh2x" + state_motor * 35),
           "LowState_.crc": at("<2I2B2xI13fh2x" + state_motor * 35 + "40B4I")}
    for i in (0, 1, 17, 34):
        base = "<2B2x" + cmd_motor * i
        for name, fmt in (("mode", ""), ("q", "B3x"), ("dq", "B3xf"), ("tau", "B3x2f"), ("kp", "B3x3f"),
                          ("kd", "B3x4f"), ("reserve", "B3x5f")):
            out[f"LowCmd_.motor_cmd[{i}].{name}"] = at(base + fmt)
        base = "<2I2B2xI13fh2x" + state_motor * i
        for name, fmt in (("q", "B3x"), ("tau_est", "B3x3f"), ("temperature", "B3x4f"), ("vol", "B3x4f2h"),
                          ("sensor", "B3x4f2hf"), ("motorstate", "B3x4f2hf2I"), ("reserve", "B3x4f2hf3I")):
            out[f"LowState_.motor_state[{i}].{name}"] = at(base + fmt)
    return out


def test_packed_sizes_and_offsets_match_an_independent_struct_layout():
    assert c_layout(LowCmd_).size == struct.calcsize(LOWCMD) == 1004
    assert c_layout(LowState_).size == struct.calcsize(LOWSTATE) == 2092
    layouts = {"LowCmd_": c_layout(LowCmd_), "LowState_": c_layout(LowState_)}
    for key, offset in independent_offsets().items():
        cls, _, path = key.partition(".")
        assert layouts[cls].offsets[path] == offset, key


def random_message(cls, seed: int):
    """A message of any field values (floats finite), from random packed bytes."""
    rng = np.random.default_rng(seed)
    values = list(unpack_values(cls, rng.bytes(c_layout(cls).size)))
    values = [0.5 if isinstance(v, float) and not math.isfinite(v) else v for v in values]
    return unpack(cls, struct.pack(c_layout(cls).format, *values)), values


@FAST
@given(st.integers(0, 2**32 - 1), st.sampled_from([LowCmd_, LowState_]))
def test_pack_is_the_independent_layout_and_fast_paths_agree_with_cyclonedds(seed, cls):
    message, values = random_message(cls, seed)
    independent = LOWCMD if cls is LowCmd_ else LOWSTATE
    assert pack(message) == struct.pack(independent, *values)
    assert flat_values(message) == values
    ours = message.serialize()
    assert ours == cls.__idl__.serialize(message, use_version_2=False)       # cyclonedds's own XCDR1 bytes
    assert cls.deserialize(ours) == cls.__idl__.deserialize(ours) == message


def test_crc_check_value_and_bitwise_reference():
    assert crc.crc32_mpeg2(b"123456789") == crc.CHECK_MPEG2 == 0x0376E6E7
    assert crc.crc32_mpeg2_bitwise(b"123456789") == 0x0376E6E7


@FAST
@given(st.integers(0, 2**32 - 1), st.sampled_from([LowCmd_, LowState_]))
def test_table_crc_matches_the_bitwise_reference(seed, cls):
    packed = pack(random_message(cls, seed)[0])
    value = crc.message_crc(packed)
    assert value == crc.message_crc_words(packed) == crc.message_crc_bitwise(packed)
    assert value == crc.crc32_mpeg2_bitwise(crc.word_bytes(packed))    # CRC-32/MPEG-2 of the big-endian words


@pytest.fixture(scope="module")
def robot():
    return load_robot("g1")


def a_state(robot, t: float = 1.234) -> RobotState:
    n = robot.n_joints
    return RobotState(t, robot.q_standing.copy(), np.linspace(-1, 1, n), np.linspace(-5, 5, n),
                      np.array([0.99, 0.01, -0.02, 0.1]) / np.linalg.norm([0.99, 0.01, -0.02, 0.1]),
                      np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.1, 9.8]))


def f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).astype(float)


def test_state_and_command_mapping(robot):
    u = robot.unitree
    state = a_state(robot)
    message = um.lowstate(state, u, tick=1234, mode_machine=5)
    wire = LowState_.deserialize(message.serialize())              # what a reader gets: float32 on the wire
    got = um.state_from_lowstate(wire, u)
    assert got.t == pytest.approx(1.234)
    for name in ("q", "dq", "tau", "imu_quat", "imu_gyro", "imu_acc"):
        np.testing.assert_array_equal(getattr(got, name), f32(getattr(state, name)))
    assert wire.mode_pr == 0 and wire.mode_machine == 5 and wire.motor_state[28].mode == 1
    wire.motor_state[3].q += 1e-3                                   # any change breaks the CRC
    with pytest.raises(um.UnitreeMessageError, match="crc"):
        um.state_from_lowstate(wire, u)
    wire.motor_state[3].q = float("nan")
    um.seal(wire)
    with pytest.raises(um.UnitreeMessageError, match="not finite"):
        um.state_from_lowstate(wire, u)

    command = hold_command(robot, robot.q_standing, np.ones(robot.n_joints))
    cmd = LowCmd_.deserialize(um.lowcmd(command, u, mode_machine=5, answers=1234).serialize())
    assert cmd.mode_pr == u.mode_pr == 0 and cmd.mode_machine == 5 and cmd.reserve[0] == 1234
    assert [m.mode for m in cmd.motor_cmd] == [1] * 29 + [0] * (MOTORS - 29)
    back, answers = um.command_from_lowcmd(cmd, u, mode_machine=5)
    assert answers == 1234
    for name in ("q", "dq", "tau", "kp", "kd"):
        np.testing.assert_array_equal(getattr(back, name), f32(getattr(command, name)))
    with pytest.raises(um.UnitreeMessageError, match="mode_machine"):
        um.command_from_lowcmd(cmd, u, mode_machine=6)
    cmd.motor_cmd[0].mode = 0                                       # a disabled motor gets no torque
    back, _ = um.command_from_lowcmd(um.seal(cmd), u, mode_machine=5)
    assert back.kp[0] == back.kd[0] == back.tau[0] == 0.0 and back.kp[1] > 0


def test_dds_endpoints_over_cyclone_on_lo(robot):
    from wbc_push.bridge.dds import DdsControllerLink, DdsRobotLink

    controller, robot_side = DdsControllerLink(robot, domain=37, interface="lo"), DdsRobotLink(robot, 37, "lo")
    try:
        command = hold_command(robot, robot.q_standing, np.zeros(robot.n_joints))
        controller.send(command, 1)                     # no LowState_ yet: nothing to echo, nothing sent
        assert controller.stats.sent == 0 and controller.stats.send_errors == 1
        sample = None
        for k in range(300):                             # discovery takes a moment
            robot_side.publish(a_state(robot, 0.002 * (k + 1)))
            time.sleep(0.005)
            sample = controller.receive() or sample
            if sample is not None:
                break
        assert sample is not None and controller.mode_machine == robot.unitree.simulated_mode_machine
        assert sample.sequence == round(sample.state.t / robot.unitree.tick_period)
        got = None
        for _ in range(200):
            controller.send(command, sample.sequence)
            time.sleep(0.005)
            got = robot_side.receive() or got
            if got is not None:
                break
        assert got is not None and got.answers == sample.sequence
        np.testing.assert_array_equal(got.command.kp, f32(command.kp))
        assert robot_side.stats.dropped == {} and controller.stats.dropped == {}
    finally:
        controller.close()
        robot_side.close()
