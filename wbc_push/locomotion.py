"""Locomotion: every walking and stepping decision of the controller, as one explicit mode machine.

    STAND ──walk request──> WALK ──pattern ends──> STAND (or, off the walk's goal, WALK on to it once)
    WALK ──stop request, at the next double support──> WALK (the closing step only) ──> STAND
    WALK ──push the pattern's footstep does not catch──> CAPTURE_STEP (the rest of the walk is kept)
    STAND / SETTLE / RESUME ──capture point outside the support──> CAPTURE_STEP
    STAND / SETTLE / RESUME ──long or wide stance after a capture step──> FAR_FOOT_STEP
    CAPTURE_STEP / FAR_FOOT_STEP ──landed──> RESUME (a walk was interrupted) or SETTLE
    RESUME ──at rest for `rest_time_s`──> WALK (the steps that were left)

In WALK the walking pattern (`gait`) sets the COG, stance and swing references; a push the stance foot can
take moves the rest of the walk (paper §II.C's extended step, `_extend_walk`) and a sideways DCM error moves
the landing (`_adjust_lateral_step`). A capture step (`stepping`) lands at the delay-aware target ξ_td.
SETTLE brings the COG from where the landing put it to the middle of the feet. Every position is world;
every direction-dependent test is in the heading frame of the estimate.

The stage's output, `LocomotionOutput`, holds the COG, stance and swing references the QP tracks.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np

from wbc_push.capturability import convex_hull, polygon_halfplanes
from wbc_push.cmp import PushState
from wbc_push.estimation import EstimatedState
from wbc_push.gait import (
    Footstep,
    GaitParameters,
    GaitPlayer,
    WalkingPattern,
    plan_footsteps,
    steps_to_goal,
    swing_trajectory,
    walking_pattern,
)
from wbc_push.physics import GRAVITY
from wbc_push.references import ComReference, SwingReference
from wbc_push.regulator import LocomotionFlags
from wbc_push.robot import RobotSpec, sole_centre
from wbc_push.stepping import CaptureStep, StepController, StepLimits
from wbc_push.taskfile import GaitConfig, SteppingConfig
from wbc_push.types import lateral_sign, other_foot

FAR_FOOT_REASON = "far foot of a long or wide stance"


class Mode(enum.Enum):
    STAND = "stand"
    WALK = "walk"
    CAPTURE_STEP = "capture step"
    FAR_FOOT_STEP = "far-foot step"
    SETTLE = "settle"
    RESUME = "resume"


STANDING_MODES = (Mode.STAND, Mode.SETTLE, Mode.RESUME)
STEPPING_MODES = (Mode.CAPTURE_STEP, Mode.FAR_FOOT_STEP)


@dataclass(frozen=True)
class LocomotionOutput:
    """What locomotion decided this tick. `zmp_rate` is the walking pattern's planned ZMP rate (None when no
    pattern plays); `zmp` the pattern's ZMP, else the COG target's ground point."""

    mode: Mode
    com: ComReference
    stance: tuple[str, ...]
    swing: SwingReference | None
    zmp_rate: np.ndarray | None
    zmp: np.ndarray
    capture: CaptureStep | None


def stance_cog_height(standing_height: float, leg_length: float, split: float) -> float:
    """COG height target for a stance whose sole centres are `split` apart along the heading: the standing
    height, lowered so that each leg keeps its standing hip-to-ankle length L, drop = L − √(L² − (s/2)²)
    (a long capture step would otherwise need straight knees)."""
    half = min(0.5 * abs(split), leg_length)
    return standing_height - (leg_length - math.sqrt(leg_length * leg_length - half * half))


def anchored_soles(robot: RobotSpec, est: EstimatedState) -> dict[str, np.ndarray]:
    """Each sole frame (world) at its anchor; a foot the estimator does not feel on the ground (no anchor:
    it carries too little) where the leg kinematics put it."""
    return {f.name: est.sole_positions[f.name] if f.name in est.sole_positions
            else est.terms.contacts[f.sole_frame].translation for f in robot.feet}


def support_points(robot: RobotSpec, stance: tuple[str, ...], est: EstimatedState) -> np.ndarray:
    """The corners (x, y) of the stance soles (`anchored_soles`), oriented along the heading."""
    heading = est.heading[:2, :2]
    soles = anchored_soles(robot, est)
    return np.vstack([soles[foot.name][:2] + foot.sole_polygon @ heading.T
                      for foot in robot.feet if foot.name in stance])


class Debounce:
    """A condition that must hold for `duration` s before it counts."""

    def __init__(self, duration: float) -> None:
        self.duration = duration
        self.since: float | None = None

    def update(self, t: float, condition: bool) -> bool:
        if not condition:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        return t - self.since >= self.duration - 1e-9


@dataclass(frozen=True)
class WalkPlan:
    """What a walk's pattern is made from: the sole centres at its start (world x, y), its footsteps, the
    gait, and the COG it started from."""

    left: np.ndarray
    right: np.ndarray
    steps: tuple[Footstep, ...]
    params: GaitParameters
    start_com: np.ndarray


class Locomotion:
    """The locomotion stage (see the module docstring). `walk(n)` asks for a walk of n steps; it starts from
    a standing mode once the estimate has settled with both feet on the ground."""

    def __init__(self, robot: RobotSpec, gait: GaitConfig, stepping: SteppingConfig, period: float,
                 stepping_enabled: bool = True) -> None:
        self.robot, self.gait_config, self.config, self.period = robot, gait, stepping, period
        self.stepping_enabled = stepping_enabled
        self.omega = math.sqrt(GRAVITY / robot.nominal_cog_height)
        self.feet = tuple(f.name for f in robot.feet)
        self._sole_frames = {f.name: f.sole_frame for f in robot.feet}
        self.reset()

    def reset(self) -> None:
        st = self.config
        self.mode = Mode.STAND
        self.walk_request: int | None = None
        self.gait: GaitPlayer | None = None
        self.capture: CaptureStep | None = None
        self.capture_steps: list[CaptureStep] = []
        self.walk_extensions: list[float] = []   # each walk's extended step along the heading (m)
        self.steps_taken = 0
        self._steps: StepController | None = None      # set with the heading at the first update
        self._heading = np.eye(3)
        self._standing_height = 0.0
        self._com: ComReference | None = None
        self._stance = self.feet
        self._swing: SwingReference | None = None
        self._swinging: tuple[str, np.ndarray] | None = None   # the walking swing foot and its planned landing
        self._resume_steps = 0
        self._landed: tuple[float, np.ndarray] | None = None   # last capture step's landing: time, COG target
        self._rest_since: float | None = None
        self._walking_trigger = Debounce(st.trigger_time)
        self._standing_trigger = Debounce(st.trigger_time)
        self._last_push: PushState | None = None   # the last push state that read pushed, and its time
        self._last_push_t = -math.inf
        self._support_key: tuple | None = None
        self._support_hull: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 2)), np.zeros(0))
        self._extension_since: float | None = None
        self._extension_recorded = False
        self._walk_steps_total = 0
        self._steps_before_walk = 0
        self._walk_goal: np.ndarray | None = None   # where the asked-for walk brings the COG to rest (world x, y)
        self._resuming = False                      # the walk to start is the rest of an interrupted one
        self._goal_corrected = False                # this walk has stepped on to its goal once already
        self._walk_plan: WalkPlan | None = None     # what the walk playing was planned from
        self._stop_request = False                  # stop the walk at its next double support

    def walk(self, n_steps: int) -> None:
        """Walk `n_steps` steps forward (along the heading) with the task file's gait, then stop."""
        if n_steps < 1:
            raise ValueError(f"need at least one step, got {n_steps}")
        self.walk_request = n_steps
        self._resuming, self._goal_corrected = False, False

    def stop_walking(self) -> None:
        """End the walk at its next double support: from there the trailing foot's closing step brings it
        beside the leading one, and the robot stands. A walk asked for and not started yet, or the rest of
        one a capture step interrupted, is dropped. Nothing to stop: nothing happens."""
        self.walk_request, self._resume_steps = None, 0
        self._stop_request = self.gait is not None

    @property
    def walking(self) -> bool:
        return self.gait is not None or self.walk_request is not None

    def update(self, est: EstimatedState, push: PushState) -> LocomotionOutput:
        if self._steps is None:
            self._start(est)
        zmp_rate, pattern_zmp = self._follow_gait(est)
        if self.stepping_enabled:
            self._capture_stepping(est, push)
        com = self._com
        return LocomotionOutput(self.mode, com, self._stance, self._swing, zmp_rate,
                                pattern_zmp if pattern_zmp is not None else com.position[:2].copy(),
                                self.capture)

    def flags(self) -> LocomotionFlags:
        """What the regulator's schedule and the push monitor need of the decisions so far (the last tick's,
        and a walk asked for since): a walk plays or is to start, a capture step is in the air, the capture
        point is outside the support (the current mode's trigger is running)."""
        trigger = self._walking_trigger if self.mode is Mode.WALK else self._standing_trigger
        return LocomotionFlags(self.walking, self.capture is not None, trigger.since is not None)

    # -- the heading, the standing stance ---------------------------------------------------------------

    def _start(self, est: EstimatedState) -> None:
        """The first tick: the heading frame, the standing COG target over the middle of the soles."""
        heading = self._heading = est.heading
        offsets = {f.name: heading @ np.array([*sole_centre(f), 0.0]) for f in self.robot.feet}   # world
        # a foot not felt on the floor yet (its first samples carry little load) is where the legs put it
        soles = anchored_soles(self.robot, est)
        support = np.mean([soles[f] + offsets[f] for f in self.feet], axis=0)
        self._standing_height = float(support[2] + self.robot.nominal_cog_height)
        self._com = ComReference.at_rest(support + np.array([0.0, 0.0, self.robot.nominal_cog_height]))
        offsets = {f: offset[:2] for f, offset in offsets.items()}
        st = self.config
        self._steps = StepController(self.omega, StepLimits.of(self.robot.max_step_length, st), st.step_time,
                                     offsets, st.swing_choice_margin, st.side_step_ratio, heading[:2, :2].copy())

    def _stance_height(self, first: np.ndarray, second: np.ndarray) -> float:
        """COG height for a stance with sole centres `first`, `second` (see `stance_cog_height`)."""
        split = abs(float(self._heading[:2, 0] @ (second - first)))
        return stance_cog_height(self._standing_height, min(f.leg_length for f in self.robot.feet), split)

    # -- walking -----------------------------------------------------------------------------------------

    def _start_walking(self, est: EstimatedState) -> None:
        g = self.gait_config
        params = GaitParameters(g.step_length, g.step_width, g.single_support, g.double_support, g.swing_height,
                                self.robot.nominal_cog_height)
        # A foot on the floor that carries too little to be felt (the rear foot of a long stance, the COG over
        # the front one) has no anchor: it starts where the leg kinematics put it, and it steps first.
        centres = self._steps.sole_centres(anchored_soles(self.robot, est))
        forward = self._heading[:2, 0]
        trailing = min(centres, key=lambda f: float(forward @ centres[f]))  # the foot behind steps first
        if abs(float(forward @ (centres["left"] - centres["right"]))) < g.side_by_side_tolerance:
            trailing = "left"
        n_steps, centre_line = self.walk_request, None
        if self._resuming and self._walk_goal is not None:
            # The rest of an interrupted walk goes to its goal from wherever the feet are now: along the heading
            # on the feet's own line, then side steps (of no length) onto the goal's line. (Moving the line
            # during the walk's steps made the paper's slow walk fall after a ×2 front push: 4 s single
            # supports, each shifting the COG 7 cm sideways over a foot that had just taken it.)
            n_steps, length, line = steps_to_goal(centres["left"], centres["right"], self._walk_goal, params,
                                                  trailing, self._heading[:2, :2], g.goal_tolerance,
                                                  g.step_width - self.config.min_width)
            centre_line = line if length == 0.0 else None
            params = dataclasses.replace(params, step_length=length)
            if n_steps == 0:       # at the goal already: stand (settling after a capture step's landing)
                self.walk_request, self._resuming = None, False
                self.mode = Mode.SETTLE if self._landed is not None else Mode.STAND
                return
        steps = plan_footsteps(centres["left"], centres["right"], n_steps, params, first=trailing,
                               heading=self._heading[:2, :2], centre_line=centre_line)
        if not self._resuming:
            self._walk_goal = 0.5 * (steps[-1].position + steps[-2].position)
        self._walk_plan = WalkPlan(centres["left"], centres["right"], tuple(steps), params, est.com[:2].copy())
        self.gait = GaitPlayer(self._pattern(self._walk_plan), est.t, self._steps.sole_offsets, g.swing_height)
        self._landed = None
        self._extension_since, self._extension_recorded = None, False
        self._walk_steps_total = n_steps
        self._steps_before_walk = self.steps_taken
        self._stop_request = False
        self._walking_trigger.since = None
        self.walk_request, self._resuming = None, False
        self.mode = Mode.WALK

    def _follow_gait(self, est: EstimatedState) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The pattern's COG, stance and swing references; returns its ZMP rate and ZMP (None: no pattern)."""
        if self.mode in STANDING_MODES and self.walk_request is not None and est.settled and est.stance:
            self._start_walking(est)
        if self.mode is not Mode.WALK:
            self._swinging = None
            return None, None
        ref = self.gait.reference(est.t)
        if self._stop_request and ref.swing is None and not ref.finished:
            self._stop_at_double_support(est, ref.steps_done)
            ref = self.gait.reference(est.t)
        if self._swinging is not None and ref.swing != self._swinging[0]:
            self._correct_landing(est, *self._swinging)
            ref = self.gait.reference(est.t)
        self._swinging = (ref.swing, ref.swing_position[:2].copy()) if ref.swing is not None else None
        z = float(self._com.position[2])
        self._com = ComReference(np.array([*ref.com.tolist(), z]), np.array([*ref.com_velocity.tolist(), 0.0]),
                                 np.array([*ref.com_acceleration.tolist(), 0.0]))
        self._stance = ref.stance
        self._swing = None if ref.swing is None else SwingReference(
            ref.swing, ref.swing_position, ref.swing_velocity, ref.swing_acceleration, self._heading)
        self.steps_taken = self._steps_before_walk + ref.steps_done
        if ref.finished:
            self.gait = None
            self.mode = Mode.STAND
            self._step_on_to_goal(est)
        return ref.zmp_rate, ref.zmp

    def _pattern(self, plan: WalkPlan) -> WalkingPattern:
        g = self.gait_config
        return walking_pattern(plan.left, plan.right, list(plan.steps), plan.params, self.period,
                               g.initial_double_support, g.final_double_support, g.initial_hold,
                               start_com=plan.start_com, final_hold=g.final_hold)

    def _stop_at_double_support(self, est: EstimatedState, steps_done: int) -> None:
        """The walk's double support after `steps_done` steps: the rest of the walk becomes the closing step
        (the foot that was to step next lands beside the other), planned on the walk's own time base and
        blended in over the double support and that step (`GaitPlayer.replace_pattern`); the walk's goal
        becomes the middle of the closing stance."""
        self._stop_request = False
        plan = self._walk_plan
        if plan is None or steps_done + 1 >= len(plan.steps):   # the closing step is next, or under way
            return
        side = plan.steps[steps_done].side
        if steps_done == 0:
            leading = plan.left if side == "right" else plan.right
        else:
            leading = plan.steps[steps_done - 1].position
        # the closing foot a step width to its own side of the leading one, the goal half of that
        across = self._heading[:2, 1] * (plan.params.step_width if side == "left" else -plan.params.step_width)
        leading = np.asarray(leading, float)[:2]
        steps = (*plan.steps[:steps_done], Footstep(side, leading + across))
        self._walk_plan = dataclasses.replace(plan, steps=steps)
        g = self.gait_config
        self.gait.replace_pattern(est.t, self._pattern(self._walk_plan), g.double_support + g.single_support)
        self._walk_goal = leading + 0.5 * across
        self._walk_steps_total = steps_done       # (as n_steps: the closing step not counted)
        self._goal_corrected = True

    def _step_on_to_goal(self, est: EstimatedState) -> None:
        """A walk just ended with the feet's middle more than `goal_tolerance_m` from the walk's goal (a side
        push's adjustment moved the rest of the walk sideways): it steps on to the goal, once per walk."""
        if self._walk_goal is None or self._goal_corrected:
            return
        soles = self._steps.sole_centres({f: est.terms.contacts[self._sole_frames[f]].translation
                                          for f in self.feet})
        middle = 0.5 * (soles["left"] + soles["right"])
        if float(np.linalg.norm(middle - self._walk_goal)) > self.gait_config.goal_tolerance:
            self.walk_request, self._resuming, self._goal_corrected = 1, True, True

    def _correct_landing(self, est: EstimatedState, foot: str, planned: np.ndarray) -> None:
        """A walking swing has just ended: a foot that landed more than `landing_tolerance_m` off its planned
        place moves the rest of the walk with it (`GaitPlayer.correct_landing`): the ZMP reference would
        otherwise stay on the planned place, outside a narrow sole that landed 2 cm beside it."""
        delta = est.terms.contacts[self._sole_frames[foot]].translation[:2] - planned
        if math.hypot(*delta) > self.gait_config.landing_tolerance:
            self.gait.correct_landing(est.t, delta, self.omega)

    def _adjust_lateral_step(self, est: EstimatedState) -> None:
        """Sideways footstep adjustment of a walk (the DCM's answer to an error the ankle cannot take back):
        `adjust_after_s` into each swing, a DCM off the plan's by more than `adjust_tolerance_m` sideways
        moves the landing (and the rest of the walk, `GaitPlayer.adjust_step`) by the error grown until the
        landing, (ξ − ξ_plan)·e^{ω T}, T the swing time left but at most a capture step's (a slow gait's
        ankle holds the DCM over longer), within the width the legs allow (no crossing, `max_width_m`)."""
        st, g, sc = self.config, self.gait_config, self._steps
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

    def _extend_walk(self, est: EstimatedState, push: PushState) -> None:
        """Paper §II.C's extended step, for a push the stance foot takes: for `extension_window` after the
        detection, the rest of the walk (the next footstep on, the COG and ZMP references) is moved along
        the heading by the capture point's deviation from the plan's, ξ − ξ_plan, within the step length.
        One extension per walk pattern (a walk that resumes gets a new one)."""
        st, sc = self.config, self._steps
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
        limit = max(self.robot.max_step_length - self.gait_config.step_length, 0.0)
        self.gait.shift_rest(est.t, forward * float(np.clip(along, -limit, limit)),
                             st.extension_window + st.min_swing_time)

    # -- capture steps -----------------------------------------------------------------------------------

    def _capture_stepping(self, est: EstimatedState, push: PushState) -> None:
        """Start, run and finish capture steps; resume an interrupted walk once back at rest."""
        soles = {f.name: est.terms.contacts[f.sole_frame].translation.copy() for f in self.robot.feet}
        if push.pushed:
            self._last_push, self._last_push_t = push, est.t
        if self.mode is Mode.WALK:
            self._walking_capture_step(est, push, soles)
        elif self.mode in STANDING_MODES and self.walk_request is None:
            self._standing_capture_step(est, soles)
        if self.mode is Mode.WALK:
            self._extend_walk(est, push)
            self._adjust_lateral_step(est)
        if self.mode in STEPPING_MODES:
            self._run_capture_step(est, soles)
        elif self.mode is Mode.SETTLE and self.walk_request is None:
            self._recentre(est, soles)
        elif self.mode is Mode.RESUME and self.walk_request is None:
            self._rest_then_resume(est)

    def _begin_capture_step(self, step: CaptureStep, mode: Mode) -> None:
        self.capture = step
        self.capture_steps.append(step)
        self._rest_since = None
        self._landed = None
        self.mode = mode

    def _walking_capture_step(self, est: EstimatedState, push: PushState, soles: dict[str, np.ndarray]) -> None:
        """While walking, a detected push gets a capture step only once the capture point has left the planned
        support for the trigger time (a push the stance foot can take is left to the ankle and the pattern),
        and only when it moves the step by more than `replan_tolerance_m` against the same step from the
        pattern's own COG state (the plan's capture point runs ahead of its footsteps while walking: what
        counts is the push's part; an extension under way shifts the pattern after it, not the baseline)."""
        sc, st = self._steps, self.config
        xi = sc.capture_point(est.com, est.com_velocity)
        if not self._walking_trigger.update(est.t, self._pushed_out_while_walking(est, push, xi)):
            return
        ref = self.gait.reference(est.t)
        phase = self.gait.pattern.phase_at(est.t - self.gait.t0)
        left = phase.start + phase.duration - (est.t - self.gait.t0)
        duration = min(max(left, st.min_swing_time), st.step_time) if phase.swing is not None else None
        step = sc.plan(est.t, est.com, est.com_velocity, soles, swing=ref.swing,
                       reason=f"{self._last_push.push_class.value} push while walking",
                       planned_centre=phase.swing_to if phase.swing is not None else None, duration=duration)
        plan = self.gait.reference(est.t, shifted=False)
        unpushed = sc.plan(est.t, plan.com, plan.com_velocity, soles, swing=ref.swing,
                           duration=duration) if phase.swing is not None else None
        if unpushed is not None and float(np.linalg.norm(step.target_centre - unpushed.target_centre)) \
                <= st.replan_tolerance:
            return
        remaining = max(self._walk_steps_total - ref.steps_done, 0)
        self._resume_steps = remaining if st.resume_walking else 0
        self.gait = None
        self._begin_capture_step(step, Mode.CAPTURE_STEP)

    def _standing_capture_step(self, est: EstimatedState, soles: dict[str, np.ndarray]) -> None:
        """Standing: a capture step once ξ has stayed outside the support for the trigger time (one odd sample
        of the estimate does not start a step), at least `cooldown_s` after the last landing (the landed foot
        takes the load first). The swing foot: with both feet felt on the ground, the last step's stance foot
        within `recent_landing_s` of its landing (the steps of a large push alternate), else `choose_swing`'s;
        with one foot felt (a push has rolled the robot onto it, or the last step's rear foot is unloaded), the
        other foot, unless its step would cross the legs (a side push over the loaded foot's outer edge: no
        step; the ankle and the regulator take it). Else the far foot of a long or wide stance steps in."""
        sc, st = self._steps, self.config
        xi = sc.capture_point(est.com, est.com_velocity)
        outside = est.settled and sc.needs_step(xi, self._support_halfplanes(est))
        if self._standing_trigger.update(est.t, outside):
            last = self.capture_steps[-1] if self.capture_steps else None
            since_landing = est.t - (last.start_time + last.duration) if last is not None else math.inf
            if since_landing >= st.cooldown:
                centres = sc.sole_centres(soles)
                if len(est.stance) == 1:
                    # one foot carries the robot: only the other, free, foot can step (if it need not cross)
                    free = other_foot(est.stance[0])
                    swing = None if sc.crosses(xi, centres, free, sc.step_time) else free
                elif not est.stance:
                    swing = None            # no foot felt on the floor: nothing to step from
                else:
                    recent = since_landing < st.recent_landing
                    swing = last.stance if recent else sc.choose_swing(xi, centres, sc.step_time)
                if swing is not None:
                    self._begin_capture_step(sc.plan(est.t, est.com, est.com_velocity, soles, swing=swing),
                                             Mode.CAPTURE_STEP)
            return
        far_foot = self._far_foot_swing(est, soles)
        if far_foot is not None:
            self._begin_capture_step(sc.plan(est.t, est.com, est.com_velocity, soles, swing=far_foot,
                                             reason=FAR_FOOT_REASON, min_width=self.gait_config.step_width),
                                     Mode.FAR_FOOT_STEP)

    def _run_capture_step(self, est: EstimatedState, soles: dict[str, np.ndarray]) -> None:
        """The swing of a capture step; its landing point follows the capture point until `retarget_until`
        of the swing (sideways until `walking_lateral_retarget_until` for a step that replaces a walking
        swing: the gait's sway moves ξ fast, and a long step lands in line with the COG)."""
        sc, st = self._steps, self.config
        step = self.capture
        elapsed = est.t - step.start_time
        lateral_until = st.walking_lateral_retarget_until if step.planned_centre is not None else st.retarget_until
        if elapsed < max(st.retarget_until, lateral_until) * step.duration:
            step = self.capture = sc.retarget(step, est.t, est.com, est.com_velocity, soles[step.stance],
                                              lateral_only=elapsed >= st.retarget_until * step.duration)
            self.capture_steps[-1] = step
        stance_centre = soles[step.stance][:2] + sc.sole_offsets[step.stance]
        z = self._stance_height(stance_centre, step.target_centre)
        centre = 0.5 * (stance_centre + step.target_centre)
        if elapsed < step.duration:
            # In the air, keep the COG over the stance foot sideways (heading frame): it already falls toward
            # the swing side, and the landing foot catches that.
            forward, lateral = self._heading[:2, 0], self._heading[:2, 1]
            toward = forward * float(forward @ centre) + lateral * float(lateral @ stance_centre)
            self._com = ComReference.at_rest(np.array([*toward, z]))
            self._stance = (step.stance,)
            pos, vel, acc = swing_trajectory(step.start, step.target, st.swing_height, step.duration, elapsed)
            self._swing = SwingReference(step.swing, pos, vel, acc, self._heading)
            return
        # Landed: the COG is to come to rest where the capture point is, on the segment between the two sole
        # centres (pulling it back to the middle of a long step slides the front foot).
        xi = sc.capture_point(est.com, est.com_velocity)
        span = step.target_centre - stance_centre
        share = float(np.clip((xi - stance_centre) @ span / max(float(span @ span), 1e-9), 0.0, 1.0))
        self._com = ComReference.at_rest(np.array([*(stance_centre + share * span), z]))
        self._landed = (est.t, self._com.position.copy())
        self._stance = self.feet
        self._swing = None
        self.steps_taken += 1
        self.capture = None
        self.mode = Mode.RESUME if self._resume_steps > 0 else Mode.SETTLE

    def _rest_then_resume(self, est: EstimatedState) -> None:
        """RESUME: once the COG has been at rest (`resume_rest_velocity_mps`) for `rest_time_s`, walk the
        steps that were left."""
        st = self.config
        if not float(np.linalg.norm(est.com_velocity[:2])) < st.resume_rest_velocity:
            self._rest_since = None
        elif self._rest_since is None:
            self._rest_since = est.t
        elif est.t - self._rest_since >= st.rest_time:
            self.walk_request, self._resuming = self._resume_steps, True
            self._resume_steps = 0

    def _recentre(self, est: EstimatedState, soles: dict[str, np.ndarray]) -> None:
        """SETTLE with the feet side by side (split along the heading by at most `far_foot_step_beyond_m`):
        from `recentre_after_s` after the landing, the COG target c₀ the landing set moves to the middle m of
        the sole centres, c(t) = m + (c₀ − m)·e^{−(t − t_l − d)/τ}, τ = `recentre_time_constant_s`. A COG kept
        over one foot of the two leaves the other unloaded, and sensor noise walks it out over the loaded
        sole's edge. A long stance keeps its target (its far foot steps)."""
        st = self.config
        landed_at, start = self._landed
        elapsed = est.t - landed_at - st.recentre_after
        if elapsed < 0.0:
            return
        first, second = self._steps.sole_centres(soles).values()
        if abs(float(self._heading[:2, 0] @ (first - second))) > st.far_foot_beyond:
            return
        middle = 0.5 * (first + second)
        offset = (start[:2] - middle) * math.exp(-elapsed / st.recentre_time)
        self._com = ComReference(np.array([*(middle + offset), start[2]]),
                                 np.array([*(-offset / st.recentre_time), 0.0]), np.zeros(3))

    def _far_foot_swing(self, est: EstimatedState, soles: dict[str, np.ndarray]) -> str | None:
        """After a capture step, the foot to lift next (`far_foot_step_after_s` after the landing), or None.

        A long stance: after a capture step from standing the feet are split along the heading by more than
        `far_foot_step_beyond_m`. The foot farther from the capture point carries little and its leg is near
        its range: left there, it rocks onto its toe and is dragged, and it holds the COG back from the other
        foot. A wide stance: a walk is to resume and the sole centres are more than `resume_max_width_m` apart
        sideways; the far leg's ankle roll cannot keep its sole flat with the COG over the other foot, so the
        walk's weight shift stops short and its first swing diverges sideways. Either way the foot farther
        from the capture point steps to it about the other foot, at least the gait's step width beside it."""
        st, sc = self.config, self._steps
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

    # -- the support -------------------------------------------------------------------------------------

    def _support_halfplanes(self, est: EstimatedState) -> tuple[np.ndarray, np.ndarray]:
        """Half-planes of the planned stance soles' hull (`support_points`), shrunk by the stepping margin;
        recomputed only when the stance or the anchors change."""
        frames = self._sole_frames
        key = (self._stance, *(est.sole_positions[f].tobytes() if f in est.sole_positions
                               else est.terms.contacts[frames[f]].translation.tobytes() for f in self._stance))
        if key != self._support_key:
            hull = convex_hull(support_points(self.robot, self._stance, est))
            self._support_key = key
            self._support_hull = polygon_halfplanes(hull, self.config.support_margin)
        return self._support_hull

    def _pushed_out_while_walking(self, est: EstimatedState, push: PushState, xi: np.ndarray) -> bool:
        """The capture point is outside the planned support while a push is detected; or outside through the
        toe or the heel, where the pattern's own capture point is not, up to `walking_push_memory_s` after
        the push state cleared. CMP − ZMP falls back as soon as the push ends, and in a slow gait the capture
        point crosses the toe only after that. (A fast gait's capture point runs ahead of the toe by itself,
        and the walk's sway takes it over the side edges; the step adjustment answers small pushes there.)"""
        sc = self._steps
        if push.pushed:
            return sc.needs_step(xi, self._support_halfplanes(est))
        if est.t - self._last_push_t > self.config.walking_push_memory + 1e-9:
            return False
        support = self._support_halfplanes(est)
        plan = self.gait.reference(est.t, shifted=False)
        return self._beyond_toe_or_heel(xi, support) and not self._beyond_toe_or_heel(
            sc.capture_point(plan.com, plan.com_velocity), support)

    def _beyond_toe_or_heel(self, xi: np.ndarray, support: tuple[np.ndarray, np.ndarray]) -> bool:
        """ξ outside a support edge that faces along the heading (within `toe_heel_within_deg`), not a side."""
        normals, offsets = support
        outside = normals @ xi[:2] > offsets
        facing = np.abs(normals @ self._heading[:2, 0]) > math.cos(math.radians(self.config.toe_heel_within_deg))
        return bool(np.any(outside & facing))
