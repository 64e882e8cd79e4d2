"""Locomotion's decisions (the mode machine) on synthetic estimates, without MuJoCo and without the QP.

An estimate is built from pinocchio alone: the G1 at its standing configuration (turned about z for a
heading), its model terms, both soles where the model puts them, and a COG state the test chooses (the COG
and its rate are what the capture point ξ = c + ċ/ω reads). Walking and stepping tests let the estimate
follow what locomotion asks (`SyntheticRobot.follow`: the swing sole where the swing reference is, the
planned stance on the ground, optionally the COG on its reference): a robot that tracks perfectly, so that
what is tested is the decisions, tick by tick.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from wbc_push.cmp import PushClass, PushState
from wbc_push.estimation import EstimatedState
from wbc_push.locomotion import FAR_FOOT_REASON, Locomotion, LocomotionOutput, Mode
from wbc_push.physics import GRAVITY
from wbc_push.robot import sole_centre, standing_configuration
from wbc_push.types import lateral_sign, other_foot
from wbc_push.wbc.terms import compute_model_terms

PERIOD = 0.002
NO_PUSH = PushState(False, None, PushClass.NONE, 0.0, None)
STANDING_REASON = "capture point outside the support"
OMEGA = math.sqrt(GRAVITY / 0.666)   # ω of the G1's nominal COG height (checked against Locomotion's in `make`)


def _yaw(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class SyntheticRobot:
    """Estimates of the G1 standing at `heading_deg`, from pinocchio model terms; the COG state is set by
    the test (`set_cog`), the soles and the stance move with `follow`."""

    def __init__(self, robot, heading_deg: float = 0.0) -> None:
        self.robot = robot
        self.heading = _yaw(heading_deg)
        q = standing_configuration(robot)
        q[:3] = self.heading @ q[:3]
        q[3:7] = pin.Quaternion(self.heading).coeffs()          # (x, y, z, w): the base turned about z
        self.terms = compute_model_terms(robot.model, None, q, np.zeros(robot.model.nv),
                                         tuple(f.sole_frame for f in robot.feet),
                                         (robot.torso_link, robot.base_link))
        self.frames = {f.name: f.sole_frame for f in robot.feet}
        self.soles = {name: self.terms.contacts[frame].translation.copy() for name, frame in self.frames.items()}
        self.stance: tuple[str, ...] = tuple(self.frames)
        self.settled = True
        self.cog = np.zeros((2, 3))
        self.set_cog(self.terms.com[:2], np.zeros(2))

    def set_cog(self, position: np.ndarray, velocity: np.ndarray, zmp: np.ndarray | None = None) -> None:
        """The Kalman filter's COG state: rows x, y; columns COG, COG rate, ZMP (default: under the COG)."""
        self.cog = np.column_stack([position[:2], velocity[:2], (position if zmp is None else zmp)[:2]])

    def set_capture_point(self, xi: np.ndarray, position: np.ndarray | None = None) -> None:
        """A COG at `position` (default: where the model has it) moving so that its capture point is `xi`."""
        c = self.terms.com[:2] if position is None else np.asarray(position)[:2]
        self.set_cog(c, OMEGA * (np.asarray(xi)[:2] - c))

    def fall_about(self, zmp: np.ndarray, dt: float) -> None:
        """Advance the COG state by `dt` as the LIPM about `zmp`, c̈ = ω² (c − p) (ξ diverges from p)."""
        c, v, p = self.cog[:, 0], self.cog[:, 1], np.asarray(zmp)[:2]
        ch, sh = math.cosh(OMEGA * dt), math.sinh(OMEGA * dt)
        self.set_cog(p + (c - p) * ch + v / OMEGA * sh, (c - p) * OMEGA * sh + v * ch, p)

    def sole_centre(self, foot: str) -> np.ndarray:
        spec = next(f for f in self.robot.feet if f.name == foot)
        return self.soles[foot][:2] + self.heading[:2, :2] @ sole_centre(spec)

    def estimate(self, t: float) -> EstimatedState:
        contacts = {frame: dataclasses.replace(self.terms.contacts[frame], translation=self.soles[name].copy())
                    for name, frame in self.frames.items()}
        terms = dataclasses.replace(self.terms, contacts=contacts)
        weight = self.robot.total_mass * GRAVITY
        return EstimatedState(t, terms.q, terms.v, self.stance, {f: self.soles[f].copy() for f in self.stance}, terms,
                              np.zeros((2, 6)), np.array([0.0, 0.0, weight]), self.cog[:, 2].copy(), self.cog.copy(),
                              np.zeros(2), self.settled, self.heading.copy())

    def follow(self, out: LocomotionOutput, cog: bool = False) -> None:
        """Do what locomotion asked: the swing sole where its reference is, the planned stance on the ground;
        with `cog`, the COG on its reference too."""
        if out.swing is not None:
            self.soles[out.swing.foot] = out.swing.position.copy()
        self.stance = out.stance
        if cog:
            self.set_cog(out.com.position, out.com.velocity, out.zmp)


@pytest.fixture
def make(g1, tasks):
    """(SyntheticRobot, Locomotion) at a heading, with the default task file's gait and stepping (or `stepping`)."""
    def build(heading_deg: float = 0.0, stepping=None) -> tuple[SyntheticRobot, Locomotion]:
        locomotion = Locomotion(g1, tasks.controller.gait, stepping or tasks.controller.stepping, period=PERIOD)
        assert locomotion.omega == pytest.approx(OMEGA)
        return SyntheticRobot(g1, heading_deg), locomotion
    return build


