"""Stepping laws (9), (10), the delay-aware target and step limits, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbc_push.stepping import (
    StepController,
    StepLimits,
    capture_step,
    delay_aware_target,
    limit_step,
    orbital_energy,
)

G = 9.81


def test_orbital_energy_by_hand():
    # ½·0.4² − 9.81/(2·0.8)·0.1² = 0.08 − 0.0613125
    assert orbital_energy(0.1, 0.4, 0.0, 0.8) == pytest.approx(0.08 - 0.0613125)


def test_capture_step_zeroes_the_energy():
    x, xd, z0 = 0.02, 0.3, 0.66
    p = capture_step(x, xd, z0)
    assert p == pytest.approx(0.02 + 0.3 * math.sqrt(0.66 / G))
    assert orbital_energy(x, xd, p, z0) == pytest.approx(0.0, abs=1e-12)


def test_delay_aware_target_matches_a_lipm_rollout():
    """Roll the LIPM out about support p for T: the capture point it reaches is ξ_td."""
    z0, p, T = 0.66, 0.0, 0.25
    omega = math.sqrt(G / z0)
    x, xd = 0.03, 0.25
    xi = x + xd / omega
    dt = 1e-5
    for _ in range(round(T / dt)):
        xdd = omega**2 * (x - p)
        xd += xdd * dt
        x += xd * dt
    rolled = x + xd / omega
    assert delay_aware_target(np.array([xi]), np.array([p]), omega, T)[0] == pytest.approx(rolled, rel=1e-3)


def test_step_limits_respected_and_no_crossing():
    limits = StepLimits(max_length=0.3, min_width=0.15, max_width=0.35)
    stance = np.array([0.0, -0.1])  # right foot; the left one swings (+1)
    assert limit_step(np.array([0.8, 0.05]), stance, +1.0, limits) == pytest.approx([0.3, 0.05])
    # a target across the stance foot is pulled back to the minimum width on the swing side
    assert limit_step(np.array([0.1, -0.3]), stance, +1.0, limits) == pytest.approx([0.1, 0.05])
    assert limit_step(np.array([0.1, 0.5]), stance, +1.0, limits) == pytest.approx([0.1, 0.25])


def test_long_steps_may_land_closer_in_line_with_the_stance_foot():
    limits = StepLimits(max_length=0.4, min_width=0.16, max_width=0.45, long_min_width=0.08, wide_until=0.17,
                        long_from=0.25)
    stance = np.array([0.0, 0.12])  # left foot; the right one swings (-1)
    # side by side the feet keep the full minimum; a long step lands up to 8 cm beside the stance foot
    assert limit_step(np.array([0.1, 0.1]), stance, -1.0, limits) == pytest.approx([0.1, -0.04])
    assert limit_step(np.array([0.35, 0.1]), stance, -1.0, limits) == pytest.approx([0.35, 0.04])
    assert limit_step(np.array([-0.3, 0.1]), stance, -1.0, limits) == pytest.approx([-0.3, 0.04])
    # linear in between, and never across the stance foot
    assert limits.lateral_minimum(0.21) == pytest.approx(0.12)
    assert limit_step(np.array([0.35, 0.3]), stance, -1.0, limits)[1] == pytest.approx(0.04)
    assert StepLimits(0.4, 0.16, 0.45).lateral_minimum(0.4) == 0.16


def test_lateral_only_retarget_keeps_the_landing_x():
    omega = math.sqrt(G / 0.66)
    offsets = {"left": np.array([0.035, 0.0]), "right": np.array([0.035, 0.0])}
    sc = StepController(omega, StepLimits(0.4, 0.16, 0.45, 0.08, 0.17, 0.25), 0.35, offsets)
    soles = {"left": np.array([0.0, 0.12, 0.0]), "right": np.array([0.0, -0.12, 0.0])}
    step = sc.plan(0.0, np.array([0.0, 0.0, 0.66]), np.array([0.5, 0.0, 0.0]), soles, swing="right")
    # later in the swing the COG drifts toward the stance side: the landing point follows it sideways
    com, velocity = np.array([0.1, 0.05, 0.66]), np.array([0.5, 0.1, 0.0])
    full = sc.retarget(step, 0.3, com, velocity, soles["left"])
    lateral = sc.retarget(step, 0.3, com, velocity, soles["left"], lateral_only=True)
    assert lateral.target_centre[0] == pytest.approx(step.target_centre[0])
    assert lateral.target[0] == pytest.approx(step.target[0])
    assert lateral.target_centre[1] > step.target_centre[1] + 0.01
    # still within the lateral band for the kept fore-aft distance
    stance_centre = soles["left"][:2] + offsets["left"]
    dx = lateral.target_centre[0] - stance_centre[0]
    assert stance_centre[1] - lateral.target_centre[1] >= sc.limits.lateral_minimum(dx) - 1e-9
    assert full.target_centre[0] != pytest.approx(step.target_centre[0])


def test_a_step_with_its_own_width_keeps_it_at_any_length_and_when_retargeted():
    omega = math.sqrt(G / 0.66)
    offsets = {"left": np.zeros(2), "right": np.zeros(2)}
    sc = StepController(omega, StepLimits(0.4, 0.16, 0.45, 0.08, 0.17, 0.25), 0.35, offsets)
    soles = {"left": np.array([0.3, 0.12, 0.0]), "right": np.array([0.0, -0.12, 0.0])}
    com, velocity = np.array([0.3, 0.1, 0.66]), np.zeros(3)   # at rest, inside the left foot: ξ_td beside it
    band = sc.plan(0.0, com, velocity, soles, swing="right")
    wide = sc.plan(0.0, com, velocity, soles, swing="right", min_width=0.237)
    assert 0.12 - band.target_centre[1] == pytest.approx(0.16)
    assert 0.12 - wide.target_centre[1] == pytest.approx(0.237) and wide.min_width == 0.237
    # a long step would have the band's 8 cm; this one keeps its width, also when its landing follows ξ
    moving = np.array([1.0, 0.0, 0.0])
    assert 0.12 - sc.plan(0.0, com, moving, soles, swing="right").target_centre[1] == pytest.approx(0.08)
    retargeted = sc.retarget(wide, 0.1, com, moving, soles["left"])
    assert retargeted.target_centre[0] > 0.6 and 0.12 - retargeted.target_centre[1] == pytest.approx(0.237)


def test_the_swing_foot_is_the_one_whose_step_captures():
    """Wide stance, the COG over the left foot, ξ a little behind the support and left of the middle: the
    side rule alone lifts the left foot (ξ_td about the right foot is out of reach, 0.4 m beyond the widest
    step); the right foot's step lands where ξ_td is."""
    omega = math.sqrt(G / 0.66)
    limits = StepLimits(0.4, 0.16, 0.45, 0.08, 0.17, 0.25)
    centres = {"left": np.array([0.67, 0.313]), "right": np.array([0.565, -0.116])}
    xi = np.array([0.531, 0.15])
    choosing = StepController(omega, limits, 0.35, {}, swing_choice_margin=0.02)
    assert choosing.capture_error(xi, centres, "left", 0.35) > 0.3
    assert choosing.capture_error(xi, centres, "right", 0.35) < choosing.capture_error(xi, centres, "left", 0.35)
    assert choosing.choose_swing(xi, centres, 0.35) == "right"
    # without the capture test (infinite margin): the foot on the side ξ is heading to
    assert StepController(omega, limits, 0.35, {}).choose_swing(xi, centres, 0.35) == "left"
    # a push straight to the left from a symmetric stance: the left foot steps out either way
    symmetric = {"left": np.array([0.0, 0.12]), "right": np.array([0.0, -0.12])}
    assert choosing.choose_swing(np.array([0.0, 0.2]), symmetric, 0.35) == "left"


