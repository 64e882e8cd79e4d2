"""The UDP transport on real sockets (127.0.0.1): newest state, command round trip, drops counted."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from wbc_push import load_robot
from wbc_push.bridge.udp import UdpControllerLink, UdpRobotLink
from wbc_push.bridge.udp_schema import encode_state, robot_id
from wbc_push.command import hold_command
from wbc_push.types import RobotState


@pytest.fixture(scope="module")
def robot():
    return load_robot("g1")


@pytest.fixture
def links(robot):
    controller = UdpControllerLink(robot, listen=("127.0.0.1", 0), peer=("127.0.0.1", 9))
    robot_side = UdpRobotLink(robot, listen=("127.0.0.1", 0), peer=controller.address)
    controller.peer = robot_side.address
    yield controller, robot_side
    controller.close()
    robot_side.close()


def state(robot, t: float) -> RobotState:
    n = robot.n_joints
    return RobotState(t, robot.q_standing + t, np.full(n, 0.1), np.linspace(-1, 1, n), np.array([1.0, 0, 0, 0]),
                      np.array([0.01, 0.02, 0.03]), np.array([0.0, 0.0, 9.81]))


def wait_for(receive, tries: int = 200):
    for _ in range(tries):
        got = receive()
        if got is not None:
            return got
        time.sleep(0.001)
    return None


def test_newest_state_wins_and_commands_round_trip(robot, links):
    controller, robot_side = links
    assert controller.receive() is None
    sequences = [robot_side.publish(state(robot, 0.002 * k)) for k in range(3)]
    time.sleep(0.02)
    sample = controller.receive()
    assert sample is not None and sample.sequence == sequences[-1] == 2
    assert sample.state.t == pytest.approx(0.004)
    np.testing.assert_array_equal(sample.state.q, robot.q_standing + 0.004)
    assert controller.stats.accepted == 3 and controller.stats.received == 3
    assert controller.receive() is None          # nothing new since
    command = hold_command(robot, robot.q_standing, np.ones(robot.n_joints))
    controller.send(command, answers=sample.sequence)
    got = wait_for(robot_side.receive)
    assert got is not None and got.answers == 2 and got.command.safe_fallback
    for name in ("q", "dq", "tau", "kp", "kd"):
        np.testing.assert_array_equal(getattr(got.command, name), getattr(command, name))
    assert 0.0 <= got.received - got.stamp < 1.0      # one monotonic clock across the two ends


def test_bad_datagrams_are_dropped_and_counted(robot, links):
    controller, _ = links
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = encode_state(state(robot, 1.0), robot_id(robot), 7, 10, time.monotonic())
    other = encode_state(state(robot, 1.0), robot_id(robot) ^ 1, 7, 11, time.monotonic())
    flipped = bytearray(good)
    flipped[100] ^= 0x10
    old = encode_state(state(robot, 0.9), robot_id(robot), 7, 9, time.monotonic())   # behind: out of order
    for data in (b"hello", good[:-1], bytes(flipped), other, b"XXXX" + good[4:], good, old, good):
        raw.sendto(data, controller.address)
    time.sleep(0.02)
    sample = controller.receive()
    raw.close()
    assert sample is not None and sample.sequence == 10 and sample.state.t == 1.0
    assert controller.stats.dropped == {"short": 1, "length": 1, "crc": 1, "robot": 1, "magic": 1,
                                        "out of order": 2}
    assert controller.stats.accepted == 1


def test_a_restarted_sender_is_followed(robot, links):
    controller, _ = links
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.sendto(encode_state(state(robot, 5.0), robot_id(robot), 1, 1000, 0.0), controller.address)
    time.sleep(0.01)
    assert controller.receive().sequence == 1000
    raw.sendto(encode_state(state(robot, 0.0), robot_id(robot), 2, 0, 0.0), controller.address)  # a new session
    time.sleep(0.01)
    sample = controller.receive()
    raw.close()
    assert sample is not None and sample.sequence == 0 and controller.filter.sessions == 2


def test_cli_checks_stream_arguments():
    from wbc_push.cli import UsageError, parse_args

    for argv, option in ((["run", "--transport", "tcp"], "--transport"), (["run", "--walk", "0"], "--walk"),
                         (["run", "--after", "-1"], "--after"), (["sim-robot", "--push", "1:2"], "--push"),
                         (["sim-robot", "--push", "1:0:-0.2"], "--push"), (["run", "--priority", "100"], "--priority"),
                         (["run", "--robot-port", "70000"], "--robot-port"), (["run", "--domain", "300"], "--domain")):
        with pytest.raises(UsageError) as err:
            parse_args(argv)
        assert err.value.argument == option, argv
    args = parse_args(["sim-robot", "--push", "8:90:0.2", "--push", "16:180:0.3", "--push-duration", "0.05"])
    assert [(p.start, p.direction_deg, p.dv, p.duration) for p in args.push] == [(8, 90, 0.2, 0.05),
                                                                                  (16, 180, 0.3, 0.05)]
