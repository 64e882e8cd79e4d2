"""The runner: `PushRecoveryController` on a joint stream, at a fixed rate, with ramp-in, watchdog and stop.

Every period T (the controller's, from the robot file's rate) the loop takes the newest state from its
transport, steps the controller on it and writes the command. Its mode machine (`Mode`):

    waiting -> ramp        the first state that passes the controller's door (`validation.checked_state`);
                           nothing is sent before it
    ramp -> control        `ramp_s` after the ramp began: the command went from the measured posture to the
                           controller's (`safety.ramp_command`)
    ramp, control -> damping   no fresh state for `stale_after_periods` periods (until then the last command
                           is sent again)
    damping -> ramp        a fresh valid state: the ramp again, from the posture measured now, over `ramp_again_s`
    damping -> escalated   no state for `lost_connection_s`
    ramp, control -> escalated   the controller's safe command for longer than `max_safe_run_s`, or a
                           client-side termination (`safety.termination`: tilt, joint speed, body rate)
    any -> stopping        `request_stop()` (SIGINT, SIGTERM, the run's duration): damping for `stop_damping_s`
    stopping -> stopped    `stop_damping_s` later: the loop returns

Damping (`safety.damping_command`: kp = 0, kd from the robot file) is sent every period in damping, escalated
and stopping. Escalated is latched: only a stop ends it. Every mode change is logged with its time since the
start and kept in `changes`. The accounting (`accounting.Accounting`) is per tick.

Walking (`walk(n, after_s)`): `after_s` seconds after the runner first reaches control (or after the call,
when it is already there), `controller.walk(n)`: n steps along the robot's heading, ending in double support.
`stop_walking(after_s)`, timed the same way: `controller.stop_walking()`, the walk ends at its next double
support with a closing step.
"""

from __future__ import annotations

import logging
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from wbc_push.bridge.accounting import Accounting
from wbc_push.bridge.clock import Clock, MonotonicClock
from wbc_push.bridge.config import RunnerConfig
from wbc_push.bridge.safety import damping_command, ramp_command, termination
from wbc_push.bridge.transport import Sample, Transport
from wbc_push.controller import PushRecoveryController
from wbc_push.types import JointCommand, RobotState
from wbc_push.validation import RejectedSampleError, checked_state

log = logging.getLogger("wbc_push.bridge.runner")


class Mode(Enum):
    WAITING = "waiting"
    RAMP = "ramp"
    CONTROL = "control"
    DAMPING = "damping"
    ESCALATED = "escalated"
    STOPPING = "stopping"
    STOPPED = "stopped"


DAMPED = (Mode.DAMPING, Mode.ESCALATED, Mode.STOPPING)
"""Modes that send the damping command."""


@dataclass(frozen=True)
class ModeChange:
    """One change of the runner's mode: `t` seconds after the runner started, at tick `tick`."""

    t: float
    tick: int
    before: Mode
    after: Mode
    reason: str

    def as_dict(self) -> dict:
        return {"t_s": round(self.t, 6), "tick": self.tick, "from": self.before.value, "to": self.after.value,
                "reason": self.reason}


@dataclass
class RunnerCounters:
    """Events of a run, beside the per-tick accounting."""

    commands_sent: int = 0
    resent_commands: int = 0      # ticks without a fresh state (not yet stale): the last command again
    damping_commands: int = 0
    ramps: int = 0
    escalations: dict[str, int] = field(default_factory=dict)
    walks_started: int = 0
    walks_stopped: int = 0        # stop requests passed to the controller


@dataclass
class WalkOrder:
    """A walk of `steps` (None: stop walking) `after_s` after control begins; `due` on the clock once known."""

    steps: int | None
    after_s: float
    due: float | None = None


