"""`PushRecoveryController.step(state) -> JointCommand`: one control tick as a one-way chain of stages.

    RobotState -> StateEstimator -> PushSensing -> RegulatorStage -> Locomotion -> WholeBodyReferences
               -> WholeBodyQP.solve -> JointCommand

Each stage returns a frozen dataclass; what a tick needs from the last one (the planned ZMP rate, the
lifted feet, whether a walk plays or a step is coming) is passed explicitly. No I/O, no clock (time comes
in `RobotState.t`), no simulator truth. Every sample is checked at the door first (`wbc_push.validation`:
types, shapes, finiteness, the IMU quaternion, the time step). Bad input, a failed QP or a bug inside never
reaches the motors: the robot gets the safe command (hold the last accepted measured posture with the joint
PD, keep the last good feed-forward torque), the event is counted in `stats` and logged. After a stream
interruption or an exception inside a tick, the next good sample starts the stages afresh (`stats` stay).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from wbc_push.cmp import PushSensing, PushSensingOutput
from wbc_push.command import clip_command, hold_command, integrate_command
from wbc_push.config import ConfigError
from wbc_push.estimation import EstimatedState, StateEstimator
from wbc_push.locomotion import Locomotion, LocomotionOutput
from wbc_push.references import MomentumReference, WholeBodyReferences
from wbc_push.regulator import Regulation, RegulatorStage, rotation_roll_pitch
from wbc_push.robot import RobotSpec
from wbc_push.taskfile import ControllerConfig
from wbc_push.types import JointCommand, RobotState
from wbc_push.validation import INTERRUPTION, STALE, RejectedSampleError, StreamClock, checked_state
from wbc_push.wbc.qp import PlannedReading, WbcSolution, WholeBodyQP

log = logging.getLogger("wbc_push.controller")

# The parts of one tick, timed: the model terms (computed once, for the estimator and the QP), the rest of the
# estimator, push sensing, the regulator, locomotion, building the QP, solving it, and the rest.
STAGES = ("model_terms", "estimator", "push_sensing", "regulator", "locomotion", "qp_build", "qp_solve", "qp_finish")
QP_LAYER = ("model_terms", "qp_build", "qp_solve")   # what a bare whole-body QP solver does in a tick


@dataclass
class ControllerStats:
    """What the controller's ticks came to; every safe command is counted under its reason."""

    ticks: int = 0
    qp_failures: int = 0
    invalid_inputs: int = 0       # a sample of the wrong type, shape or dtype, not finite, or not a rotation
    stale_inputs: int = 0         # a sample whose time did not move forward by a plausible step
    stream_interruptions: int = 0  # a sample after a gap longer than stream.max_gap_s (or that far back)
    internal_errors: int = 0      # an exception inside the tick: answered with the safe command, logged
    restarts: int = 0             # the stages started afresh (after an interruption or an internal error)
    qp_relaxed: int = 0           # ticks solved only without the joint bounds (`WholeBodyQP.solve`)
    last_status: str = ""
    failure_reasons: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class TickInfo:
    """What one tick computed, stage by stage, for logs and plots (never fed back into the controller)."""

    estimate: EstimatedState
    sensing: PushSensingOutput
    regulation: Regulation
    locomotion: LocomotionOutput
    references: WholeBodyReferences
    solution: WbcSolution
    step_time_s: float
    stage_times: dict[str, float]     # seconds per stage of this tick (see `STAGES`)


def whole_body_references(est: EstimatedState, motion: LocomotionOutput, regulation: Regulation
                          ) -> WholeBodyReferences:
    """The QP's references from the stages' outputs: locomotion's COG, stance and swing; the regulator's
    angular-momentum task and upper-body tilt (in the heading frame); the pelvis level along the heading."""
    heading = est.heading
    torso = heading if regulation.impedance is None else heading @ rotation_roll_pitch(*regulation.torso_tilt)
    momentum = MomentumReference(regulation.momentum_target, regulation.momentum_rate, regulation.momentum_weight)
    return WholeBodyReferences(motion.com, (est.com, est.com_velocity), motion.stance, motion.swing, torso, heading,
                               momentum, motion.zmp_rate, motion.zmp)


