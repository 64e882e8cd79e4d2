"""The joint stream over UDP datagrams in our own schema (`udp_schema`, `docs/stream.md`).

The robot side listens for commands on one port and sends states to the controller's address; the
controller side listens for states and sends commands to the robot's address. Both sockets are
non-blocking: `receive()` drains what arrived since the last call, decodes every datagram, drops (and counts
under its reason) each that breaks a rule or comes out of order, and returns the newest accepted one.
"""

from __future__ import annotations

import random
import socket
from collections.abc import Callable

from wbc_push.bridge.clock import Clock, MonotonicClock
from wbc_push.bridge.transport import CommandSample, LinkStats, Sample
from wbc_push.bridge.udp_schema import (
    OUT_OF_ORDER,
    PacketError,
    SequenceFilter,
    command_size,
    decode_command,
    decode_state,
    encode_command,
    encode_state,
    robot_id,
    state_size,
)
from wbc_push.robot import RobotSpec
from wbc_push.types import JointCommand, RobotState

Address = tuple[str, int]
MAX_DRAIN = 4096        # datagrams read per receive() at most (a flood cannot hold the loop)
DEFAULT_ROBOT_PORT = 47001        # the robot listens for commands here
DEFAULT_CONTROLLER_PORT = 47002   # the controller listens for states here


class _Endpoint:
    """A bound non-blocking UDP socket with a peer, a session, a sequence counter and counters."""

    def __init__(self, robot: RobotSpec, listen: Address, peer: Address, clock: Clock | None) -> None:
        self.robot, self.peer = robot, peer
        self.clock: Clock = clock or MonotonicClock()
        self.robot_id = robot_id(robot)
        self.joints = robot.n_joints
        self.session = random.getrandbits(32)
        self.sequence = 0
        self.stats = LinkStats()
        self.filter = SequenceFilter()
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.socket.bind(listen)
        self.socket.setblocking(False)

    @property
    def address(self) -> Address:
        return self.socket.getsockname()

    def _datagrams(self, size: int):
        """What arrived since the last call, each datagram as bytes (one byte more than `size` is read, so a
        datagram too long shows as too long)."""
        for _ in range(MAX_DRAIN):
            try:
                data = self.socket.recv(size + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:           # e.g. ECONNREFUSED from an earlier send to a closed port
                self.stats.drop("socket error")
                continue
            self.stats.received += 1
            yield data

    def _newest(self, size: int, decode: Callable[[bytes], tuple]) -> tuple | None:
        """The newest datagram since the last call that `decode` (header first) accepts and that comes in
        order; every other one is dropped and counted under its reason."""
        newest = None
        for data in self._datagrams(size):
            try:
                decoded = decode(data)
            except PacketError as exc:
                self.stats.drop(exc.reason)
                continue
            if not self.filter.accept(decoded[0]):
                self.stats.drop(OUT_OF_ORDER)
                continue
            self.stats.accepted += 1
            newest = decoded
        return newest

    def _send(self, data: bytes) -> None:
        try:
            self.socket.sendto(data, self.peer)
            self.stats.sent += 1
        except OSError:       # nobody listening yet, a full buffer: the stream is lossy by design
            self.stats.send_errors += 1
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF

    def close(self) -> None:
        self.socket.close()


class UdpControllerLink(_Endpoint):
    """The controller's side: states in, commands out (a `Transport`)."""

    def __init__(self, robot: RobotSpec, listen: Address = ("127.0.0.1", DEFAULT_CONTROLLER_PORT),
                 peer: Address = ("127.0.0.1", DEFAULT_ROBOT_PORT), clock: Clock | None = None) -> None:
        super().__init__(robot, listen, peer, clock)
        self._size = state_size(self.joints)

    def receive(self) -> Sample | None:
        newest = self._newest(self._size, lambda data: decode_state(data, self.robot_id, self.joints))
        if newest is None:
            return None
        header, state = newest
        return Sample(state, header.sequence, header.stamp, self.clock.now())

    def send(self, command: JointCommand, answers: int = -1) -> None:
        self._send(encode_command(command, self.robot_id, self.session, self.sequence, self.clock.now(), answers))


class UdpRobotLink(_Endpoint):
    """The robot's side: states out, commands in (a `RobotLink`)."""

    def __init__(self, robot: RobotSpec, listen: Address = ("127.0.0.1", DEFAULT_ROBOT_PORT),
                 peer: Address = ("127.0.0.1", DEFAULT_CONTROLLER_PORT), clock: Clock | None = None) -> None:
        super().__init__(robot, listen, peer, clock)
        self._size = command_size(self.joints)

    def publish(self, state: RobotState) -> int:
        sequence = self.sequence
        self._send(encode_state(state, self.robot_id, self.session, sequence, self.clock.now()))
        return sequence

    def receive(self) -> CommandSample | None:
        newest = self._newest(self._size, lambda data: decode_command(data, self.robot_id, self.joints))
        if newest is None:
            return None
        header, answers, command = newest
        return CommandSample(command, answers, header.stamp, self.clock.now())