class Runner:
    """The fixed-rate loop (see the module). `clock` defaults to the process's monotonic clock."""

    def __init__(self, controller: PushRecoveryController, transport: Transport, config: RunnerConfig,
                 clock: Clock | None = None, between_ticks: Callable[[], None] | None = None) -> None:
        self.controller, self.transport, self.config = controller, transport, config
        self.robot = controller.robot
        self.period = controller.control_period
        self.clock: Clock = clock or MonotonicClock()
        self.between_ticks = between_ticks     # housekeeping after a tick's command (`realtime.collect_young`)
        self.mode = Mode.WAITING
        self.changes: list[ModeChange] = []
        self.counters = RunnerCounters()
        self.accounting = Accounting(self.period)
        self._t0: float | None = None
        self.tick = 0
        self._stop_reason: str | None = None
        self._stop_at = 0.0
        self._ramp_start = 0.0
        self._ramp_q0: np.ndarray | None = None
        self._ramp_s = config.ramp_s
        self._last_q: np.ndarray | None = None      # the last valid measured posture: what damping holds still
        self._last_fresh: float | None = None       # when the last fresh state arrived
        self._stale_ticks = 0
        self._safe_since: float | None = None
        self._last_command: JointCommand | None = None
        self._last_answers = -1
        self._orders: list[WalkOrder] = []     # walking orders not yet passed on to the controller

    # --- the API --------------------------------------------------------------------------------------------
    def walk(self, n_steps: int, after_s: float = 0.0) -> None:
        """Walk `n_steps` along the heading, `after_s` after control begins (or after now, if it has)."""
        if n_steps < 1 or not after_s >= 0.0:
            raise ValueError(f"walk: n_steps >= 1 and after_s >= 0 (got {n_steps}, {after_s})")
        self._order(int(n_steps), float(after_s))

    def stop_walking(self, after_s: float = 0.0) -> None:
        """End the walk at its next double support, `after_s` after control begins (or after now, if it has)."""
        if not after_s >= 0.0:
            raise ValueError(f"stop_walking: after_s >= 0 (got {after_s})")
        self._order(None, float(after_s))

    def _order(self, steps: int | None, after_s: float) -> None:
        due = self.clock.now() + after_s if self.mode is Mode.CONTROL and self._t0 is not None else None
        self._orders.append(WalkOrder(steps, after_s, due))

    def request_stop(self, reason: str = "stop requested") -> None:
        """Damping for `stop_damping_s`, then `run` returns (safe to call from a signal handler)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    @property
    def elapsed(self) -> float:
        return 0.0 if self._t0 is None else self.clock.now() - self._t0

    def run(self, duration: float | None = None, on_tick: Callable[[Runner], None] | None = None) -> dict:
        """Run until stopped (or for `duration` seconds, then the stop); returns `report()`. `on_tick(self)`,
        when given, is called at the start of every tick (before the state is read; `self.tick` is its index)."""
        clock, period = self.clock, self.period
        self._t0 = t0 = clock.now()
        k = 0
        while self.mode is not Mode.STOPPED:
            due = t0 + k * period
            clock.sleep_until(due)
            start = clock.now()
            late_ticks = int((start - due) // period)
            if late_ticks > 0:               # woke more than a period late: those ticks are gone
                if late_ticks > 2 and self.accounting.skipped_ticks < 200:
                    log.warning("t=%.3f s tick %d: woke %.1f ms late, %d ticks skipped", start - t0, k,
                                (start - due) * 1e3, late_ticks)
                self.accounting.skip(late_ticks)
                k += late_ticks
                due = t0 + k * period
            self.tick = k
            if duration is not None and start - t0 >= duration:
                self.request_stop(f"duration {duration:g} s reached")
            if on_tick is not None:
                on_tick(self)
            age = self._step(start)
            end = clock.now()
            self.accounting.tick(start - due, end - start, end > due + period,
                                 None if age is None else end - age)
            if self.between_ticks is not None:
                self.between_ticks()
                self.accounting.housekeeping_s.append(clock.now() - end)
            k += 1
        return self.report()

    # --- one tick -------------------------------------------------------------------------------------------
    def _change(self, now: float, mode: Mode, reason: str) -> None:
        change = ModeChange(now - (self._t0 if self._t0 is not None else now), self.tick, self.mode, mode, reason)
        self.changes.append(change)
        log.info("t=%.3f s tick %d: %s -> %s (%s)", change.t, change.tick, change.before.value, mode.value, reason)
        self.mode = mode

    def _escalate(self, now: float, reason: str) -> None:
        self.counters.escalations[reason] = self.counters.escalations.get(reason, 0) + 1
        self._change(now, Mode.ESCALATED, reason)

    def _send(self, command: JointCommand, answers: int) -> None:
        self.transport.send(command, answers)
        self._last_command, self._last_answers = command, answers
        self.counters.commands_sent += 1
        if self.mode in DAMPED:
            self.counters.damping_commands += 1

    def _valid(self, state: RobotState) -> RobotState | None:
        try:
            return checked_state(state, self.robot, self.controller.config.stream)
        except RejectedSampleError:
            return None

    def _start_ramp(self, now: float, q: np.ndarray, reason: str, duration: float) -> None:
        self._ramp_start, self._ramp_q0, self._ramp_s = now, q.copy(), duration
        self.counters.ramps += 1
        self._change(now, Mode.RAMP, reason)

    def _step(self, now: float) -> float | None:
        """One tick's mode machine and command; returns the send stamp of the state the command came from
        (None: no fresh state this tick)."""
        cfg = self.config
        sample: Sample | None = self.transport.receive()
        valid = None
        if sample is not None:
            self._last_fresh, self._stale_ticks = now, 0
            valid = self._valid(sample.state)
            if valid is not None:
                self._last_q = valid.q
        else:
            self._stale_ticks += 1
        if self._stop_reason is not None and self.mode not in (Mode.STOPPING, Mode.STOPPED):
            self._stop_at = now
            self._change(now, Mode.STOPPING, self._stop_reason)
        mode = self.mode
        if mode is Mode.STOPPING:
            if now - self._stop_at >= cfg.stop_damping_s:
                self._change(now, Mode.STOPPED, f"{cfg.stop_damping_s:g} s of damping done")
                return None
            self._send(damping_command(self.robot, self._last_q), -1)
            return None
        if mode is Mode.ESCALATED:
            self._send(damping_command(self.robot, self._last_q), -1)
            return None
        if mode is Mode.WAITING:
            if valid is None:
                return None            # nothing is sent before the first valid state
            self._start_ramp(now, valid.q, "first valid state", cfg.ramp_s)
        elif mode is Mode.DAMPING:
            if self._last_fresh is not None and now - self._last_fresh > cfg.lost_connection_s:
                self._escalate(now, f"lost connection: no state for {cfg.lost_connection_s:g} s")
                self._send(damping_command(self.robot, self._last_q), -1)
                return None
            if valid is None:
                self._send(damping_command(self.robot, self._last_q), -1)
                return None
            self._start_ramp(now, valid.q, "fresh state again", cfg.ramp_again_s)
        elif sample is None:          # ramp or control without a fresh state
            if self._stale_ticks >= cfg.stale_after_periods:
                self._change(now, Mode.DAMPING, f"no fresh state for {self._stale_ticks} periods")
                self._send(damping_command(self.robot, self._last_q), -1)
            elif self._last_command is not None:
                self.counters.resent_commands += 1
                self._send(self._last_command, self._last_answers)
            return None
        return self._control(now, sample, valid)

    def _control(self, now: float, sample: Sample, valid: RobotState | None) -> float:
        """Ramp or control with a fresh sample: the controller's command, checked, blended in the ramp."""
        cfg = self.config
        start = time.perf_counter()          # the controller's own cost, on the process's clock
        command = self.controller.step(sample.state)
        self.accounting.controller_s.append(time.perf_counter() - start)
        reason = termination(valid, cfg) if valid is not None else None
        if command.safe_fallback:
            self._safe_since = now if self._safe_since is None else self._safe_since
        else:
            self._safe_since = None
        if reason is None and self._safe_since is not None and now - self._safe_since > cfg.max_safe_run_s:
            reason = f"safe command for more than {cfg.max_safe_run_s:g} s"
        if reason is not None:
            self._escalate(now, reason)
            self._send(damping_command(self.robot, self._last_q), -1)
            return sample.stamp
        if self.mode is Mode.RAMP:
            assert self._ramp_q0 is not None
            alpha = 1.0 if self._ramp_s <= 0.0 else (now - self._ramp_start) / self._ramp_s
            command = ramp_command(self.robot, self._ramp_q0, command, alpha, cfg.ramp_gain_start,
                                   cfg.ramp_torque_start)
            if alpha >= 1.0 - 1e-9:     # (a ramp of whole periods ends on its last tick)
                self._change(now, Mode.CONTROL, f"ramp of {self._ramp_s:g} s done")
                for order in self._orders:
                    if order.due is None:
                        order.due = now + order.after_s
        elif self._orders:
            self._pass_orders(now)
        self._send(command, sample.sequence)
        return sample.stamp

    def _pass_orders(self, now: float) -> None:
        """The walking orders that are due, in the order they were given."""
        due = [o for o in self._orders if o.due is not None and now >= o.due]
        for order in sorted(due, key=lambda o: o.due):
            self._orders.remove(order)
            steps = order.steps
            if steps is None:
                self.controller.stop_walking()
                self.counters.walks_stopped += 1
                log.info("t=%.3f s: stop walking at the next double support", now - (self._t0 or now))
            else:
                self.controller.walk(steps)
                self.counters.walks_started += 1
                log.info("t=%.3f s: walk of %d steps", now - (self._t0 or now), steps)

    # --- the report -----------------------------------------------------------------------------------------
    def report(self) -> dict:
        """Modes, accounting, the controller's and the transport's counters, as plain data (for `--json`)."""
        stats = self.controller.stats
        c = self.counters
        return {
            "mode": self.mode.value, "t0_monotonic_s": self._t0,
            "mode_changes": [change.as_dict() for change in self.changes],
            "accounting": self.accounting.as_dict(),
            "commands_sent": c.commands_sent, "resent_commands": c.resent_commands,
            "damping_commands": c.damping_commands, "ramps": c.ramps, "escalations": dict(c.escalations),
            "walks_started": c.walks_started, "walks_stopped": c.walks_stopped,
            "controller": {"ticks": stats.ticks, "qp_failures": stats.qp_failures,
                           "invalid_inputs": stats.invalid_inputs, "stale_inputs": stats.stale_inputs,
                           "stream_interruptions": stats.stream_interruptions,
                           "internal_errors": stats.internal_errors, "restarts": stats.restarts,
                           "safe_commands": dict(stats.failure_reasons)},
            "transport": self.transport.stats.as_dict(),
        }


def install_stop_signals(runner: Runner) -> None:
    """SIGINT and SIGTERM ask the runner to stop (damping for `stop_damping_s`, then `run` returns)."""
    def handler(signum: int, _frame: object) -> None:
        runner.request_stop(f"signal {signal.Signals(signum).name}")
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