def _run(robot: SyntheticRobot, locomotion: Locomotion, start: int, ticks: int, push: PushState = NO_PUSH,
         follow: bool = True, cog: bool = False, until=None, fall: bool = False
         ) -> list[tuple[float, LocomotionOutput]]:
    """`ticks` updates from tick `start` (t = k·PERIOD); returns (t, output) per tick. `until(t, out)` stops
    early (after that tick). With `fall`, on one foot the COG falls about its sole centre (the LIPM)."""
    outputs = []
    for k in range(start, start + ticks):
        t = k * PERIOD
        out = locomotion.update(robot.estimate(t), push)
        outputs.append((t, out))
        if follow:
            robot.follow(out, cog)
        if fall and len(out.stance) == 1:
            robot.fall_about(robot.sole_centre(out.stance[0]), PERIOD)
        if until is not None and until(t, out):
            break
    return outputs


def _toe(robot: SyntheticRobot, margin: float) -> float:
    """Where the standing support, grown by the stepping margin (`support_margin_m` < 0), ends ahead (x)."""
    foot = robot.robot.feet[0]
    return max(robot.soles[f][0] for f in robot.soles) + float(foot.sole_polygon[:, 0].max()) - margin


def _in_heading_frame(robot: SyntheticRobot, vector: np.ndarray) -> np.ndarray:
    return robot.heading[:2, :2].T @ vector[:2]


def _assert_within_step_limits(robot, tasks, g1, stance_centre, landing, swing):
    """The landing sole centre relative to the stance one, in the heading frame: within the step length, on the
    swing foot's side (the legs do not cross) inside the lateral band."""
    st = tasks.stepping
    dx, dy = _in_heading_frame(robot, landing - stance_centre)
    lateral = lateral_sign(swing) * dy
    assert abs(dx) <= g1.max_step_length + 1e-9
    assert st.long_step_min_width - 1e-9 <= lateral <= st.max_width + 1e-9
    if abs(dx) <= st.wide_until:
        assert lateral >= st.min_width - 1e-9


# --- standing ---------------------------------------------------------------------------------------

def test_standing_with_the_capture_point_inside_the_support_stays_at_rest_over_the_middle_of_the_soles(make, g1,
                                                                                                       tasks):
    robot, locomotion = make()
    # ξ 5 mm inside the support grown by the stepping margin, ahead of the toes: no step, ever
    xi = np.array([_toe(robot, tasks.stepping.support_margin) - 0.005, 0.02])
    robot.set_capture_point(xi)
    outputs = _run(robot, locomotion, 0, 300)
    middle = 0.5 * (robot.sole_centre("left") + robot.sole_centre("right"))
    height = float(np.mean([robot.soles[f][2] for f in robot.soles])) + g1.nominal_cog_height
    for _, out in outputs:
        assert out.mode is Mode.STAND and out.capture is None
        assert out.stance == ("left", "right") and out.swing is None and out.zmp_rate is None
        np.testing.assert_allclose(out.com.position, [*middle, height], atol=1e-12)
        assert not out.com.velocity.any() and not out.com.acceleration.any()
    assert locomotion.capture_steps == [] and locomotion.steps_taken == 0
    assert not locomotion.flags().stepping_soon


def test_a_capture_point_outside_the_support_steps_after_the_trigger_time_and_settles_after_the_step(make, g1,
                                                                                                     tasks):
    robot, locomotion = make()
    st = tasks.stepping
    xi = np.array([_toe(robot, st.support_margin) + 0.005, 0.02])     # 5 mm outside, ahead
    robot.set_capture_point(xi)
    outputs = _run(robot, locomotion, 0, 400)
    modes = [out.mode for _, out in outputs]
    first = modes.index(Mode.CAPTURE_STEP)
    t_step, out = outputs[first]
    # debounced: standing (the trigger running) until trigger_time_s has passed, then the step at once
    assert all(m is Mode.STAND for m in modes[:first])
    assert st.trigger_time - 1e-9 <= t_step - outputs[0][0] < st.trigger_time + PERIOD
    step = out.capture
    assert step is not None and step.reason == STANDING_REASON and step.start_time == t_step
    assert step.swing == other_foot(step.stance) and out.stance == (step.stance,)
    assert out.swing is not None and out.swing.foot == step.swing
    assert step.duration == pytest.approx(st.step_time)
    # the swing lifts from where the sole is, and every landing target of the swing (it follows ξ) is reachable
    stance_centre = robot.sole_centre(step.stance)
    in_air = [(t, o) for t, o in outputs if o.mode is Mode.CAPTURE_STEP]
    for _, o in in_air:
        assert o.stance == (step.stance,) and o.swing.foot == step.swing
        _assert_within_step_limits(robot, tasks, g1, stance_centre, o.capture.target_centre, step.swing)
        assert _in_heading_frame(robot, o.capture.target_centre - stance_centre)[0] > 0.0   # toward ξ
    # after step_time_s: landed, both feet, no swing, the COG target between the feet
    landed = first + len(in_air)
    t_land, out = outputs[landed]
    assert out.mode is Mode.SETTLE and out.stance == ("left", "right") and out.swing is None
    assert st.step_time - 1e-9 <= t_land - t_step < st.step_time + PERIOD
    assert locomotion.steps_taken == 1 and len(locomotion.capture_steps) == 1
    np.testing.assert_allclose(robot.soles[step.swing][:2], locomotion.capture_steps[0].target[:2], atol=1e-6)
    # ξ is inside the new support: the robot stays in SETTLE
    assert all(o.mode is Mode.SETTLE for _, o in outputs[landed:])


