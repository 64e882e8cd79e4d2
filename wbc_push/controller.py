"""`PushRecoveryController.step(state) -> JointCommand`: one control tick as a one-way chain of stages.

    RobotState -> StateEstimator -> PushSensing -> RegulatorStage -> Locomotion -> WholeBodyReferences
               -> WholeBodyQP.solve -> JointCommand

Each stage returns a frozen dataclass; what a tick needs from the last one (the planned ZMP rate, the
lifted feet, whether a walk plays or a step is coming) is passed explicitly. No I/O, no clock (time comes
in `RobotState.t`), no simulator truth. Bad input, a failed QP or a bug inside never reaches the motors: the
robot gets the safe command (hold the measured posture with the joint PD, keep the last good feed-forward
torque), the event is counted in `stats` and logged.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from wbc_push.cmp import PushSensing, PushSensingOutput
from wbc_push.command import hold_command, integrate_command
from wbc_push.estimation import EstimatedState, StateEstimator
from wbc_push.locomotion import Locomotion, LocomotionOutput
from wbc_push.references import MomentumReference, WholeBodyReferences
from wbc_push.regulator import Regulation, RegulatorStage, rotation_roll_pitch
from wbc_push.robot import RobotSpec
from wbc_push.taskfile import ControllerConfig
from wbc_push.types import JointCommand, RobotState
from wbc_push.wbc.qp import WbcSolution, WholeBodyQP

log = logging.getLogger("wbc_push.controller")

# The parts of one tick, timed: the model terms (computed once, for the estimator and the QP), the rest of the
# estimator, push sensing, the regulator, locomotion, building the QP, solving it, and the rest.
STAGES = ("model_terms", "estimator", "push_sensing", "regulator", "locomotion", "qp_build", "qp_solve", "qp_finish")


@dataclass
class ControllerStats:
    ticks: int = 0
    qp_failures: int = 0
    invalid_inputs: int = 0
    stale_inputs: int = 0
    internal_errors: int = 0      # an exception inside the tick: answered with the safe command, logged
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
        self.push_sensing = PushSensing(robot.total_mass, config.push_monitor)
        self.regulator = RegulatorStage(config.regulator, config.wbc.angular_momentum_weight, period)
        self.regulator.enabled = regulator
        self.locomotion = Locomotion(robot, config.gait, config.stepping, period, stepping)
        self.reset()

    def reset(self) -> None:
        for stage in (self.estimator, self.push_sensing, self.regulator, self.locomotion, self.qp.solver):
            stage.reset()
        self.stats = ControllerStats()
        self.last_info: TickInfo | None = None
        self._last_t: float | None = None
        self._last_tau = np.zeros(self.robot.n_joints)
        self._last: WholeBodyReferences | None = None

    def walk(self, n_steps: int) -> None:
        """Walk `n_steps` steps forward (along the robot's heading) with the task file's gait, then stop."""
        self.locomotion.walk(n_steps)

    def step(self, state: RobotState) -> JointCommand:
        """One control tick: sensor readings in, a joint command within the limits out. Whatever goes wrong
        inside (bad input, a failed QP, a bug) gives the safe command, counted in `stats`, and logged."""
        try:
            return self._tick(state)
        except Exception as exc:  # the loop must go on: a robot left without a command falls
            self.stats.internal_errors += 1
            if self.stats.internal_errors in (1, 10, 100, 1000):
                log.exception("internal error at t=%.3f (%d so far)", state.t, self.stats.internal_errors)
            self.last_info = None
            return self._safe(state, f"internal error: {type(exc).__name__}")

    def _tick(self, state: RobotState) -> JointCommand:
        start = time.perf_counter()
        self.stats.ticks += 1
        if not state.is_finite():
            self.stats.invalid_inputs += 1
            return self._safe(state, "non-finite sensor data")
        if self._last_t is not None and state.t <= self._last_t:
            self.stats.stale_inputs += 1
            return self._safe(state, "stale sensor data (time did not advance)")
        self._last_t = state.t
        last, feet = self._last, self.locomotion.feet
        try:
            est = self.estimator.update(state, None if last is None else last.zmp_rate,
                                        () if last is None else last.lifted(feet))
        except ValueError as exc:
            self.stats.invalid_inputs += 1
            return self._safe(state, f"invalid sensor data: {exc}")
        times = {"model_terms": self.estimator.terms_time_s}
        times["estimator"], mark = time.perf_counter() - start - times["model_terms"], time.perf_counter()
        flags = self.locomotion.flags()    # the last tick's decisions, and a walk asked for since
        sensing = self.push_sensing.update(est, flags.walking)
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
            command = integrate_command(self.robot, state.q, state.dq, solution.acceleration[6:], solution.tau,
                                        self.control_period)
            self._last_tau = command.tau
        else:
            self.stats.qp_failures += 1
            command = self._safe(state, f"QP failed: {solution.status}")
        times["qp_finish"] = time.perf_counter() - mark - solution.build_time_s - solution.solve_time_s
        self._last = references
        self.last_info = TickInfo(est, sensing, regulation, motion, references, solution,
                                  time.perf_counter() - start, times)
        return command

    def _safe(self, state: RobotState, reason: str) -> JointCommand:
        self.stats.failure_reasons[reason] = self.stats.failure_reasons.get(reason, 0) + 1
        if self.stats.failure_reasons[reason] in (1, 10, 100, 1000):
            log.warning("safe command at t=%.3f: %s (%d so far)", state.t, reason, self.stats.failure_reasons[reason])
        return hold_command(self.robot, state.q, self._last_tau)