class PushRecoveryController:
    """Whole-body push-recovery controller: balance, walking from a pattern, push sensing and regulation,
    capture steps. `regulator` / `stepping` False leave those stages out (the envelope's variants)."""

    def __init__(self, robot: RobotSpec, config: ControllerConfig, control_period: float | None = None,
                 regulator: bool = True, stepping: bool = True) -> None:
        self.robot, self.config = robot, config
        self.control_period = period = control_period or 1.0 / robot.control_rate_hz
        self.qp = WholeBodyQP(robot, config.wbc)
        self.estimator = StateEstimator(robot, config.estimation, period, self.qp.contact_frames,
                                        self.qp.orientation_frames)
        self.push_sensing = PushSensing(robot.total_mass, config.push_monitor,
                                        config.estimation.acceleration_cutoff_hz, period)
        self.regulator = RegulatorStage(config.regulator, config.wbc.angular_momentum_weight, period)
        self.regulator.enabled = regulator
        self.locomotion = Locomotion(robot, config.gait, config.stepping, period, stepping)
        if not config.stream.max_gap > period:   # else every sample would be a stream interruption
            raise ConfigError(config.path, "stream.max_gap_s", f"a gap longer than the control period ({period:.6g} s)",
                              config.stream.max_gap)
        self.clock = StreamClock(config.stream, period)
        self.reset()

    def reset(self) -> None:
        """Start afresh: every stage, the stream's time base and `stats`."""
        self._reset_stages()
        self.clock.reset()
        self.stats = ControllerStats()
        self._last_tau = np.zeros(self.robot.n_joints)
        self._held_q: np.ndarray | None = None    # the last accepted sample's q: what the safe command holds
        self._last_command: JointCommand | None = None   # the last tick's solved command ...
        self._repeats = 0                                # ... and how many stale samples in a row have had it since

    def _reset_stages(self) -> None:
        for stage in (self.estimator, self.push_sensing, self.regulator, self.locomotion, self.qp.solver):
            stage.reset()
        self.last_info: TickInfo | None = None
        self._last: WholeBodyReferences | None = None
        self._planned: PlannedReading | None = None   # the last solved tick's expected sensor reading
        self._restart = False     # set by an exception inside a tick: the next good sample resets the stages

    def walk(self, n_steps: int) -> None:
        """Walk `n_steps` steps forward (along the robot's heading) with the task file's gait, then stop."""
        self.locomotion.walk(n_steps)

    def stop_walking(self) -> None:
        """End the walk at its next double support with a closing step, then stand (`Locomotion.stop_walking`)."""
        self.locomotion.stop_walking()

    def step(self, state: RobotState) -> JointCommand:
        """One control tick: sensor readings in, a joint command within the limits out; it never raises.
        Whatever goes wrong (bad input, a failed QP, a bug inside) gives the safe command, counted in `stats`,
        and logged."""
        try:
            return self._tick(state)
        except Exception as exc:  # the loop must go on: a robot left without a command falls
            self.stats.internal_errors += 1
            if self.stats.internal_errors in (1, 10, 100, 1000):
                log.exception("internal error at t=%s (%d so far)", self.clock.last_t, self.stats.internal_errors)
            self.last_info = None
            self._restart = True     # what the stages hold after an exception is unknown: the next sample resets
            return self._safe(f"internal error: {type(exc).__name__}")

    def _tick(self, state: RobotState) -> JointCommand:
        start = time.perf_counter()
        self.stats.ticks += 1
        try:
            state = checked_state(state, self.robot, self.config.stream)
            restart = self.clock.advance(state.t)
        except RejectedSampleError as rejected:
            self.last_info = None          # nothing of this tick to show
            if rejected.kind == INTERRUPTION:
                self.stats.stream_interruptions += 1
                self._held_q = state.q        # a sample of the right form: the latest measured posture
            elif rejected.kind == STALE:
                self.stats.stale_inputs += 1
                repeated = self._repeated_command()
                if repeated is not None:
                    return repeated
            else:
                self.stats.invalid_inputs += 1
            return self._safe(rejected.reason, rejected.detail)
        self._held_q = state.q
        if restart or self._restart:
            self._reset_stages()
            self.stats.restarts += 1
        last, feet = self._last, self.locomotion.feet
        est = self.estimator.update(state, None if last is None else last.zmp_rate,
                                    () if last is None else last.lifted(feet))
        if not math.isfinite(float(est.cog.sum() + est.foot_wrenches.sum() + est.com_acceleration.sum())):
            # finite readings the filters could not digest (overflow): what they hold now is of no use
            self.stats.internal_errors += 1
            self._restart = True
            return self._safe("non-finite estimate")
        times = {"model_terms": self.estimator.terms_time_s}
        times["estimator"], mark = time.perf_counter() - start - times["model_terms"], time.perf_counter()
        flags = self.locomotion.flags()    # the last tick's decisions, and a walk asked for since
        sensing = self.push_sensing.update(est, flags.walking, self._planned)
        times["push_sensing"], mark = time.perf_counter() - mark, time.perf_counter()
        regulation = self.regulator.update(est, sensing, flags)
        times["regulator"], mark = time.perf_counter() - mark, time.perf_counter()
        motion = self.locomotion.update(est, sensing.push)
        references = whole_body_references(est, motion, regulation)
        times["locomotion"], mark = time.perf_counter() - mark, time.perf_counter()
        solution = self.qp.solve(est.terms, references)
        times["qp_build"], times["qp_solve"] = solution.build_time_s, solution.solve_time_s
        self.stats.last_status = solution.status
        if solution.ok:
            if solution.relaxed:
                self.stats.qp_relaxed += 1
                if self.stats.qp_relaxed in (1, 10, 100, 1000):
                    log.warning("QP solved without the joint bounds at t=%s (a joint past its limit; %d so far)",
                                self.clock.last_t, self.stats.qp_relaxed)
            command = integrate_command(self.robot, state.q, state.dq, solution.acceleration[6:], solution.tau,
                                        self.control_period)
            self._last_tau = command.tau
            self._last_command, self._repeats = command, 0
            self._planned = solution.expected
        else:
            self._planned = None
            self.stats.qp_failures += 1
            command = self._safe(f"QP failed: {solution.status}")
        times["qp_finish"] = time.perf_counter() - mark - solution.build_time_s - solution.solve_time_s
        self._last = references
        self.last_info = TickInfo(est, sensing, regulation, motion, references, solution,
                                  time.perf_counter() - start, times)
        return command

    def _repeated_command(self) -> JointCommand | None:
        """A stale sample (no newer state than the last one: a repeated, late or out-of-order sample) right after
        a solved tick: the last command again, its posture advanced along its velocity, q* + k T dq* for the
        k-th such sample in a row, T the control period (what the drive would do with no new command, but for
        the advance), for up to `[stream] max_repeated_samples` in a row; None after that, or after any other
        rejected sample or failure (then the safe command). The safe command instead would hold the measured
        posture at zero velocity: a brake on every joint in motion, at every sample a jittered stream repeats."""
        last = self._last_command
        if last is None or self._repeats >= self.config.stream.max_repeated_samples:
            return None
        self._repeats += 1
        if self.stats.stale_inputs in (1, 10, 100, 1000):
            log.info("stale sample at t=%s: the last command again (%d stale so far)", self.clock.last_t,
                     self.stats.stale_inputs)
        return clip_command(self.robot, last.q + last.dq * (self._repeats * self.control_period), last.dq, last.tau,
                            safe=False)

    def _safe(self, reason: str, detail: str = "") -> JointCommand:
        """The safe command, counted under `reason` (a fixed string; `detail` only goes to the log)."""
        self._last_command = None      # a stale sample after this one gets the safe command too
        count = self.stats.failure_reasons[reason] = self.stats.failure_reasons.get(reason, 0) + 1
        if count in (1, 10, 100, 1000):
            log.warning("safe command at t=%s: %s%s (%d so far)", self.clock.last_t, reason,
                        f" ({detail})" if detail else "", count)
        return hold_command(self.robot, self._held_q, self._last_tau)