def test_no_second_standing_step_within_the_cooldown_after_a_landing(make, tasks):
    robot, locomotion = make()
    st = tasks.stepping
    robot.set_capture_point(np.array([_toe(robot, st.support_margin) + 0.6, 0.0]))   # out of reach of one step
    outputs = _run(robot, locomotion, 0, 500)
    assert len(locomotion.capture_steps) >= 2
    first, second = locomotion.capture_steps[:2]
    t2 = second.start_time
    landing = first.start_time + first.duration
    assert all(o.mode is Mode.SETTLE for t, o in outputs if landing + PERIOD <= t < t2)
    assert st.cooldown - 1e-9 <= t2 - landing < st.cooldown + PERIOD
    # within recent_landing_s of the landing, the last step's stance foot is the one that swings
    assert t2 - landing < st.recent_landing and second.swing == first.stance


@pytest.mark.parametrize(("xi_offset", "steps"), [((0.25, -0.06), True), ((0.0, 0.25), False)])
def test_a_standing_step_starts_with_one_foot_unloaded_only_when_that_foot_is_the_one_to_lift(make, tasks,
                                                                                            xi_offset, steps):
    """A push that loads the left foot and lifts the right off the floor: ξ ahead of the feet is caught by the
    unloaded right foot at once (it is free to go); ξ beyond the loaded left foot's outer edge could only be
    caught by the left foot (the right one would cross it), which carries the robot: no step."""
    robot, locomotion = make()
    _run(robot, locomotion, 0, 5)                             # standing on both feet
    robot.stance = ("left",)
    middle = 0.5 * (robot.sole_centre("left") + robot.sole_centre("right"))
    robot.set_capture_point(middle + np.array(xi_offset))
    outputs = _run(robot, locomotion, 5, 40, follow=False)
    stepped = [o for _, o in outputs if o.mode is Mode.CAPTURE_STEP]
    assert bool(stepped) == steps
    if steps:
        assert stepped[0].capture.swing == "right" and stepped[0].stance == ("left",)
    else:
        assert locomotion.capture_steps == []


def test_a_first_estimate_with_one_foot_not_yet_felt_starts_standing_over_the_legs_soles(make, g1):
    """The first sample may find a foot not yet loaded enough to be felt (no anchor): the standing COG target
    is over the middle of the soles where the leg kinematics put them, as with both felt."""
    robot, felt = make()
    both = felt.update(robot.estimate(0.0), NO_PUSH)
    robot, locomotion = make()
    robot.stance = ("left",)
    out = locomotion.update(robot.estimate(0.0), NO_PUSH)
    assert out.mode is Mode.STAND
    np.testing.assert_allclose(out.com.position, both.com.position, atol=1e-12)


# --- walking ----------------------------------------------------------------------------------------

def test_a_walk_starts_once_settled_plays_its_pattern_and_ends_standing(make, tasks):
    robot, locomotion = make()
    g = tasks.gait
    _run(robot, locomotion, 0, 1)
    locomotion.walk(2)
    assert locomotion.flags().walking            # asked for: the push monitor and the regulator know
    robot.settled = False
    assert [o.mode for _, o in _run(robot, locomotion, 1, 5, follow=False)] == [Mode.STAND] * 5
    robot.settled = True
    start = {f: robot.sole_centre(f) for f in robot.soles}
    start_soles = {f: p.copy() for f, p in robot.soles.items()}
    outputs = _run(robot, locomotion, 6, 3000, cog=True, until=lambda t, o: o.mode is Mode.STAND)
    t0 = outputs[0][0]
    assert outputs[0][1].mode is Mode.WALK                             # at the next update
    walking = [(t, o) for t, o in outputs if o.mode is Mode.WALK]
    assert all(o.zmp_rate is not None for _, o in walking)
    # the pattern: both feet, then each swing with the other foot in stance; feet side by side: left first
    phases = [(o.stance, None if o.swing is None else o.swing.foot) for _, o in walking]
    sequence = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    both = (("left", "right"), None)
    assert sequence == [both, (("right",), "left"), both, (("left",), "right"), both, (("right",), "left"), both]
    assert phases.count((("right",), "left")) == 2 * round(g.single_support / PERIOD)
    # the first swing lifts from the left sole and lands a step ahead of the right foot, at the gait's width
    first_swing = [o.swing for _, o in walking if o.swing is not None and o.swing.foot == "left"]
    first_swing = first_swing[: round(g.single_support / PERIOD)]
    offset = start["left"] - start_soles["left"][:2]                   # sole centre from the sole frame
    assert first_swing[0].position == pytest.approx(start_soles["left"], abs=1e-4)
    landing = np.array([start["right"][0] + g.step_length, 0.5 * (start["left"][1] + start["right"][1])
                        + 0.5 * g.step_width])
    assert first_swing[-1].position[:2] == pytest.approx(landing - offset, abs=1e-4)
    assert first_swing[-1].position[2] == pytest.approx(start_soles["left"][2], abs=1e-4)
    # it ends standing after the pattern: 2 steps and the closing one, the feet side by side 2 steps ahead
    t_end, end = outputs[-1]
    assert end.mode is Mode.STAND and not locomotion.walking and locomotion.steps_taken == 3
    duration = (g.initial_hold + g.initial_double_support + 3 * g.single_support + 2 * g.double_support
                + g.final_double_support)
    assert duration - 1e-9 <= t_end - t0 < duration + PERIOD
    for foot in robot.soles:
        moved = robot.sole_centre(foot) - start[foot]
        assert moved == pytest.approx([2 * g.step_length, 0.0], abs=1e-4)
    assert abs(robot.sole_centre("left")[1] - robot.sole_centre("right")[1]) == pytest.approx(g.step_width, abs=1e-4)
    middle = 0.5 * (robot.sole_centre("left") + robot.sole_centre("right"))
    assert end.com.position[:2] == pytest.approx(middle, abs=1e-3) and np.linalg.norm(end.com.velocity) < 3e-3