def test_a_capture_step_saves_a_push_that_ankle_and_hip_cannot(g1, tasks):
    from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial

    push = PushRequest("pelvis", 0.0, 0.45, 0.1)
    stepping = run_trial(TrialSpec(variant="full", push=push, duration=4.0), g1, tasks)
    standing = run_trial(TrialSpec(variant="no-stepping", push=push, duration=4.0), g1, tasks)
    assert standing.fell
    assert not stepping.fell and stepping.metrics["steps_taken"] >= 1
    assert push.dv > stepping.metrics["bound_dv0_mps"]  # beyond what the feet alone can capture


def test_a_walking_back_push_lengthens_the_step(g1, tasks):
    from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial

    result = run_trial(TrialSpec(gait="walk", steps=4, phase=0.5, push=PushRequest("pelvis", 0.0, 0.2, 0.1)),
                       g1, tasks)
    assert not result.fell
    assert result.metrics["step_extension_m"] > 0.02


@pytest.mark.slow
def test_a_small_swing_side_push_late_in_a_walking_step_leaves_the_walk_to_the_pattern(g1, tasks):
    # One trial at one tuned push (and seed): slow. The decision, on synthetic estimates, in test_locomotion.py:
    # test_a_walking_push_that_moves_the_capture_step_less_than_the_replan_tolerance_is_left_to_the_pattern
    # The pattern's own capture point runs ahead of its next footstep: compared with that footstep, a capture
    # step from the pushed state looked 8 cm off for a push of 0.08 m/s and stopped the walk (then fell in
    # the resumed walk). Compared with the capture step from the pattern's state, the push moves it ~4 cm.
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    run = TrialRun(TrialSpec(gait="walk", steps=4, phase=0.75, push=PushRequest("pelvis", 90.0, 0.08, 0.1)),
                   g1, tasks, metrics=False)
    result = run.finish()
    assert result.recovered and not result.fell
    assert run.controller.locomotion.capture_steps == []


