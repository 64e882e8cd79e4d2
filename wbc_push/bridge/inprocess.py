"""The in-process transport: a `Simulation` in lock-step with the runner (deterministic; tests, envelopes).

`receive()` reads the simulator's state; `send(command)` applies it and advances the simulation one control
period. So each runner tick sees the state the last command led to, exactly as `Simulation`'s own loop does.
`drop_states(n)` withholds the next n states (the simulation still advances under the last command): a lost
stream, for the watchdog; `corrupt_states(n)` gives the next n with NaN joint positions. Stamps come from
`clock` when given (the runner's), else the simulation's time.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from wbc_push.bridge.clock import Clock
from wbc_push.bridge.transport import LinkStats, Sample
from wbc_push.types import JointCommand

if TYPE_CHECKING:      # the controller side never imports the simulator
    from wbc_push.sim.simulation import Simulation


class SimulatorTransport:
    """Lock-step transport to a `Simulation` (see the module)."""

    def __init__(self, sim: Simulation, clock: Clock | None = None, record: bool = False) -> None:
        self.sim, self.clock = sim, clock
        self.stats = LinkStats()
        self.sequence = 0
        self.record = record
        self.sent: list[JointCommand] = []     # every command, when `record`
        self._withheld = 0
        self._corrupted = 0
        self._read = False          # a state was read and the physics has not advanced since
        self.last_command: JointCommand | None = None

    def drop_states(self, n: int) -> None:
        """Withhold the next `n` states (the physics goes on under the last command)."""
        self._withheld += n

    def corrupt_states(self, n: int) -> None:
        """Give the next `n` states with NaN joint positions (a broken encoder stream)."""
        self._corrupted += n

    def receive(self) -> Sample | None:
        if self._read:              # the last tick sent nothing: its period passes all the same
            self.sim.step()
        self._read = True
        if self._withheld > 0:
            self._withheld -= 1
            self.stats.drop("withheld")
            return None
        self.sequence += 1
        self.stats.received += 1
        self.stats.accepted += 1
        now = self.clock.now() if self.clock is not None else self.sim.time
        state = self.sim.read_state()
        if self._corrupted > 0:
            self._corrupted -= 1
            state = dataclasses.replace(state, q=np.full_like(state.q, np.nan))
        return Sample(state, self.sequence, now, now)

    def send(self, command: JointCommand, answers: int = -1) -> None:
        self.stats.sent += 1
        self.last_command = command
        if self.record:
            self.sent.append(command)
        self.sim.apply(command)
        if not self._read:          # two commands in one tick: the physics advances once per tick
            return
        self.sim.step()
        self._read = False

    def close(self) -> None:
        pass