def _walk_stopped(make, stop_after_steps: int | None, n_steps: int = 8):
    """A walk of `n_steps` (the COG on its reference), stopped in the single support after `stop_after_steps`
    steps (None: not stopped), until it stands; (robot, locomotion, outputs)."""
    robot, locomotion = make()
    _run(robot, locomotion, 0, 1)
    locomotion.walk(n_steps)
    k, asked, outputs = 1, False, []
    while locomotion.mode is not Mode.STAND or k < 10:
        out = locomotion.update(robot.estimate(k * PERIOD), NO_PUSH)
        robot.follow(out, cog=True)
        outputs.append(out)
        k += 1
        if stop_after_steps is not None and not asked and out.swing is not None \
                and locomotion.steps_taken == stop_after_steps:
            locomotion.stop_walking()          # asked in a single support: it acts at the double support after
            asked = True
        assert k < 20000
    return robot, locomotion, outputs


def _largest_changes(outputs) -> tuple[float, float]:
    """The largest per-tick change of the COG reference's position and of its velocity."""
    com = np.array([o.com.position[:2] for o in outputs])
    vel = np.array([o.com.velocity[:2] for o in outputs])
    return tuple(float(np.linalg.norm(np.diff(a, axis=0), axis=1).max()) for a in (com, vel))


@pytest.mark.parametrize("stop_after_steps", [0, 1, 3])
def test_a_stop_ends_the_walk_at_its_next_double_support_with_the_closing_step_and_no_jump(make, tasks,
                                                                                           stop_after_steps):
    g = tasks.gait
    robot, locomotion, outputs = _walk_stopped(make, stop_after_steps)
    assert locomotion.steps_taken == stop_after_steps + 2     # the swing under way, then the closing step
    assert not locomotion.walking
    # the feet side by side at the gait's width, the COG at rest between them
    left, right = robot.sole_centre("left"), robot.sole_centre("right")
    assert left[0] == pytest.approx(right[0], abs=1e-4) and left[1] - right[1] == pytest.approx(g.step_width, abs=1e-4)
    end = outputs[-1]
    assert end.com.position[:2] == pytest.approx(0.5 * (left + right), abs=2e-3)
    assert np.linalg.norm(end.com.velocity) < 3e-3
    # the references move on without a jump: no per-tick change beyond the whole walk's own largest
    _, _, whole = _walk_stopped(make, None)
    for changed, walked in zip(_largest_changes(outputs), _largest_changes(whole), strict=True):
        assert changed <= 1.05 * walked


def test_a_stop_before_a_walk_starts_drops_it(make):
    robot, locomotion = make()
    _run(robot, locomotion, 0, 1)
    locomotion.walk(4)
    locomotion.stop_walking()
    assert not locomotion.walking
    assert all(o.mode is Mode.STAND for _, o in _run(robot, locomotion, 1, 200))


def _walk_to(robot, locomotion, n_steps: int, swing_share: float) -> tuple[int, LocomotionOutput]:
    """Stand one tick, ask for a walk of `n_steps` and follow it (the COG on its reference) until `swing_share`
    of its first single support; returns the next tick and the last output."""
    _run(robot, locomotion, 0, 1)
    locomotion.walk(n_steps)
    outputs = _run(robot, locomotion, 1, 5000, cog=True, until=lambda t, o: o.swing is not None)
    phase = locomotion.gait.pattern.phase_at(outputs[-1][0] - locomotion.gait.t0)
    k = 1 + len(outputs)
    lead = round(swing_share * phase.duration / PERIOD) - 1
    outputs = _run(robot, locomotion, k, lead, cog=True)
    return k + lead, outputs[-1][1]


def _pushed_walk(robot, locomotion, k: int, push: PushState, kick: np.ndarray, ticks: int,
                 until=None) -> list[tuple[float, LocomotionOutput, bool, np.ndarray]]:
    """Walk on with the estimate `kick` (m/s) faster than the pattern (the COG on its reference otherwise),
    under `push`; per tick (t, output, whether ξ was outside the support: the step trigger running, the
    estimate's ξ)."""
    outputs = []
    for j in range(k, k + ticks):
        est = robot.estimate(j * PERIOD)
        out = locomotion.update(est, push)
        xi = est.com[:2] + est.com_velocity[:2] / OMEGA
        outputs.append((j * PERIOD, out, locomotion.flags().stepping_soon, xi))
        robot.follow(out, cog=True)
        robot.cog[:, 1] += kick
        if until is not None and until(out):
            break
    return outputs