@pytest.mark.slow
def test_a_stance_side_walking_push_moves_the_next_landing_toward_it(g1, tasks):
    # One trial at one tuned push (and seed): slow. The decision, on synthetic estimates, in test_locomotion.py:
    # test_a_sideways_dcm_error_moves_the_walking_landing_within_the_legs_band
    # Pushed toward the stance foot early in its single support (0.1 m/s, sensor noise), the capture point
    # stays inside that foot, so no capture step starts; the planned landing then left the COG to drift out
    # over the other foot's outer edge a step later, and the robot fell (the walking envelope's weak cells).
    # The sideways step adjustment lands the swing foot where the DCM is going instead.
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    spec = TrialSpec(gait="walk", steps=4, phase=0.0, push=PushRequest("pelvis", 90.0, 0.1, 0.1), seed=0, noise=True)
    run = TrialRun(spec, g1, tasks, metrics=False)
    run.run_until_push()
    gait = run.controller.locomotion.gait
    result = run.finish()
    assert result.recovered and not result.fell
    g, st = tasks.gait, tasks.stepping
    after = [a for a in gait.adjustments if a.t0 + gait.t0 >= run.push_start]
    # the right foot, swinging, lands toward the left (stance) foot, no nearer than the legs allow
    inward = [a for a in after if gait.pattern.phases[a.phase_index].swing == "right" and a.delta[1] > 0.0]
    assert inward and all(a.delta[1] <= g.step_width - st.min_width + 1e-9 for a in inward)
    for a in gait.adjustments:   # every adjustment within the width band
        outward = (1.0 if gait.pattern.phases[a.phase_index].swing == "left" else -1.0) * a.delta[1]
        assert st.min_width - g.step_width - 1e-9 <= outward <= st.max_width - g.step_width + 1e-9


@pytest.mark.slow
def test_the_far_foot_follows_a_long_standing_capture_step(g1, tasks):
    # One trial at one tuned push (and seed): slow. The decision, on synthetic estimates, in test_locomotion.py:
    # test_after_a_long_standing_step_the_far_foot_steps_in_and_the_cog_target_recentres
    # Pushed forward at 0.6 m/s (82 % of the 1-step bound), the first capture step lands at the step limit.
    # Left behind, the rear foot rocked onto its toe, was dragged and the robot fell back; now it steps too.
    # (With sensor noise, seed 1: an impact during that step read the stance foot off for a tick, and the base
    # was anchored on the swinging foot, a 12 cm COG error, until the estimator kept the planted foot.)
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    run = TrialRun(TrialSpec(push=PushRequest("pelvis", 0.0, 0.6, 0.1), seed=1, noise=True), g1, tasks,
                   metrics=False)
    result = run.finish()
    assert result.recovered and not result.fell
    steps = run.controller.locomotion.capture_steps
    assert steps[0].reason == "capture point outside the support" and len(steps) >= 2
    assert steps[1].reason == "far foot of a long or wide stance" and steps[1].swing == steps[0].stance
    soles = run.sim.foot_positions()
    assert abs(soles[0, 0] - soles[1, 0]) <= tasks.stepping.far_foot_beyond   # ends with the feet side by side


@pytest.mark.slow
def test_a_walk_whose_foot_lands_beside_its_plan_moves_the_rest_of_the_walk(g1, tasks):
    # One trial at one tuned push (and seed): slow. The decision, on synthetic estimates, in test_locomotion.py:
    # test_a_walking_foot_that_lands_off_its_plan_moves_the_rest_of_the_walk_under_it
    # Pushed toward the stance foot at the start of the right single support (0.075 m/s, sensor noise, seed 1),
    # the step adjustments moved the last steps 17 cm outward and the last stance foot landed 2 cm inside its
    # planned place; the ZMP reference stayed on the plan, at the edge of the G1's narrow sole, the COG came to
    # rest over that edge and fell out over it 1.7 s after the walk ended. The rest of the walk now moves with
    # a foot that lands more than landing_tolerance_m off its plan.
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    spec = TrialSpec(gait="walk", steps=4, phase=0.5, push=PushRequest("pelvis", 270.0, 0.075, 0.1), seed=1,
                     noise=True)
    run = TrialRun(spec, g1, tasks, metrics=False)
    run.run_until_push()
    gait = run.controller.locomotion.gait
    result = run.finish()
    assert result.recovered and not result.fell
    corrections = [a for a in gait.adjustments if a.t0 == a.t1]
    assert corrections and all(math.hypot(*a.delta) > tasks.gait.landing_tolerance for a in corrections)


