"""The joint stream over Unitree's DDS interface: `rt/lowstate` (`LowState_`) and `rt/lowcmd` (`LowCmd_`).

Needs the `[dds]` extra (cyclonedds 11.x). One DDS domain (`--domain`: 0 on a real robot, 1 by the simulator
convention) on one network interface (`--interface`, e.g. `lo`), given to Cyclone DDS as its configuration.
Readers and writers keep DDS's default QoS (writers reliable, readers best effort, history keep-last 1), which
matches either kind of peer.

Controller side: `receive()` takes every `LowState_` that arrived, drops (and counts) each whose CRC is wrong
or holds a number that is not finite, and returns the newest as a `Sample`: sequence = its tick, stamp = its
DDS source time stamp moved onto the monotonic clock. Its `mode_machine` is echoed in every `LowCmd_` after
(nothing is sent before a state arrived: there is nothing to echo). Robot side: the mirror, `LowCmd_` in
(CRC, `mode_machine` checked), `LowState_` out.
"""

from __future__ import annotations

import time

from wbc_push.bridge.transport import CommandSample, LinkStats, Sample
from wbc_push.bridge.unitree_map import (
    UnitreeMessageError,
    command_from_lowcmd,
    lowcmd,
    lowstate,
    spec_of,
    state_from_lowstate,
)
from wbc_push.extras import require
from wbc_push.robot import RobotSpec
from wbc_push.types import JointCommand, RobotState

LOWCMD_TOPIC, LOWSTATE_TOPIC = "rt/lowcmd", "rt/lowstate"
MAX_TAKE = 64
_DOMAINS: dict[int, tuple[object, str]] = {}


def cyclone_config(interface: str) -> str:
    """Cyclone DDS's configuration for one network interface."""
    return ("<CycloneDDS><Domain><General><Interfaces>"
            f'<NetworkInterface name="{interface}" priority="default" multicast="default"/>'
            "</Interfaces></General></Domain></CycloneDDS>")


def _monotonic_stamp(source_ns: int) -> float:
    """A DDS source time stamp (ns, the sender's CLOCK_REALTIME) as a CLOCK_MONOTONIC time of this machine."""
    return time.monotonic() - (time.time_ns() - source_ns) * 1e-9


class _DdsEndpoint:
    def __init__(self, robot: RobotSpec, domain: int, interface: str, read: str, write: str,
                 read_type: type, write_type: type) -> None:
        require("cyclonedds", "the DDS transport")
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.robot, self.unitree = robot, spec_of(robot)
        self.stats = LinkStats()
        if domain not in _DOMAINS:        # a domain is configured once per process
            _DOMAINS[domain] = (Domain(domain, cyclone_config(interface)), interface)
        elif _DOMAINS[domain][1] != interface:
            raise ValueError(f"DDS domain {domain} is already on interface {_DOMAINS[domain][1]} in this process")
        self.participant = DomainParticipant(domain)
        self.reader = DataReader(self.participant, Topic(self.participant, read, read_type))
        self.writer = DataWriter(self.participant, Topic(self.participant, write, write_type))

    def _take(self) -> list:
        try:
            samples = self.reader.take(N=MAX_TAKE)
        except Exception:       # a sample the type cannot hold: counted, the stream goes on
            self.stats.drop("unreadable")
            return []
        valid = [s for s in samples if hasattr(s, "crc")]     # an InvalidSample: the writer left (no data)
        self.stats.received += len(valid)
        return valid

    def _write(self, message: object) -> None:
        try:
            self.writer.write(message)
            self.stats.sent += 1
        except Exception:
            self.stats.send_errors += 1

    def close(self) -> None:
        for entity in ("writer", "reader", "participant"):
            setattr(self, entity, None)


class DdsControllerLink(_DdsEndpoint):
    """The controller's side (a `Transport`)."""

    def __init__(self, robot: RobotSpec, domain: int = 1, interface: str = "lo") -> None:
        from wbc_push.bridge.unitree_hg import LowCmd_, LowState_

        super().__init__(robot, domain, interface, LOWSTATE_TOPIC, LOWCMD_TOPIC, LowState_, LowCmd_)
        self.mode_machine: int | None = None
        self._last_tick: int | None = None

    def receive(self) -> Sample | None:
        newest = None
        for message in self._take():
            try:
                state = state_from_lowstate(message, self.unitree)
            except UnitreeMessageError as exc:
                self.stats.drop(exc.reason)
                continue
            if self._last_tick is not None and message.tick == self._last_tick:
                self.stats.drop("repeated tick")
                continue
            self.stats.accepted += 1
            self._last_tick = message.tick
            newest = (message, state)
        if newest is None:
            return None
        message, state = newest
        self.mode_machine = message.mode_machine
        info = getattr(message, "sample_info", None)
        now = time.monotonic()
        stamp = _monotonic_stamp(info.source_timestamp) if info is not None else now
        return Sample(state, int(message.tick), stamp, now)

    def send(self, command: JointCommand, answers: int = -1) -> None:
        if self.mode_machine is None:     # no LowState_ yet: no mode_machine to echo
            self.stats.send_errors += 1
            return
        self._write(lowcmd(command, self.unitree, self.mode_machine, answers))


class DdsRobotLink(_DdsEndpoint):
    """The robot's side (a `RobotLink`): publishes `LowState_` with a 1-per-state tick of `tick_period_s`."""

    def __init__(self, robot: RobotSpec, domain: int = 1, interface: str = "lo") -> None:
        from wbc_push.bridge.unitree_hg import LowCmd_, LowState_

        super().__init__(robot, domain, interface, LOWCMD_TOPIC, LOWSTATE_TOPIC, LowCmd_, LowState_)
        self.mode_machine = self.unitree.simulated_mode_machine

    def publish(self, state: RobotState) -> int:
        tick = round(state.t / self.unitree.tick_period) & 0xFFFFFFFF
        self._write(lowstate(state, self.unitree, tick, self.mode_machine))
        return tick

    def receive(self) -> CommandSample | None:
        newest = None
        for message in self._take():
            try:
                command, answers = command_from_lowcmd(message, self.unitree, self.mode_machine)
            except UnitreeMessageError as exc:
                self.stats.drop(exc.reason)
                continue
            self.stats.accepted += 1
            newest = (message, command, answers)
        if newest is None:
            return None
        message, command, answers = newest
        info = getattr(message, "sample_info", None)
        now = time.monotonic()
        stamp = _monotonic_stamp(info.source_timestamp) if info is not None else now
        return CommandSample(command, answers, stamp, now)