def test_a_push_while_walking_steps_resumes_after_the_landing_and_walks_on_once_at_rest(make, tasks):
    robot, locomotion = make()
    st = tasks.stepping
    k, last = _walk_to(robot, locomotion, 4, 0.2)
    swing = last.swing.foot
    planned = locomotion.gait.pattern.footsteps[0].position
    goal = 0.5 * (locomotion.gait.pattern.footsteps[-1].position + locomotion.gait.pattern.footsteps[-2].position)
    # pushed from behind: the estimate runs 0.5 m/s ahead of the pattern, ξ 13 cm ahead of the plan's
    push = PushState(True, 0.0, PushClass.BACK, 0.06, k * PERIOD)
    outputs = _pushed_walk(robot, locomotion, k, push, np.array([0.5, 0.0]), 100,
                           until=lambda o: o.mode is Mode.CAPTURE_STEP)
    t_step, out, _, _ = outputs[-1]
    out_since = next(t for t, _, soon, _ in outputs if soon)
    assert all(o.mode is Mode.WALK for _, o, _, _ in outputs[:-1])
    assert out.mode is Mode.CAPTURE_STEP and st.trigger_time - 1e-9 <= t_step - out_since < st.trigger_time + PERIOD
    step = out.capture
    assert step.reason == "back push while walking"
    assert step.swing == swing and out.stance == (other_foot(swing),) and out.swing.foot == swing
    np.testing.assert_allclose(step.planned_centre, planned)
    assert step.extension > 0.0                              # a push from behind: it lands beyond the plan
    assert locomotion.gait is None and locomotion.walking is False
    # the swing, then RESUME on both feet; the estimate keeps its state until the landing
    k = round(t_step / PERIOD) + 1
    outputs = _run(robot, locomotion, k, 400, until=lambda t, o: o.mode is not Mode.CAPTURE_STEP)
    t_land, out = outputs[-1]
    assert out.mode is Mode.RESUME and out.stance == ("left", "right") and out.swing is None
    assert t_land - step.start_time == pytest.approx(step.duration, abs=PERIOD)
    # not yet at rest (1.5x the rest speed) for 0.2 s, then at rest (half of it): the walk resumes rest_time_s
    # after the COG came to rest, not before
    target = out.com.position
    k = round(t_land / PERIOD) + 1
    robot.set_cog(target, np.array([1.5 * st.resume_rest_velocity, 0.0]))
    assert all(o.mode is Mode.RESUME for _, o in _run(robot, locomotion, k, 100, follow=False))
    robot.set_cog(target, np.array([0.5 * st.resume_rest_velocity, 0.0]))
    rest_from = (k + 100) * PERIOD
    outputs = _run(robot, locomotion, k + 100, 1000, until=lambda t, o: o.mode is Mode.WALK)
    t_walk, out = outputs[-1]
    assert out.mode is Mode.WALK and all(o.mode is Mode.RESUME for _, o in outputs[:-1])
    assert st.rest_time - 1e-9 <= t_walk - rest_from <= st.rest_time + 2 * PERIOD
    # the rest of the walk goes to the first walk's goal along the heading from where the capture step landed
    # (beyond the plan: fewer steps than the four left, none longer than the gait's), on the feet's own line
    # (side steps onto the goal's line come after it), and closes with the feet side by side there
    steps = locomotion.gait.pattern.footsteps
    assert 1 + 1 <= len(steps) <= 4 + 1 and len(locomotion.capture_steps) == 1
    line = 0.5 * (robot.sole_centre("left")[1] + robot.sole_centre("right")[1])
    np.testing.assert_allclose(0.5 * (steps[-1].position + steps[-2].position), [goal[0], line], atol=1e-6)
    landed = {f: robot.sole_centre(f) for f in ("left", "right")}
    for step in steps[:-1]:
        assert step.position[0] - landed[other_foot(step.side)][0] <= tasks.gait.step_length + 1e-9
        landed[step.side] = step.position


def test_a_walk_that_ends_off_its_goal_side_steps_on_to_it_once(make, tasks):
    """The walk's goal is 0.12 m to the left of where its pattern ends (as a side push's step adjustment leaves
    it): when the pattern ends the robot side steps onto the goal's line, then stands; a second end off the
    goal starts nothing more."""
    robot, locomotion = make()
    k, _ = _walk_to(robot, locomotion, 2, 0.1)
    goal = locomotion._walk_goal + robot.heading[:2, :2] @ np.array([0.0, 0.12])
    locomotion._walk_goal = goal.copy()
    outputs = _run(robot, locomotion, k, 20000, cog=True, until=lambda t, o: o.mode is Mode.STAND)
    assert outputs[-1][1].mode is Mode.STAND and locomotion.walking          # ... with the side steps asked for
    outputs = _run(robot, locomotion, k + len(outputs), 20000, cog=True,
                   until=lambda t, o: o.mode is Mode.STAND and not locomotion.walking)
    steps = [o for _, o in outputs if o.swing is not None]
    assert steps and outputs[-1][1].mode is Mode.STAND and not locomotion.walking
    middle = 0.5 * (robot.sole_centre("left") + robot.sole_centre("right"))
    assert float(np.linalg.norm(middle - goal)) <= tasks.gait.goal_tolerance
    locomotion._walk_goal = goal + np.array([0.0, 0.3])                     # off again: once per walk
    assert all(o.mode is Mode.STAND for _, o in _run(robot, locomotion, k + 40000, 200, cog=True))


