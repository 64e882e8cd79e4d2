"""`wbc-push sim-robot`: our MuJoCo world as a robot on a joint stream, in real time.

Every control period (the robot file's rate) the process takes the newest command that arrived, hands it
to the drives, advances the physics one period and publishes the state. The drives apply the command's
motor law, τ = clip(tau + kp (q* − q) + kd (dq* − dq), ±effort), at every physics step (the world's actuators,
`wbc_push.sim.world`), not once per message. Scheduled pushes act at their times (`PushSpec`).

- Gantry: until the first command arrives the physics does not run (the robot hangs still in its standing
  posture, as a real one is held before its controller starts); the states published meanwhile carry the
  time since the process began. Push times count from the first command.
- Drive timeout: no command for `drive.command_timeout_s` (robot file) -> the damping command (kp = 0,
  kd = `drive.damping_kd`, tau = 0) until commands come again; each timeout is reported with its time.
- Falls: DESIGN's fall test (the task file's `[fall]`) every period; the first fall is reported, the run goes on.
- Latency: a command names the state it answers (its sequence); state-to-command is the command's send stamp
  minus that state's publish stamp (both CLOCK_MONOTONIC on this machine), and state-to-applied the time the
  robot took the command in minus the publish stamp.
- A loop that wakes more than a period late skips the periods missed (the world waits: a frozen process,
  SIGSTOP, freezes its world too) and counts them.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from wbc_push.bridge.accounting import summary
from wbc_push.bridge.clock import Clock, MonotonicClock
from wbc_push.bridge.safety import damping_command
from wbc_push.bridge.transport import RobotLink
from wbc_push.robot import RobotSpec
from wbc_push.sim.simulation import Simulation
from wbc_push.taskfile import TaskConfig
from wbc_push.types import JointCommand, PushSpec

log = logging.getLogger("wbc_push.sim.robot_process")

LATENCY_MEMORY = 4096     # publish stamps kept, by sequence, to match the commands that answer them


@dataclass(frozen=True)
class ScheduledPush:
    """`--push T:DIR:DV`: at T s after the first command, a push of ΔV (m/s) toward DIR degrees (0 = +x,
    the robot's start heading; 90 = its left), on `body` for `duration` s."""

    start: float
    direction_deg: float
    dv: float
    body: str = "pelvis"
    duration: float = 0.1

    def spec(self, mass: float) -> PushSpec:
        return PushSpec.from_delta_v(self.body, self.direction_deg, self.dv, mass, self.start, self.duration)


def parse_push(text: str, body: str = "pelvis", duration: float = 0.1) -> ScheduledPush:
    """`T:DIR:DV` -> a `ScheduledPush`; a ValueError naming what is wrong otherwise."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError("T:DIR:DV, three numbers (seconds after the first command, degrees, m/s)")
    start, direction, dv = (float(p) for p in parts)
    if not (np.isfinite([start, direction, dv]).all() and start >= 0.0 and dv >= 0.0 and abs(direction) <= 360.0):
        raise ValueError("T >= 0 s, DIR in [-360, 360] degrees, DV >= 0 m/s")
    return ScheduledPush(start, direction, dv, body, duration)


@dataclass
class RobotReport:
    periods: int = 0
    skipped_periods: int = 0
    states_published: int = 0
    commands_taken: int = 0
    first_command_t: float | None = None
    timeouts: list[dict] = field(default_factory=list)
    fell_at: float | None = None          # simulated time (from the first command)
    fell_at_wall: float | None = None     # the process's clock, since its start
    state_to_command_s: list[float] = field(default_factory=list)
    state_to_applied_s: list[float] = field(default_factory=list)
    damping_periods: int = 0


class SimRobot:
    """The robot process's loop (see the module)."""

    def __init__(self, robot: RobotSpec, tasks: TaskConfig, link: RobotLink, pushes: tuple[ScheduledPush, ...] = (),
                 noise: bool = False, seed: int = 0, clock: Clock | None = None,
                 between_ticks: Callable[[], None] | None = None) -> None:
        self.robot, self.tasks, self.link = robot, tasks, link
        self.clock: Clock = clock or MonotonicClock()
        self.sim = Simulation(robot, tasks.sim, seed=seed, noise=noise)
        self.period = self.sim.control_period
        self.pushes = pushes
        for push in pushes:
            self.sim.add_push(push.spec(robot.total_mass))
        self.between_ticks = between_ticks
        self.report = RobotReport()
        self._published: deque[tuple[int, float]] = deque(maxlen=LATENCY_MEMORY)
        self._stop = False
        self.t0: float | None = None
        self.start_pelvis = self.sim.pelvis_position()

    def request_stop(self) -> None:
        self._stop = True

    def _publish(self, t: float) -> None:
        state = self.sim.read_state()
        state = type(state)(t, state.q, state.dq, state.tau, state.imu_quat, state.imu_gyro, state.imu_acc,
                            state.foot_wrenches)
        stamp = self.clock.now()
        sequence = self.link.publish(state)
        self._published.append((sequence, stamp))
        self.report.states_published += 1

    def _latency(self, answers: int, sent: float, received: float) -> None:
        for sequence, stamp in reversed(self._published):
            if sequence == answers:
                self.report.state_to_command_s.append(sent - stamp)
                self.report.state_to_applied_s.append(received - stamp)
                return
            if sequence < answers:
                return

    def run(self, duration: float | None = None) -> dict:
        """Run until `request_stop()` (or `duration` seconds after the start); returns `summary()`."""
        clock, period, rep = self.clock, self.period, self.report
        timeout = self.robot.drive.command_timeout
        self.t0 = t0 = clock.now()
        k = 0
        released: float | None = None      # wall time of the first command (the physics runs from then on)
        last_command_at: float | None = None
        timed_out = False
        command: JointCommand | None = None
        while not self._stop:
            due = t0 + k * period
            clock.sleep_until(due)
            now = clock.now()
            late = int((now - due) // period)
            if late > 0:
                rep.skipped_periods += late
                k += late
            if duration is not None and now - t0 >= duration:
                break
            got = self.link.receive()
            if got is not None:
                rep.commands_taken += 1
                command, last_command_at = got.command, now
                if got.answers >= 0:
                    self._latency(got.answers, got.stamp, got.received)
                if released is None:
                    released = now
                    rep.first_command_t = now - t0
                    log.info("t=%.3f s: first command, the physics starts", now - t0)
                if timed_out:
                    timed_out = False
                    rep.timeouts[-1]["end_s"] = round(now - t0, 6)
                    log.info("t=%.3f s: commands again", now - t0)
                self.sim.apply(command)
            elif released is not None and not timed_out and last_command_at is not None \
                    and now - last_command_at > timeout:
                timed_out = True
                rep.timeouts.append({"start_s": round(now - t0, 6), "sim_t_s": round(self.sim.time, 6),
                                     "end_s": None})
                log.warning("t=%.3f s: no command for %.3g s: damping", now - t0, timeout)
                self.sim.apply(damping_command(self.robot, self.sim.read_state().q))
            if released is None:
                self._publish(now - t0)           # on the gantry: the world waits for its controller
            else:
                if timed_out:
                    rep.damping_periods += 1
                self.sim.step()
                self._publish(rep.first_command_t + self.sim.time)
                if rep.fell_at is None and self.sim.fallen(self.tasks.trial):
                    rep.fell_at, rep.fell_at_wall = self.sim.time, now - t0
                    log.warning("t=%.3f s: fell (%.3f s after the first command)", now - t0, self.sim.time)
            rep.periods += 1
            if self.between_ticks is not None:
                self.between_ticks()
            k += 1
        return self.summary()

    def summary(self) -> dict:
        rep = self.report
        pelvis = self.sim.pelvis_position()
        due = rep.periods + rep.skipped_periods
        return {
            "t0_monotonic_s": self.t0, "periods": rep.periods, "skipped_periods": rep.skipped_periods,
            "skipped_fraction": rep.skipped_periods / due if due else 0.0,
            "sim_time_s": self.sim.time, "first_command_s": rep.first_command_t,
            "states_published": rep.states_published, "commands_taken": rep.commands_taken,
            "fell": rep.fell_at is not None, "fell_at_s": rep.fell_at, "fell_at_wall_s": rep.fell_at_wall,
            "timeouts": rep.timeouts, "damping_periods": rep.damping_periods,
            "pushes": [{"t_s": p.start, "direction_deg": p.direction_deg, "dv_mps": p.dv, "body": p.body,
                        "duration_s": p.duration} for p in self.pushes],
            "state_to_command_ms": summary(rep.state_to_command_s),
            "state_to_applied_ms": summary(rep.state_to_applied_s),
            "pelvis_travel_m": (pelvis - self.start_pelvis)[:2].tolist(), "pelvis_height_m": float(pelvis[2]),
            "link": self.link.stats.as_dict(),
        }