@pytest.mark.slow
def test_a_walk_resumes_from_a_wide_stance_only_once_the_far_foot_has_stepped_in(g1, tasks):
    # One trial at one tuned push (and seed): slow. The resume, on synthetic estimates, in test_locomotion.py:
    # test_a_push_while_walking_steps_resumes_after_the_landing_and_walks_on_once_at_rest
    # Pushed toward the stance foot at the start of the right single support (0.075 m/s, sensor noise, seed 0),
    # the capture step that replaced the next swing left the sole centres 29 cm apart. The left ankle roll
    # reached its limit with the COG 3 cm short of the right foot, the resumed walk's first swing diverged
    # sideways, its step adjustment widened that step again and a capture step replaced it, again and again:
    # four capture steps, not recovered. Now the far foot first steps in to the gait's width.
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    spec = TrialSpec(gait="walk", steps=6, phase=0.5, push=PushRequest("pelvis", 270.0, 0.075, 0.1), seed=0,
                     noise=True)
    widths = []   # the feet's lateral distance when the walk resumes

    def on_tick(sim) -> None:
        locomotion = run.controller.locomotion
        if not widths and len(locomotion.capture_steps) == 2 and locomotion.gait is not None:
            feet = sim.foot_positions()
            widths.append(abs(feet[0, 1] - feet[1, 1]))

    run = TrialRun(spec, g1, tasks, metrics=False, on_tick=on_tick)
    result = run.finish()
    assert result.recovered and not result.fell
    steps = run.controller.locomotion.capture_steps
    assert len(steps) == 2 and steps[0].reason == "side push while walking"
    assert steps[1].reason == "far foot of a long or wide stance" and steps[1].swing == steps[0].stance
    assert widths and widths[0] <= tasks.stepping.resume_max_width


@pytest.mark.slow
def test_after_its_last_capture_step_the_robot_stands_over_the_middle_of_its_feet(g1, tasks):
    # One trial at one tuned push (and seed): slow. The decision, on synthetic estimates, in test_locomotion.py:
    # test_after_a_long_standing_step_the_far_foot_steps_in_and_the_cog_target_recentres
    # Pushed back at 0.75 m/s (sensor noise, seed 2), four capture steps took it 1.2 m back; the last landing
    # left the COG target over the left foot, the right foot unloaded, and the robot tipped out over the left
    # sole's outer edge 2.3 s later. The target now moves to the middle of the feet once the feet are side by side.
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    run = TrialRun(TrialSpec(push=PushRequest("pelvis", 180.0, 0.75, 0.1), seed=2, noise=True), g1, tasks,
                   metrics=False)
    result = run.finish()
    assert result.recovered and not result.fell
    assert len(run.controller.locomotion.capture_steps) >= 2
    feet = run.sim.foot_positions()[:, :2]
    assert abs(run.sim.true_com()[1] - feet[:, 1].mean()) < 0.02   # sideways (the push and steps run along x)


@pytest.fixture(scope="module")
def resumed_walk(g1, tasks):
    """Pushed forward (0°: toward the heading, from behind) at the start of the left single support
    (0.329 m/s, 45 % of the 1-step bound, noise, seed 2): the capture step landed 0.4 m ahead of the rear foot,
    and the resumed walk's first step carried that foot 0.58 m, landed short, and the walk drifted sideways into
    false side-push steps and a fall. (run, result, the push class at detection, the resumed walk's pattern)"""
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    seen = {}

    def on_tick(sim) -> None:
        info, locomotion = run.controller.last_info, run.controller.locomotion
        if info is not None and info.sensing.push.pushed:
            seen.setdefault("detected", info.sensing.push.push_class)
        if locomotion.capture_steps and locomotion.gait is not None:
            seen.setdefault("resumed", locomotion.gait.pattern)

    spec = TrialSpec(gait="walk", steps=6, phase=0.0, push=PushRequest("pelvis", 0.0, 0.3289, 0.1), seed=2,
                     noise=True)
    run = TrialRun(spec, g1, tasks, metrics=False, on_tick=on_tick)
    result = run.finish()
    return run, result, seen.get("detected"), seen.get("resumed")