def test_a_capture_step_at_heading_60_is_the_one_at_heading_0_turned_about_the_stance_foot(make, tasks):
    steps = {}
    for heading in (0.0, 60.0):
        robot, locomotion = make(heading)
        R = robot.heading[:2, :2]
        # ξ ahead of the toes and to the left, in the heading frame; the COG where the model has it
        xi = robot.terms.com[:2] + R @ np.array([0.16, 0.06])
        robot.set_capture_point(xi)
        outputs = _run(robot, locomotion, 0, 200)
        swings = [o.swing.position for _, o in outputs if o.swing is not None]
        steps[heading] = (robot, locomotion.capture_steps[0], np.array(swings))
    (level, a, swing_a), (turned, b, swing_b) = steps[0.0], steps[60.0]
    R = turned.heading[:2, :2]
    assert (b.swing, b.stance, b.reason, b.start_time, b.duration) == (a.swing, a.stance, a.reason, a.start_time,
                                                                       a.duration)
    stance_a, stance_b = level.sole_centre(a.stance), turned.sole_centre(b.stance)
    np.testing.assert_allclose(stance_b, R @ stance_a, atol=1e-9)       # (the robot is turned about the origin)
    np.testing.assert_allclose(b.target_centre - stance_b, R @ (a.target_centre - stance_a), atol=1e-9)
    np.testing.assert_allclose(b.forward, R[:, 0], atol=1e-12)
    assert swing_a.shape == swing_b.shape and len(swing_a) > 0
    np.testing.assert_allclose(swing_b, swing_a @ turned.heading.T, atol=1e-9)


@pytest.mark.parametrize("heading", [60.0, -135.0])
def test_the_standing_cog_target_at_any_heading_is_over_the_middle_of_the_soles(make, g1, heading):
    # (the sole centre's offset from the sole frame was added along world x: 35 mm off at heading 60°)
    robot, locomotion = make(heading)
    out = locomotion.update(robot.estimate(0.0), NO_PUSH)
    middle = 0.5 * (robot.sole_centre("left") + robot.sole_centre("right"))
    np.testing.assert_allclose(out.com.position[:2], middle, atol=1e-9)
    level = make()[1].update(SyntheticRobot(g1).estimate(0.0), NO_PUSH)
    assert out.com.position[2] == pytest.approx(level.com.position[2], abs=1e-9)


# --- what the seeded closed-loop trials of tests/test_stepping.py found, as decisions --------------------

def test_after_a_long_standing_step_the_far_foot_steps_in_and_the_cog_target_recentres(make, tasks):
    robot, locomotion = make()
    st, g = tasks.stepping, tasks.gait
    robot.set_capture_point(np.array([_toe(robot, st.support_margin) + 0.6, 0.0]))
    outputs = _run(robot, locomotion, 0, 400, until=lambda t, o: o.mode is Mode.SETTLE)
    first = locomotion.capture_steps[0]
    assert _in_heading_frame(robot, first.target_centre - robot.sole_centre(first.stance))[0] > st.far_foot_beyond
    # landed: the COG comes to rest where the landing put its target
    t_land, out = outputs[-1]
    robot.set_cog(out.com.position, np.zeros(2))
    k = round(t_land / PERIOD) + 1
    outputs = _run(robot, locomotion, k, 400, until=lambda t, o: o.mode is Mode.SETTLE and o.capture is None
                   and len(locomotion.capture_steps) == 2)
    far = locomotion.capture_steps[1]
    assert far.reason == FAR_FOOT_REASON and far.swing == first.stance
    assert st.far_foot_after - 1e-9 <= far.start_time - (first.start_time + first.duration) \
        < st.far_foot_after + PERIOD
    assert all(o.mode is Mode.FAR_FOOT_STEP for t, o in outputs if far.start_time <= t < far.start_time + far.duration)
    # the rear foot comes up beside the front one, at least the gait's width beside it
    split = _in_heading_frame(robot, robot.sole_centre("left") - robot.sole_centre("right"))
    assert abs(split[0]) <= st.far_foot_beyond and split[1] >= g.step_width - 1e-6
    # SETTLE, feet side by side: the COG target stays until recentre_after_s, then closes on the feet's middle
    t_land, out = outputs[-1]
    held = out.com.position.copy()
    middle = 0.5 * (robot.sole_centre("left") + robot.sole_centre("right"))
    robot.set_cog(held, np.zeros(2))
    k = round(t_land / PERIOD) + 1
    outputs = _run(robot, locomotion, k, round((st.recentre_after + 6 * st.recentre_time) / PERIOD), follow=False)
    assert all(o.mode is Mode.SETTLE for _, o in outputs)
    times = np.array([t for t, _ in outputs])
    position = np.array([o.com.position for _, o in outputs])
    velocity = np.array([o.com.velocity for _, o in outputs])
    waiting = times < t_land + st.recentre_after - 1e-9
    assert waiting.any() and np.abs(position[waiting] - held).max() < 1e-12
    gap = np.linalg.norm(position[~waiting, :2] - middle, axis=1)
    assert np.all(np.diff(gap) < 0.0) and gap[-1] < 0.01 * np.linalg.norm(held[:2] - middle)
    assert np.abs(position[:, 2] - held[2]).max() < 1e-12                          # at the same height
    # the velocity reference is the target's rate (what the COG task feeds forward)
    rate = np.gradient(position[~waiting, :2], PERIOD, axis=0)
    np.testing.assert_allclose(velocity[~waiting, :2][1:-1], rate[1:-1], atol=1e-4)


