"""`PushRecoveryController.step(state) -> JointCommand`: the whole chain of one control tick.

No I/O, no clock (time comes in `RobotState.t`), no simulator truth. Bad input or a failed QP never reaches
the motors: the robot gets the safe command (hold the measured posture with the joint PD, keep the last good
feed-forward torque), the event is counted in `stats` and logged.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from wbc_push.capturability import convex_hull, polygon_halfplanes
from wbc_push.cmp import PushMonitor, PushState, cmp_position, cog_moment
from wbc_push.estimation import EstimatedState, StateEstimator, yaw_rotation
from wbc_push.gait import GaitParameters, GaitPlayer, plan_footsteps, swing_trajectory, walking_pattern
from wbc_push.regulator import AngularMomentumRegulator, ImpedanceGains, RegulatorOutput
from wbc_push.robot import RobotSpec
from wbc_push.stepping import CaptureStep, StepController, StepLimits
from wbc_push.taskfile import TaskConfig
from wbc_push.types import JointCommand, RobotState, lateral_sign
from wbc_push.wbc.qp import WbcSolution, WholeBodyQP

log = logging.getLogger("wbc_push.controller")

VARIANTS = ("full", "no-regulator", "no-stepping", "pd")
# variant -> the variant it computes exactly as until its difference first acts: the regulator starts only at
# a detected push, so until then a no-regulator controller is the full one (`PushRecoveryController.become`)
SAME_UNTIL_DIFFERENT = {"no-regulator": "full"}
# The parts of one tick, timed: the model terms (kinematics, Jacobians, mass matrix, bias forces; computed
# once, for the estimator and the QP), the rest of the estimator chain, the walking pattern, CMP and push
# test, the regulator, capture stepping, building the QP, solving it, and the rest (check, torques, command).
STAGES = ("model_terms", "estimator", "gait", "push_monitor", "regulator", "stepping", "qp_build", "qp_solve",
          "qp_finish")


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
    """What one tick computed, for logs and plots (never fed back into the controller)."""

    estimate: EstimatedState | None
    solution: WbcSolution | None
    com: np.ndarray | None
    com_velocity: np.ndarray | None
    step_time_s: float
    cmp: np.ndarray | None = None
    cog_moment: np.ndarray | None = None
    push: PushState | None = None
    regulator: RegulatorOutput | None = None
    zmp_reference: np.ndarray | None = None   # the walking pattern's ZMP, else the COG target's ground point
    stage_times: dict[str, float] | None = None   # seconds per stage of this tick (see `STAGES`)


def rotation_roll_pitch(roll: float, pitch: float) -> np.ndarray:
    """R_y(pitch) R_x(roll)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def clip_command(robot: RobotSpec, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, safe: bool) -> JointCommand:
    """The last line before the motors: every field finite and inside joint, velocity and effort limits.

    A non-finite entry (never expected here) becomes the nominal posture, zero velocity, zero torque.
    """
    if not math.isfinite(q.sum() + dq.sum() + tau.sum()):
        q = np.where(np.isfinite(q), q, robot.q_standing)
        dq = np.where(np.isfinite(dq), dq, 0.0)
        tau = np.where(np.isfinite(tau), tau, 0.0)
        safe = True
    return JointCommand(np.minimum(np.maximum(q, robot.q_min), robot.q_max),
                        np.minimum(np.maximum(dq, -robot.v_max), robot.v_max),
                        np.minimum(np.maximum(tau, -robot.tau_max), robot.tau_max), robot.kp, robot.kd,
                        safe_fallback=safe)


class JointPDController:
    """Baseline: hold the nominal posture with the robot file's joint PD only."""

    def __init__(self, robot: RobotSpec) -> None:
        self.robot = robot
        self.stats = ControllerStats()
        self.last_info: TickInfo | None = None

    def reset(self) -> None:
        self.stats = ControllerStats()

    def step(self, state: RobotState) -> JointCommand:
        self.stats.ticks += 1
        n = self.robot.n_joints
        return clip_command(self.robot, self.robot.q_standing, np.zeros(n), np.zeros(n), safe=False)