@pytest.mark.slow
def test_a_walk_resumed_after_a_long_capture_step_does_not_lunge(resumed_walk, tasks):
    # One trial at one tuned push and seed: slow. The resume decision, on synthetic estimates, in
    # test_locomotion.py: test_a_push_while_walking_steps_resumes_after_the_landing_and_walks_on_once_at_rest
    from wbc_push.cmp import PushClass

    run, result, detected, resumed = resumed_walk
    assert result.recovered and not result.fell
    assert detected is PushClass.BACK                      # pushed toward the heading: from behind
    (step,) = run.controller.locomotion.capture_steps      # one step, in place of the walking swing
    assert step.planned_centre is not None and step.reason.endswith(" push while walking")
    first = next(p for p in resumed.phases if p.swing is not None)
    assert first.swing_to[0] - first.swing_from[0] <= 2.0 * tasks.gait.step_length + 1e-6   # at most a stride


@pytest.mark.slow
def test_the_capture_step_of_a_walking_push_from_behind_is_a_back_push(resumed_walk):
    run = resumed_walk[0]
    assert [s.reason for s in run.controller.locomotion.capture_steps] == ["back push while walking"]


@pytest.mark.slow
def test_a_slow_walk_steps_when_the_capture_point_leaves_the_stance_foot_after_the_push_ended():
    # One trial at one tuned push (and seed): slow. The decision, on synthetic estimates, in test_locomotion.py:
    # test_a_walking_capture_step_after_the_push_state_cleared_needs_the_push_memory
    # The paper's slow walk (4 s single support), pushed forward at twice the paper's size: CMP − ZMP falls back
    # under the release threshold as the 0.15 s push ends, and the capture point crossed the toe only after
    # that. Requiring the push state then left the walk's extension as the only answer: no capture step
    # until the robot was past saving, and it fell.
    from wbc_push.analysis.reproduce import Scenario, load_reproduce_settings, trial_spec
    from wbc_push.sim.trial import TrialRun
    from wbc_push.taskfile import load_tasks

    paper = load_tasks("paper")
    settings = load_reproduce_settings(paper)
    run = TrialRun(trial_spec(Scenario("back", 2.0, "full"), settings, "g1", "paper", paper), metrics=False)
    run.run_until(run.push_end + 0.6)
    steps = run.controller.locomotion.capture_steps
    assert steps and run.push_end < steps[0].start_time <= run.push_end + paper.stepping.walking_push_memory
    assert not run.fell


def _rotation(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s], [s, c]])


@pytest.mark.parametrize("yaw", [60.0, -135.0])
def test_step_limits_and_the_swing_choice_hold_in_the_heading_frame(yaw):
    """A robot facing `yaw` steps as the same robot facing +x would, turned by yaw: the limits, the crossing
    test and the choice of swing foot are judged along its heading, not along world x."""
    R = _rotation(yaw)
    limits = StepLimits(0.4, 0.16, 0.45, 0.08, 0.17, 0.25)
    stance = np.array([0.3, -0.2])
    for target in (np.array([1.0, 0.1]), np.array([0.35, -0.25]), np.array([-0.2, 0.6])):
        level = limit_step(target, np.zeros(2), +1.0, limits)
        turned = limit_step(stance + R @ target, stance, +1.0, limits, R)
        np.testing.assert_allclose(turned, stance + R @ level, atol=1e-12)
    omega = math.sqrt(G / 0.66)
    offsets = {"left": np.zeros(2), "right": np.zeros(2)}
    centres = {"left": np.array([0.0, 0.12]), "right": np.array([0.0, -0.12])}
    level = StepController(omega, limits, 0.35, offsets, 0.02)
    turned = StepController(omega, limits, 0.35, offsets, 0.02, heading=R)
    for xi in (np.array([0.05, 0.3]), np.array([0.3, -0.02]), np.array([-0.25, -0.05])):
        expected = level.choose_swing(xi, centres, 0.35)
        assert turned.choose_swing(R @ xi, {f: R @ c for f, c in centres.items()}, 0.35) == expected
    soles = {f: np.array([*(R @ c), 0.0]) for f, c in centres.items()}
    com, velocity = np.array([*(R @ np.array([0.05, 0.0])), 0.66]), np.array([*(R @ np.array([0.9, 0.0])), 0.0])
    step = turned.plan(0.0, com, velocity, soles, planned_centre=R @ np.array([0.2, 0.12]))
    ahead = R.T @ (step.target_centre - R @ centres[step.stance])
    assert 0.0 < ahead[0] <= 0.4 + 1e-12          # forward along the heading, within the step length
    assert step.extension == pytest.approx(float((R.T @ step.target_centre)[0] - 0.2))