@pytest.mark.parametrize(("offset", "corrected"), [(0.005, False), (0.02, True)])
def test_a_walking_foot_that_lands_off_its_plan_moves_the_rest_of_the_walk_under_it(make, tasks, offset, corrected):
    robot, locomotion = make()
    assert (offset > tasks.gait.landing_tolerance) == corrected
    k, _ = _walk_to(robot, locomotion, 2, 0.5)
    gait = locomotion.gait
    first = next(p for p in gait.pattern.phases if p.swing is not None)
    end = gait.t0 + first.start + first.duration
    # follow the swing to its last tick; then the foot is found `offset` beside where it was to land
    outputs = _run(robot, locomotion, k, 1000, cog=True, until=lambda t, o: t + PERIOD > end - 1e-9)
    assert outputs[-1][1].swing is not None and outputs[-1][1].swing.foot == first.swing
    moved = np.array([0.0, offset, 0.0])
    robot.soles[first.swing] = robot.soles[first.swing] + moved
    next_stance = next(p for p in gait.pattern.phases if p.start > first.start and p.stance == (first.swing,))
    middle = gait.t0 + next_stance.start + 0.5 * next_stance.duration
    k += len(outputs)
    outputs = _run(robot, locomotion, k, round(middle / PERIOD) - k + 1, cog=True)
    assert outputs[-1][1].stance == (first.swing,)
    corrections = [a for a in gait.adjustments if a.t0 == a.t1]
    assert bool(corrections) == corrected
    zmp = outputs[-1][1].zmp          # in the middle of the next single support on that foot
    centre = robot.sole_centre(first.swing)
    if corrected:
        (correction,) = corrections
        np.testing.assert_allclose(correction.delta, moved[:2], atol=1e-6)
        assert zmp == pytest.approx(centre, abs=1e-6)            # under the foot where it is
    else:
        assert zmp == pytest.approx(centre - moved[:2], abs=1e-6)  # where it was planned, within the tolerance


@pytest.mark.parametrize(("kick", "steps"), [(0.1, False), (0.5, True)])
def test_a_walking_push_that_moves_the_capture_step_less_than_the_replan_tolerance_is_left_to_the_pattern(
        make, tasks, kick, steps):
    """Late in a swing (75 %) the pattern's own capture point is already off the stance foot (its sway): a push
    toward the swing side takes ξ out of the support at once, but a small one moves the capture step less than
    `replan_tolerance_m` and the walk goes on; a large one gets the step."""
    robot, locomotion = make()
    k, last = _walk_to(robot, locomotion, 4, 0.75)
    side = lateral_sign(last.swing.foot)
    push = PushState(True, 90.0 * side, PushClass.SIDE, 0.06, k * PERIOD)
    outputs = _pushed_walk(robot, locomotion, k, push, np.array([0.0, side * kick]), 40)
    assert all(soon for _, o, soon, _ in outputs if o.mode is Mode.WALK)   # ξ outside the support throughout
    stepped = [o for _, o, _, _ in outputs if o.mode is Mode.CAPTURE_STEP]
    assert bool(stepped) == steps
    if steps:
        assert stepped[0].capture.reason == "side push while walking" and stepped[0].capture.swing == last.swing.foot
    else:
        assert all(o.mode is Mode.WALK for _, o, _, _ in outputs) and locomotion.capture_steps == []


@pytest.mark.parametrize("toward", ["stance", "swing"])
def test_a_sideways_dcm_error_moves_the_walking_landing_within_the_legs_band(make, tasks, toward):
    """No push detected, the DCM off the pattern's sideways (the estimate 0.1 m/s faster toward one side):
    `adjust_after_s` into the swing, its landing moves toward the error; toward the stance foot no nearer than
    `min_width_m`."""
    robot, locomotion = make()
    st, g = tasks.stepping, tasks.gait
    k, last = _walk_to(robot, locomotion, 4, 0.02)
    swing = last.swing.foot
    gait = locomotion.gait
    phase_index, phase = next((i, p) for i, p in enumerate(gait.pattern.phases) if p.swing is not None)
    outward = 1.0 if toward == "swing" else -1.0
    kick = np.array([0.0, lateral_sign(swing) * outward * 0.1])
    outputs = _pushed_walk(robot, locomotion, k, NO_PUSH, kick, 400, until=lambda o: o.swing is None)
    assert all(o.mode is Mode.WALK for _, o, _, _ in outputs) and locomotion.capture_steps == []
    (adjustment,) = [a for a in gait.adjustments if a.phase_index == phase_index]
    assert adjustment.t0 == pytest.approx(phase.start + st.adjust_after, abs=PERIOD)
    assert adjustment.delta[0] == pytest.approx(0.0, abs=1e-12)
    landed = robot.sole_centre(swing)
    width = lateral_sign(swing) * float(landed[1] - robot.sole_centre(other_foot(swing))[1])
    if toward == "swing":
        assert g.step_width < width <= st.max_width
    else:
        assert width == pytest.approx(st.min_width, abs=1e-4)       # the legs' limit, not the DCM's wish