class PushRecoveryController:
    """Whole-body push-recovery controller: balance, walking from a pattern, push sensing and regulation."""

    def __init__(self, robot: RobotSpec, tasks: TaskConfig, control_period: float | None = None,
                 regulator: bool = True, stepping: bool = True) -> None:
        self.robot, self.tasks = robot, tasks
        self.control_period = control_period or 1.0 / robot.control_rate_hz
        self.model = robot.model
        self.qp = WholeBodyQP(robot, tasks.wbc)
        self.estimator = StateEstimator(robot, tasks.estimation, self.control_period, self.qp.contact_frames,
                                        self.qp.orientation_frames)
        pm = tasks.push_monitor
        self.push_monitor = PushMonitor(pm.threshold, pm.release_threshold, pm.min_duration)
        rc = tasks.regulator
        self.regulator = AngularMomentumRegulator(
            ImpedanceGains.from_frequency(rc.inertia, rc.natural_frequency_hz, rc.damping_ratio), rc.max_angle,
            rc.momentum_cutoff_hz) if regulator else None
        self.stepping_enabled = stepping
        self.omega = math.sqrt(9.81 / robot.nominal_cog_height)
        self._momentum_weight = self.qp.angular_momentum.weight
        self.qp.angular_momentum.weight = 0.0  # the regulator is the angular-momentum task's only source
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self.push_monitor.reset()
        if self.regulator is not None:
            self.regulator.reset()
        self.qp.solver.reset()
        self.stats = ControllerStats()
        self._last_t: float | None = None
        self._last_tau = np.zeros(self.robot.n_joints)
        self._targets_set = False
        self.last_info: TickInfo | None = None
        self.gait: GaitPlayer | None = None
        self._swinging: tuple[str, np.ndarray] | None = None   # the walking swing foot and its planned landing
        self.capture: CaptureStep | None = None
        self.step_controller: StepController | None = None
        self.capture_steps: list[CaptureStep] = []
        self._resume_steps = 0
        self._landed: tuple[float, np.ndarray] | None = None   # last capture step's landing: time, COG target
        self._walk_steps_total = 0
        self._rest_since: float | None = None
        self._outside_since: float | None = None
        self._last_push: PushState | None = None   # the last push state that read pushed, and its time
        self._last_push_t = -math.inf
        self._release_output: RegulatorOutput | None = None
        self._support_key: tuple | None = None
        self._support_hull: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 2)), np.zeros(0))
        self._walk_request: int | None = None
        self._zmp_rate_reference: np.ndarray | None = None
        self._pattern_zmp: np.ndarray | None = None
        self._regulating_since: float | None = None
        self._stepped_since_push = False
        self._extension_since: float | None = None
        self._extension_recorded = False
        self.walk_extensions: list[float] = []
        self._released_at: float | None = None
        self.regulated_ticks = 0          # ticks whose QP had the regulator's targets
        self.qp.angular_momentum.weight = 0.0
        self.steps_taken = 0
        self.planned_stance = tuple(f.name for f in self.robot.feet)
        for task in self.qp.swing.values():
            task.active = False

    def can_become(self, variant: str) -> bool:
        """Whether `become(variant)` is allowed now (see `SAME_UNTIL_DIFFERENT`)."""
        if variant == self.variant:
            return True
        return SAME_UNTIL_DIFFERENT.get(variant) == self.variant and self.regulated_ticks == 0

    def become(self, variant: str) -> None:
        """Run on as `variant`. Allowed for a full controller whose regulator has not acted yet: every tick so
        far computed what a no-regulator controller computes, so its state is that controller's."""
        if not self.can_become(variant):
            raise ValueError(f"a '{self.variant}' controller cannot become '{variant}' now (regulated ticks: "
                             f"{self.regulated_ticks}); allowed: {SAME_UNTIL_DIFFERENT}, before the regulator acts")
        if variant == "no-regulator":
            self.regulator = None

    @property
    def variant(self) -> str:
        if not self.stepping_enabled:
            return "no-stepping" if self.regulator is not None else "no-regulator, no-stepping"
        return "full" if self.regulator is not None else "no-regulator"

    def walk(self, n_steps: int) -> None:
        """Walk `n_steps` steps forward with the task file's gait, starting at the next tick, then stop."""
        if n_steps < 1:
            raise ValueError(f"need at least one step, got {n_steps}")
        self._walk_request = n_steps

    @property
    def walking(self) -> bool:
        return self.gait is not None or self._walk_request is not None

    def _start_walking(self, est: EstimatedState) -> None:
        g = self.tasks.gait
        params = GaitParameters(g.step_length, g.step_width, g.single_support, g.double_support, g.swing_height,
                                self.robot.nominal_cog_height)
        offsets = self.step_controller.sole_offsets   # (set with the heading in `_set_targets`)
        centres = self.step_controller.sole_centres(est.sole_positions)
        forward = self._heading[:2, 0]
        trailing = min(centres, key=lambda f: float(forward @ centres[f]))  # the foot behind steps first
        if abs(float(forward @ (centres["left"] - centres["right"]))) < 1e-3:
            trailing = "left"
        steps = plan_footsteps(centres["left"], centres["right"], self._walk_request, params, first=trailing)
        pattern = walking_pattern(centres["left"], centres["right"], steps, params, self.control_period,
                                  g.initial_double_support, g.final_double_support, g.initial_hold,
                                  start_com=est.com[:2], final_hold=g.final_hold)
        self.gait = GaitPlayer(pattern, est.t, offsets, g.swing_height)
        self._landed = None
        self._extension_since, self._extension_recorded = None, False
        self._walk_steps_total = self._walk_request
        self._steps_before_walk = self.steps_taken
        self._walk_request = None

    def _follow_gait(self, est: EstimatedState) -> np.ndarray | None:
        """Set the COG, stance and swing-foot targets from the pattern; returns the planned ZMP rate."""
        if self._walk_request is not None and est.settled and len(est.stance) == len(self.robot.feet):
            self._start_walking(est)    # (from both feet on the ground, where both soles are known)
        self._pattern_zmp = None
        if self.gait is None:
            self._swinging = None
            return None
        ref = self.gait.reference(est.t)
        if self._swinging is not None and ref.swing != self._swinging[0]:
            self._correct_landing(est, *self._swinging)
            ref = self.gait.reference(est.t)
        self._swinging = (ref.swing, ref.swing_position[:2].copy()) if ref.swing is not None else None
        self._pattern_zmp = ref.zmp
        z = float(self.qp.com.target[2])
        self.qp.com.set_target(np.array([*ref.com.tolist(), z]), np.array([*ref.com_velocity.tolist(), 0.0]),
                               np.array([*ref.com_acceleration.tolist(), 0.0]))
        self.planned_stance = ref.stance
        for name, task in self.qp.swing.items():
            task.active = name == ref.swing
            if task.active:
                task.set_target(ref.swing_position, ref.swing_velocity, ref.swing_acceleration, self._heading)
        self.steps_taken = self._steps_before_walk + ref.steps_done
        if ref.finished:
            self.gait = None
        return ref.zmp_rate

    def _correct_landing(self, est: EstimatedState, foot: str, planned: np.ndarray) -> None:
        """A walking swing has just ended: a foot that landed more than `landing_tolerance_m` off its planned
        place moves the rest of the walk with it (`GaitPlayer.correct_landing`): the ZMP reference would
        otherwise stay on the planned place, outside a narrow sole that landed 2 cm beside it."""
        delta = est.terms.contacts[self.qp.feet[foot].sole_frame].translation[:2] - planned
        if math.hypot(*delta) > self.tasks.gait.landing_tolerance:
            self.gait.correct_landing(est.t, delta, self.omega)

    def _set_targets(self, est: EstimatedState, terms_rotation: np.ndarray) -> None:
        centres = []
        for foot in self.robot.feet:
            centroid = foot.sole_polygon.mean(axis=0)
            centres.append(est.sole_positions[foot.name] + np.array([centroid[0], centroid[1], 0.0]))
        support = np.mean(centres, axis=0)
        self._standing_height = float(support[2] + self.robot.nominal_cog_height)
        self.qp.com.set_target(support + np.array([0.0, 0.0, self.robot.nominal_cog_height]))
        heading = yaw_rotation(terms_rotation)
        self._heading = heading
        offsets = {f.name: (heading @ np.array([*f.sole_polygon.mean(axis=0), 0.0]))[:2] for f in self.robot.feet}
        st = self.tasks.stepping
        limits = StepLimits(self.robot.max_step_length, st.min_width, st.max_width, st.long_step_min_width,
                            st.wide_until, st.long_step_from)
        self.step_controller = StepController(self.omega, limits, st.step_time, offsets, st.swing_choice_margin)
        self.qp.torso.set_target(heading)
        self.qp.pelvis.set_target(heading)
        self.qp.angular_momentum.set_target(np.zeros(3))
        self._targets_set = True

    def _safe(self, state: RobotState, reason: str) -> JointCommand:
        self.stats.failure_reasons[reason] = self.stats.failure_reasons.get(reason, 0) + 1
        if self.stats.failure_reasons[reason] in (1, 10, 100, 1000):
            log.warning("safe command at t=%.3f: %s (%d so far)", state.t, reason, self.stats.failure_reasons[reason])
        n = self.robot.n_joints
        q = state.q if np.all(np.isfinite(state.q)) else self.robot.q_standing
        return clip_command(self.robot, q, np.zeros(n), self._last_tau, safe=True)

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

        try:
            # the swing feet of the plan the last tick made (this tick's plan follows from the estimate)
            lifting = tuple(f.name for f in self.robot.feet if f.name not in self.planned_stance)
            est = self.estimator.update(state, self._zmp_rate_reference, lifting)
        except ValueError as exc:
            self.stats.invalid_inputs += 1
            return self._safe(state, f"invalid sensor data: {exc}")
        terms_time = self.estimator.terms_time_s
        stages = {"model_terms": terms_time, "estimator": time.perf_counter() - start - terms_time}
        terms = est.terms
        self.qp.com.set_measurement(est.com, est.com_velocity)
        if not self._targets_set:
            self._set_targets(est, terms.orientations[self.robot.base_link].rotation)
        mark = time.perf_counter()
        self._zmp_rate_reference = self._follow_gait(est)
        stages["gait"] = time.perf_counter() - mark
        cmp, moment, push, regulated = self._sense_push(est, stages)
        mark = time.perf_counter()
        if self.stepping_enabled:
            self._capture_stepping(est, push)
        stages["stepping"] = time.perf_counter() - mark
        # The QP keeps the planned contacts (both feet while standing); the estimator's detected contacts
        # only decide which feet anchor the kinematics.
        mark = time.perf_counter()
        solution = self.qp.solve(terms, self.planned_stance)
        stages["qp_build"], stages["qp_solve"] = solution.build_time_s, solution.solve_time_s
        stages["qp_finish"] = time.perf_counter() - mark - solution.build_time_s - solution.solve_time_s
        self.stats.last_status = solution.status
        if not solution.ok:
            self.stats.qp_failures += 1
            command = self._safe(state, f"QP failed: {solution.status}")
        else:
            dt = self.control_period
            a = solution.acceleration[6:]
            q_next = state.q + state.dq * dt + 0.5 * a * dt * dt
            command = clip_command(self.robot, q_next, state.dq + a * dt, solution.tau, safe=False)
            self._last_tau = command.tau
        zmp_reference = self._pattern_zmp if self._pattern_zmp is not None else self.qp.com.target[:2].copy()
        self.last_info = TickInfo(est, solution, est.com, est.com_velocity, time.perf_counter() - start,
                                  cmp, moment, push, regulated, zmp_reference, stages)
        return command

    def _sense_push(self, est: EstimatedState, stages: dict[str, float]
                    ) -> tuple[np.ndarray, np.ndarray, PushState, RegulatorOutput | None]:
        """CMP (5), T_COG (6), the push test (8), and the regulator (7) feeding the QP's targets; their
        times go into `stages`."""
        mark = time.perf_counter()
        result = self._cmp_and_push(est)
        stages["push_monitor"] = time.perf_counter() - mark
        mark = time.perf_counter()
        regulated = self._regulate(est, result[1], result[2])
        stages["regulator"] = time.perf_counter() - mark
        return (*result, regulated)

    def _cmp_and_push(self, est: EstimatedState) -> tuple[np.ndarray, np.ndarray, PushState]:
        com, zmp = est.com, est.zmp
        # The horizontal force on the COG is taken from its measured acceleration (m ẍ), so that it holds what
        # a push adds to the ground reaction; the vertical one is the measured ground reaction.
        force = np.array([self.robot.total_mass * est.com_acceleration[0],
                          self.robot.total_mass * est.com_acceleration[1], est.grf[2]])
        if force[2] > 0.05 * self.robot.total_mass * 9.81:
            cmp = cmp_position(com, force)
            moment = cog_moment(com, zmp, force)
        else:  # no ground reaction (flight): no CMP, no moment
            cmp, moment = zmp.copy(), np.zeros(2)
        pm = self.tasks.push_monitor
        if self.gait is not None:
            self.push_monitor.set_thresholds(pm.walking_threshold, pm.walking_release_threshold)
        else:
            self.push_monitor.set_thresholds(pm.threshold, pm.release_threshold)
        push = self.push_monitor.update(est.t, cmp, zmp) if est.settled else self.push_monitor.idle()
        return cmp, moment, push

    def _regulate(self, est: EstimatedState, moment: np.ndarray, push: PushState) -> RegulatorOutput | None:
        if self.regulator is None:
            return None
        # As in the paper, the regulator is enabled when a push is detected. After the push state clears it
        # stays on for `hold_s`, then hands back over `release_s`: its task weight ramps to zero, so that
        # the QP's answer does not jump when the task leaves.
        rc = self.tasks.regulator
        if push.pushed:
            if self._regulating_since is None:
                self.regulator.reset()
                self._stepped_since_push = self.capture is not None
            self._regulating_since, self._released_at = est.t, None
        elif self._regulating_since is not None:
            self._released_at = self._released_at if self._released_at is not None else est.t
            if est.t - self._released_at > rc.hold + rc.release:
                self._regulating_since = None
                self._stepped_since_push = False
                self.qp.angular_momentum.weight = 0.0
                self.qp.torso.set_target(self._heading)
        if self.capture is not None:
            self._stepped_since_push = True
        stepping_soon = self.stepping_enabled and self._outside_since is not None
        if self._regulating_since is None or self._stepped_since_push or self.gait is not None or stepping_soon:
            # The regulator answers pushes the feet take in place. While a walking pattern plays θ integrates
            # the gait's own momentum and drifts to its limit within a step; once the capture point leaves
            # the support a step is coming and the COG task needs the whole body; and after a capture step
            # its angular-momentum task fights the new stance (envelopes measured lower with it, walking and
            # standing). It stays out until this push's regulation ends.
            self.qp.angular_momentum.weight = 0.0
            self.qp.torso.set_target(self._heading)
            return None
        share = 1.0
        if self._released_at is not None and est.t - self._released_at > rc.hold:
            share = max(0.0, 1.0 - (est.t - self._released_at - rc.hold) / max(rc.release, 1e-9))
        momentum = est.terms.momentum[3:]
        if share < 1.0 and self._release_output is not None:
            # handing back: the impedance state is frozen and faded out, not integrated further (left to
            # integrate at a falling weight, θ drifts and pulls the momentum with it)
            out = self._release_output
        else:
            out = self.regulator.update(self.control_period, momentum, moment)
            self._release_output = out
        self.regulated_ticks += 1
        self.qp.angular_momentum.weight = share * self._momentum_weight
        self.qp.angular_momentum.set_target(momentum, out.momentum_rate)
        roll, pitch = share * out.angle
        self.qp.torso.set_target(self._heading @ rotation_roll_pitch(roll, pitch))
        return out

    def _stance_height(self, first: np.ndarray, second: np.ndarray) -> float:
        """COG height target for a stance with sole centres `first`, `second`: the standing height, lowered
        so that each leg keeps its standing hip-to-ankle length L when the feet are s apart along the
        heading, drop = L − √(L² − (s/2)²) (a long capture step would otherwise need straight knees)."""
        s = abs(float(self._heading[:2, 0] @ (second - first)))
        length = min(f.leg_length for f in self.robot.feet)
        half = min(0.5 * s, length)
        return self._standing_height - (length - math.sqrt(length * length - half * half))

    def _support_halfplanes(self, est: EstimatedState) -> tuple[np.ndarray, np.ndarray]:
        """Half-planes of the planned stance soles' hull at their anchors (a planned stance foot the estimator
        does not feel on the ground yet: where the kinematics put it), shrunk by the stepping margin;
        recomputed only when those positions or the stance change."""
        origins = {}
        for foot in self.robot.feet:
            if foot.name in self.planned_stance:
                anchor = est.sole_positions.get(foot.name)
                origins[foot.name] = anchor if anchor is not None else est.terms.contacts[foot.sole_frame].translation
        key = (self.planned_stance, *(origin.tobytes() for origin in origins.values()))
        if key == self._support_key:
            return self._support_hull
        heading = self._heading[:2, :2]
        points = [origins[foot.name][:2] + foot.sole_polygon @ heading.T
                  for foot in self.robot.feet if foot.name in origins]
        hull = convex_hull(np.vstack(points))
        self._support_key = key
        self._support_hull = polygon_halfplanes(hull, self.tasks.stepping.support_margin)
        return self._support_hull

    def _pushed_out_while_walking(self, est: EstimatedState, push: PushState, xi: np.ndarray,
                                  sc: StepController) -> bool:
        """The capture point is outside the planned support while a push is detected; or outside through the
        toe or the heel, where the pattern's own capture point is not, up to `walking_push_memory_s` after
        the push state cleared. CMP − ZMP falls back as soon as the push ends, and in a slow gait the capture
        point crosses the toe only after that. (A fast gait's capture point runs ahead of the toe by itself,
        and the walk's sway takes it over the side edges; the step adjustment answers small pushes there.)"""
        if push.pushed:
            return sc.needs_step(xi, self._support_halfplanes(est))
        if est.t - self._last_push_t > self.tasks.stepping.walking_push_memory + 1e-9:
            return False
        support = self._support_halfplanes(est)
        plan = self.gait.reference(est.t, shifted=False)
        return self._beyond_toe_or_heel(xi, support) and not self._beyond_toe_or_heel(
            sc.capture_point(plan.com, plan.com_velocity), support)

    def _beyond_toe_or_heel(self, xi: np.ndarray, support: tuple[np.ndarray, np.ndarray]) -> bool:
        """ξ outside a support edge that faces along the heading (within 45°), not a side edge."""
        normals, offsets = support
        outside = normals @ xi[:2] > offsets
        return bool(np.any(outside & (np.abs(normals @ self._heading[:2, 0]) > math.sqrt(0.5))))

    def _outside_for(self, est: EstimatedState, outside: bool) -> bool:
        if not outside:
            self._outside_since = None
            return False
        if self._outside_since is None:
            self._outside_since = est.t
        return est.t - self._outside_since >= self.tasks.stepping.trigger_time - 1e-9

    def _capture_stepping(self, est: EstimatedState, push: PushState) -> None:
        """Start, run and finish capture steps; resume an interrupted walk once back at rest."""
        sc = self.step_controller
        soles = {f: est.terms.contacts[s].translation.copy() for f, s in zip(
            (f.name for f in self.robot.feet), self.qp.contact_frames, strict=True)}
        if push.pushed:
            self._last_push, self._last_push_t = push, est.t
        if self.capture is None and sc is not None:
            xi = sc.capture_point(est.com, est.com_velocity)
            # While walking, a detected push gets a capture step only once the capture point has left the
            # planned support for the trigger time: a push the stance foot can take (a slow gait's single
            # support) is left to the ankle and the pattern (see `_pushed_out_while_walking`).
            if self.gait is not None and self._outside_for(est, self._pushed_out_while_walking(est, push, xi, sc)):
                ref = self.gait.reference(est.t)
                phase = self.gait.pattern.phase_at(est.t - self.gait.t0)
                left = phase.start + phase.duration - (est.t - self.gait.t0)
                st = self.tasks.stepping
                duration = min(max(left, st.min_swing_time), st.step_time) if phase.swing is not None else None
                step = sc.plan(est.t, est.com, est.com_velocity, soles, swing=ref.swing,
                               reason=f"{self._last_push.push_class.value} push while walking",
                               planned_centre=phase.swing_to if phase.swing is not None else None,
                               duration=duration)
                # A push the planned footstep already catches does not interrupt the walk: the capture step
                # lands close to where the same step would land from the pattern's own COG state, as planned
                # (the plan's capture point runs ahead of its footsteps while walking: what counts is the
                # push's part; an extension under way shifts the pattern after it, not the baseline).
                plan = self.gait.reference(est.t, shifted=False)
                unpushed = sc.plan(est.t, plan.com, plan.com_velocity, soles, swing=ref.swing,
                                   duration=duration) if phase.swing is not None else None
                if unpushed is None or float(np.linalg.norm(step.target_centre - unpushed.target_centre)) \
                        > self.tasks.stepping.replan_tolerance:
                    remaining = max(self._walk_steps_total - ref.steps_done, 0)
                    self._resume_steps = remaining if self.tasks.stepping.resume_walking else 0
                    self.capture = step
                    self.gait = None
            elif self.gait is None and self._walk_request is None and len(self.planned_stance) == 2 \
                    and self._outside_for(est, len(est.stance) == 2 and est.settled
                                          and sc.needs_step(xi, self._support_halfplanes(est))):
                # (both feet felt on the ground, and ξ outside for the trigger time: one odd sample of the
                # estimate does not start a step)
                last = self.capture_steps[-1] if self.capture_steps else None
                since_landing = est.t - (last.start_time + last.duration) if last is not None else math.inf
                if since_landing >= self.tasks.stepping.cooldown:  # let the landed foot take the load first
                    recent = since_landing < 2.0 * self.tasks.stepping.cooldown
                    self.capture = sc.plan(est.t, est.com, est.com_velocity, soles,
                                           swing=last.stance if recent else None)
            elif self.gait is None and self._walk_request is None and len(self.planned_stance) == 2:
                far_foot = self._far_foot_swing(est, sc, soles)
                if far_foot is not None:
                    self.capture = sc.plan(est.t, est.com, est.com_velocity, soles, swing=far_foot,
                                           reason="far foot of a long or wide stance",
                                           min_width=self.tasks.gait.step_width)
            if self.capture is not None:
                self.capture_steps.append(self.capture)
                self._rest_since = None
                self._landed = None
        if self.capture is None and self.gait is not None and sc is not None:
            self._extend_walk(est, push, sc)
            self._adjust_lateral_step(est, sc)
        step = self.capture
        if step is not None:
            st = self.tasks.stepping
            elapsed = est.t - step.start_time
            # A step that replaces a walking swing follows the capture point sideways for longer: the gait's
            # sway moves it fast, and a long step lands in line with the COG.
            lateral_until = st.walking_lateral_retarget_until if step.planned_centre is not None else st.retarget_until
            if elapsed < max(st.retarget_until, lateral_until) * step.duration:
                step = self.capture = sc.retarget(step, est.t, est.com, est.com_velocity, soles[step.stance],
                                                  lateral_only=elapsed >= st.retarget_until * step.duration)
                self.capture_steps[-1] = step
        if step is not None:
            tau = est.t - step.start_time
            stance_centre = soles[step.stance][:2] + sc.sole_offsets[step.stance]
            z = self._stance_height(stance_centre, step.target_centre)
            centre = 0.5 * (stance_centre + step.target_centre)
            if tau < step.duration:
                # In the air, keep the COG over the stance foot sideways (heading frame): it already falls
                # toward the swing side, and the landing foot catches that.
                forward, lateral = self._heading[:2, 0], self._heading[:2, 1]
                toward = forward * float(forward @ centre) + lateral * float(lateral @ stance_centre)
                self.qp.com.set_target(np.array([*toward, z]))
                self.planned_stance = (step.stance,)
                pos, vel, acc = swing_trajectory(step.start, step.target, self.tasks.stepping.swing_height,
                                                 step.duration, tau)
                for name, task in self.qp.swing.items():
                    task.active = name == step.swing
                    if task.active:
                        task.set_target(pos, vel, acc, self._heading)
            else:
                # Landed: the COG is to come to rest where the capture point is, on the segment between the
                # two sole centres (pulling it back to the middle of a long step slides the front foot).
                xi = sc.capture_point(est.com, est.com_velocity)
                span = step.target_centre - stance_centre
                share = float(np.clip((xi - stance_centre) @ span / max(float(span @ span), 1e-9), 0.0, 1.0))
                self.qp.com.set_target(np.array([*(stance_centre + share * span), z]))
                self._landed = (est.t, self.qp.com.target.copy())
                self.planned_stance = tuple(f.name for f in self.robot.feet)
                for task in self.qp.swing.values():
                    task.active = False
                self.steps_taken += 1
                self.capture = None
        elif self.gait is None and self._walk_request is None:
            if self._landed is not None and self._resume_steps == 0:
                self._recentre(est, sc, soles)   # (a walk to resume moves the COG itself: its hold and shift)
            if self._resume_steps > 0:
                at_rest = float(np.linalg.norm(est.com_velocity[:2])) < self.tasks.trial.rest_velocity
                if not at_rest:
                    self._rest_since = None
                elif self._rest_since is None:
                    self._rest_since = est.t
                elif est.t - self._rest_since >= self.tasks.stepping.rest_time:
                    self.walk(self._resume_steps)
                    self._resume_steps = 0

    def _recentre(self, est: EstimatedState, sc: StepController, soles: dict[str, np.ndarray]) -> None:
        """Standing after a capture step with the feet side by side (split along the heading by at most
        `far_foot_step_beyond_m`): from `recentre_after_s` after the landing, the COG target c₀ the landing
        set moves to the middle m of the sole centres, c(t) = m + (c₀ − m)·e^{−(t − t_l − d)/τ}, τ =
        `recentre_time_constant_s`. A COG kept over one foot of the two leaves the other unloaded: sensor
        noise walked it out over the loaded sole's edge (standing, pushed back at 0.75 m/s, seed 2: it fell
        over sideways 2.3 s after its last step). A long stance keeps its target (its far foot steps), and so
        does a stance a walk resumes from (the walking envelope measured slightly lower with it)."""
        st = self.tasks.stepping
        landed_at, start = self._landed
        elapsed = est.t - landed_at - st.recentre_after
        if elapsed < 0.0:
            return
        first, second = sc.sole_centres(soles).values()
        if abs(float(self._heading[:2, 0] @ (first - second))) > st.far_foot_beyond:
            return
        middle = 0.5 * (first + second)
        offset = (start[:2] - middle) * math.exp(-elapsed / st.recentre_time)
        self.qp.com.set_target(np.array([*(middle + offset), start[2]]),
                               np.array([*(-offset / st.recentre_time), 0.0]))

    def _far_foot_swing(self, est: EstimatedState, sc: StepController, soles: dict[str, np.ndarray]) -> str | None:
        """After a capture step, the foot to lift next (`far_foot_step_after_s` after the landing), or None.

        A long stance: after a capture step from standing the feet are split along the heading by more than
        `far_foot_step_beyond_m`. The foot farther from the capture point carries little and its leg is near
        its range: left there, it rocks onto its toe and is dragged, and it holds the COG back from the other
        foot. A wide stance: a walk is to resume and the sole centres are more than `resume_max_width_m` apart
        sideways; the far leg's ankle roll cannot keep its sole flat with the COG over the other foot, so the
        walk's weight shift stops short and its first swing diverges sideways. Either way the foot farther
        from the capture point steps to it about the other foot, at least the gait's step width beside it
        (beside that foot when the COG has come to rest over it; a second capture step when it has not)."""
        st = self.tasks.stepping
        last = self.capture_steps[-1] if self.capture_steps else None
        if last is None or est.t - (last.start_time + last.duration) < st.far_foot_after:
            return None
        centres = sc.sole_centres(soles)
        first, second = centres.values()
        split = first - second
        # (a step that replaced a walking swing lands in line with the COG: the walk resumes from it)
        long_stance = last.planned_centre is None \
            and abs(float(self._heading[:2, 0] @ split)) > st.far_foot_beyond
        wide_stance = self._resume_steps > 0 and abs(float(self._heading[:2, 1] @ split)) > st.resume_max_width
        if not (long_stance or wide_stance):
            return None
        xi = sc.capture_point(est.com, est.com_velocity)
        return max(centres, key=lambda f: float(np.linalg.norm(centres[f] - xi)))

    def _adjust_lateral_step(self, est: EstimatedState, sc: StepController) -> None:
        """Sideways footstep adjustment of a walk (the DCM's answer to an error the ankle cannot take back):
        `adjust_after_s` into each swing, a DCM off the plan's by more than `adjust_tolerance_m` sideways
        moves the landing (and the rest of the walk, `GaitPlayer.adjust_step`) by the error grown until the
        landing, (ξ − ξ_plan)·e^{ω T}, T the swing time left but at most a capture step's (a slow gait's
        ankle holds the DCM over longer), within the width the legs allow (no crossing, `max_width_m`)."""
        st, g = self.tasks.stepping, self.tasks.gait
        tr = est.t - self.gait.t0
        phase = self.gait.pattern.phase_at(tr)
        left = phase.start + phase.duration - tr
        if phase.swing is None or tr - phase.start < st.adjust_after or left < st.min_swing_time:
            return
        plan = self.gait.reference(est.t)
        lateral = self._heading[:2, 1]
        xi = sc.capture_point(est.com, est.com_velocity)
        deviation = float(lateral @ (xi - sc.capture_point(plan.com, plan.com_velocity)))
        if abs(deviation) < st.adjust_tolerance:
            return
        side = lateral_sign(phase.swing)
        outward = side * deviation * math.exp(self.omega * min(left, st.step_time))
        outward = float(np.clip(outward, st.min_width - g.step_width, st.max_width - g.step_width))
        self.gait.adjust_step(est.t, lateral * side * outward, self.omega)

    def _extend_walk(self, est: EstimatedState, push: PushState, sc: StepController) -> None:
        """Paper §II.C's extended step, for a push the stance foot takes: for `extension_window` after the
        detection, the rest of the walk (the next footstep on, the COG and ZMP references) is moved along
        the heading by the capture point's deviation from the plan's, ξ − ξ_plan, within the step length.
        One extension per walk pattern (a walk that resumes gets a new one)."""
        st = self.tasks.stepping
        if self._extension_since is None:
            if not push.pushed or self.gait.shift is not None:
                return
            self._extension_since = est.t
        if est.t - self._extension_since > st.extension_window:
            if self.gait.shift is not None and not self._extension_recorded:
                self.walk_extensions.append(float(self._heading[:2, 0] @ self.gait.shift.delta))
                self._extension_recorded = True
            return
        plan = self.gait.reference(est.t, shifted=False)
        xi = sc.capture_point(est.com, est.com_velocity)
        forward = self._heading[:2, 0]
        along = float(forward @ (xi[:2] - sc.capture_point(plan.com, plan.com_velocity)))
        limit = max(self.robot.max_step_length - self.tasks.gait.step_length, 0.0)
        self.gait.shift_rest(est.t, forward * float(np.clip(along, -limit, limit)),
                             st.extension_window + st.min_swing_time)


def make_controller(variant: str, robot: RobotSpec, tasks: TaskConfig,
                    control_period: float | None = None) -> PushRecoveryController | JointPDController:
    if variant == "full":
        return PushRecoveryController(robot, tasks, control_period)
    if variant == "no-regulator":
        return PushRecoveryController(robot, tasks, control_period, regulator=False)
    if variant == "no-stepping":
        return PushRecoveryController(robot, tasks, control_period, stepping=False)
    if variant == "pd":
        return JointPDController(robot)
    raise ValueError(f"unknown controller variant '{variant}'; expected one of {list(VARIANTS)}")
