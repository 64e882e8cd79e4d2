"""The one small protocol every joint-stream transport speaks, and what a received state carries.

Controller side (`Transport`): `receive()` gives the newest state that arrived since the last call (older
ones that arrived in between are skipped: a controller acts on the latest reading only) or None when none
did; `send(command)` writes one command. Robot side (`RobotLink`): `publish(state)` sends one state,
`receive()` the newest command since the last call or None. Every transport counts what it dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from wbc_push.types import JointCommand, RobotState


@dataclass(frozen=True)
class Sample:
    """A state as it arrived: `sequence` (the sender's counter), `stamp` (the sender's monotonic clock when it
    sent the state, s: on one machine all processes share CLOCK_MONOTONIC, so `now - stamp` is the state's age),
    `received` (the receiver's monotonic clock at arrival)."""

    state: RobotState
    sequence: int
    stamp: float
    received: float


@dataclass(frozen=True)
class CommandSample:
    """A command as it arrived at the robot: `answers` is the sequence of the state it was computed from
    (-1: unknown), `stamp` the sender's monotonic clock, `received` the robot's."""

    command: JointCommand
    answers: int
    stamp: float
    received: float


@dataclass
class LinkStats:
    """Packets a transport took and dropped, each drop under its reason."""

    received: int = 0
    accepted: int = 0
    sent: int = 0
    send_errors: int = 0
    dropped: dict[str, int] = field(default_factory=dict)

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def as_dict(self) -> dict:
        return {"received": self.received, "accepted": self.accepted, "sent": self.sent,
                "send_errors": self.send_errors, "dropped": dict(sorted(self.dropped.items())),
                "dropped_total": sum(self.dropped.values())}


class Transport(Protocol):
    """The controller's side of a joint stream."""

    stats: LinkStats

    def receive(self) -> Sample | None:
        """The newest state that arrived since the last call, or None."""
        ...

    def send(self, command: JointCommand, answers: int = -1) -> None:
        """Write `command`, computed from the state of sequence `answers` (-1: none)."""
        ...

    def close(self) -> None:
        ...


class RobotLink(Protocol):
    """The robot's side of a joint stream."""

    stats: LinkStats

    def publish(self, state: RobotState) -> int:
        """Send `state`; returns its sequence number."""
        ...

    def receive(self) -> CommandSample | None:
        """The newest command that arrived since the last call, or None."""
        ...

    def close(self) -> None:
        ...