@pytest.mark.parametrize("memory", [0.0, 0.3])
def test_a_walking_capture_step_after_the_push_state_cleared_needs_the_push_memory(make, tasks, memory):
    """The slow walk's case: CMP − ZMP falls back when the push ends, and ξ crosses the toe only after that.
    Within `walking_push_memory_s` of the push state clearing that still starts a capture step; without a
    memory (the default gait's) the walk is left to the pattern."""
    # (the support grown by 2 cm: early in a swing the pattern's own ξ is within 2 cm of the stance toe, and
    # the case here is a push that takes it out only after the push state cleared)
    stepping = dataclasses.replace(tasks.stepping, walking_push_memory=memory, support_margin=-0.02)
    robot, locomotion = make(stepping=stepping)
    k, last = _walk_to(robot, locomotion, 4, 0.1)
    push = PushState(True, 0.0, PushClass.BACK, 0.06, k * PERIOD)
    during = _pushed_walk(robot, locomotion, k, push, np.zeros(2), 10)
    assert not any(soon for _, _, soon, _ in during)               # pushed, ξ still on the stance foot
    t_clear = (k + 10) * PERIOD
    outputs = _pushed_walk(robot, locomotion, k + 10, NO_PUSH, np.array([0.4, 0.0]), 100)
    stance = other_foot(last.swing.foot)
    toe = robot.soles[stance][0] + float(robot.robot.feet[0].sole_polygon[:, 0].max()) - tasks.stepping.support_margin
    beyond = [t for t, o, _, xi in outputs if o.mode is Mode.WALK and xi[0] > toe]
    assert beyond and beyond[0] - t_clear < 0.1                     # ξ past the stance toe soon after it cleared
    steps = locomotion.capture_steps
    if memory:
        (step,) = steps
        assert t_clear < step.start_time <= t_clear + memory and step.reason == "back push while walking"
        assert step.swing == last.swing.foot
    else:
        assert steps == [] and all(o.mode is Mode.WALK for _, o, _, _ in outputs)


def test_a_walk_resumes_from_a_wide_stance_only_once_the_far_foot_has_stepped_in(make, tasks):
    """A side push while walking: its capture step lands wider than `resume_max_width_m`. At rest, the foot
    farther from ξ steps in first (to the gait's width at least), then the walk resumes."""
    robot, locomotion = make()
    st, g = tasks.stepping, tasks.gait
    k, last = _walk_to(robot, locomotion, 4, 0.2)
    side = lateral_sign(last.swing.foot)
    push = PushState(True, 90.0 * side, PushClass.SIDE, 0.06, k * PERIOD)
    outputs = _pushed_walk(robot, locomotion, k, push, np.array([0.0, side * 0.5]), 200,
                           until=lambda o: o.mode is Mode.CAPTURE_STEP)
    k = round(outputs[-1][0] / PERIOD) + 1
    outputs = _run(robot, locomotion, k, 400, until=lambda t, o: o.mode is not Mode.CAPTURE_STEP, fall=True)
    (step,) = locomotion.capture_steps
    assert step.reason == "side push while walking" and outputs[-1][1].mode is Mode.RESUME
    width = abs(_in_heading_frame(robot, robot.sole_centre("left") - robot.sole_centre("right"))[1])
    assert width > st.resume_max_width
    t_land, out = outputs[-1]
    robot.set_cog(out.com.position, np.zeros(2))
    k = round(t_land / PERIOD) + 1
    outputs = _run(robot, locomotion, k, 2000, until=lambda t, o: o.mode is Mode.WALK)
    assert outputs[-1][1].mode is Mode.WALK
    far = locomotion.capture_steps[1]
    assert far.reason == FAR_FOOT_REASON and far.swing == step.stance
    assert st.far_foot_after - 1e-9 <= far.start_time - (step.start_time + step.duration) < st.far_foot_after + PERIOD
    width = abs(_in_heading_frame(robot, robot.sole_centre("left") - robot.sole_centre("right"))[1])
    assert g.step_width - 1e-6 <= width <= st.resume_max_width
    # the walk starts only after the far foot's landing and rest_time_s at rest
    assert outputs[-1][0] - (far.start_time + far.duration) >= st.rest_time - 1e-9


def test_a_walk_starts_from_a_long_stance_whose_rear_foot_is_not_felt_with_that_foot_first(make, tasks):
    """After a long capture step the COG rests over the front foot and the rear one carries too little to be
    felt (no anchor): the walk that resumes starts all the same, the rear foot placed by the leg kinematics,
    and it is the rear foot that swings first (a walk that waited for both feet never started)."""
    robot, locomotion = make()
    _run(robot, locomotion, 0, 1)
    robot.soles["right"] = robot.soles["right"] + np.array([0.28, 0.0, 0.0])    # the right foot 0.28 m ahead
    robot.stance = ("right",)                                                    # only the front foot felt
    robot.set_cog(np.array([robot.sole_centre("right")[0] - 0.03, 0.0]), np.zeros(2))
    locomotion.walk(3)
    outputs = _run(robot, locomotion, 1, 2000, cog=True, until=lambda t, o: o.swing is not None)
    assert outputs[0][1].mode is Mode.WALK                     # at the next update, with one foot felt
    first_swing = outputs[-1][1].swing
    assert first_swing is not None and first_swing.foot == "left"
    assert first_swing.position[0] == pytest.approx(robot.soles["left"][0], abs=1e-3)   # lifted where it stood
