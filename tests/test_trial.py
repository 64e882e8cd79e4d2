"""Trials: the recovery verdict's window, lean trials, finishing forked copies of a run (envelopes), and trials
at any start heading and position."""

from __future__ import annotations

import dataclasses
import math
import os
import re

import numpy as np
import pytest

from wbc_push.sim.metrics import travel
from wbc_push.sim.pose import StartPose
from wbc_push.sim.simulation import Simulation
from wbc_push.sim.trial import PushRequest, TrialLog, TrialRun, TrialSpec, push_bounds, run_trial
from wbc_push.types import PushSpec
from wbc_push.variants import can_switch, switch_variant


@pytest.fixture(scope="module")
def short_window(tasks):
    """The default task file with a 1 s recovery window and settle time 0.5 s, to keep these trials short."""
    return dataclasses.replace(tasks, trial=dataclasses.replace(tasks.trial, recovery_window=1.0, settle=0.5))


def test_a_push_trial_stopped_at_its_verdict_ends_with_the_window(g1, short_window):
    push = PushRequest("pelvis", 90.0, 0.15, 0.1)
    result = run_trial(TrialSpec(push=push), g1, short_window, metrics=False, stop_when_decided=True)
    assert result.recovered and not result.fell
    assert result.duration_s == pytest.approx(0.5 + 0.1 + 1.0, abs=3e-3)
    assert "estimator" not in result.metrics and not result.log      # lean: outcome and bounds only
    assert result.metrics["bound_dv0_mps"] > 0.0


@pytest.mark.skipif(not hasattr(os, "fork"), reason="forking needs os.fork")
def test_forked_finishes_match_fresh_trials_and_leave_the_run_where_it_was(g1, short_window):
    base = TrialSpec(push=PushRequest("pelvis", 0.0, 0.0, 0.1))
    run = TrialRun(base, g1, short_window, metrics=False, stop_when_decided=True)
    run.run_until_push()
    ticks = run.ticks
    for dv in (0.2, 1.2):   # one the robot takes, one it cannot
        push = PushRequest("pelvis", 0.0, dv, 0.1)
        forked = run.finish_forked(push)
        fresh = run_trial(dataclasses.replace(base, push=push), g1, short_window, metrics=False,
                          stop_when_decided=True)
        assert (forked.recovered, forked.fell, forked.ticks) == (fresh.recovered, fresh.fell, fresh.ticks)
        assert forked.final_com_speed_mps == pytest.approx(fresh.final_com_speed_mps, rel=1e-6, abs=1e-9)
        # (the bound is bisected to 1e-3 m/s: a rounding-level difference of state can end it a step apart)
        assert forked.metrics["bound_dv1_mps"] == pytest.approx(fresh.metrics["bound_dv1_mps"], abs=2e-3)
        assert run.ticks == ticks and run.bound is None   # the parent did not move
    assert forked.fell and not forked.recovered
    run.finish()   # past its push start, the run has nothing left to share
    with pytest.raises(ValueError):
        run.finish_forked(push)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="forking needs os.fork")
def test_a_full_run_forked_as_no_regulator_is_the_no_regulator_trial(g1, short_window):
    # ΔV 0.2 m/s standing: the regulator acts (its angular-momentum decay differs), so the copy must drop it
    push = PushRequest("pelvis", 0.0, 0.2, 0.1)
    run = TrialRun(TrialSpec(push=PushRequest("pelvis", 0.0, 0.0, 0.1)), g1, short_window, metrics=True)
    run.run_until_push()
    assert can_switch(run.controller, "no-regulator") and not can_switch(run.controller, "no-stepping")
    forked = run.finish_forked(push, "no-regulator")
    fresh = run_trial(TrialSpec(variant="no-regulator", push=push), g1, short_window, metrics=True)
    full = run.finish_forked(push)
    assert forked.metrics["am_decay_s"] != full.metrics["am_decay_s"]
    # (to rounding: numpy's last bits depend on how its arrays happen to be aligned in each process)
    for key in ("am_decay_s", "zmp_p2p_m", "estimator", "detection"):
        assert forked.metrics[key] == pytest.approx(fresh.metrics[key], rel=1e-9, abs=1e-12), key
    assert forked.ticks == fresh.ticks
    assert forked.final_com_speed_mps == pytest.approx(fresh.final_com_speed_mps, rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="cannot finish as 'no-stepping'"):
        run.finish_forked(push, "no-stepping")
    pushed = TrialRun(TrialSpec(push=push), g1, short_window, metrics=False)
    pushed.finish()              # the regulator has acted: the two variants part from here
    assert pushed.controller.regulator.regulated_ticks > 0 and not can_switch(pushed.controller, "no-regulator")
    with pytest.raises(ValueError, match="cannot become 'no-regulator'"):
        switch_variant(pushed.controller, "no-regulator")


def test_a_push_trial_told_to_end_before_its_window_is_judged_at_its_end(g1, short_window):
    early = run_trial(TrialSpec(push=PushRequest("pelvis", 90.0, 0.05, 0.1), duration=1.2), g1, short_window,
                      metrics=False)
    assert early.duration_s == pytest.approx(1.2, abs=3e-3) and early.recovered
    moving = run_trial(TrialSpec(push=PushRequest("pelvis", 0.0, 0.3, 0.1), duration=0.62), g1, short_window,
                       metrics=False)   # 20 ms after a big push the COG is anything but at rest
    assert not moving.fell and not moving.recovered


def test_a_walking_trial_past_its_capture_step_budget_is_decided_at_once(g1, short_window):
    run = TrialRun(TrialSpec(gait="walk", steps=2, push=PushRequest("pelvis", 0.0, 0.0, 0.1)), g1, short_window,
                   metrics=False, stop_when_decided=True)
    run.run_until_push()
    run.tick()                                   # the push begins: the capture steps so far are counted
    steps = run.controller.locomotion.capture_steps
    steps.extend([None] * short_window.trial.max_capture_steps)
    run.tick()
    assert run.verdict is None and not run.done  # at the budget: still open
    steps.append(None)
    run.tick()
    assert run.verdict is False and run.done and not run.fell
    assert run.sim.time < run.window_end - 0.5


@pytest.mark.parametrize("resume", [True, False])
def test_a_walking_trial_recovers_only_by_walking_on_to_its_goal(g1, short_window, resume):
    """Pushed from behind early in a swing, the robot stops with a capture step short of where the walk was
    to end. Walking on, it reaches that goal: recovered. Told not to walk on (`resume_walking` false), it
    stands up and at rest, but short of the goal: not recovered."""
    tasks = short_window.with_controller(stepping=dataclasses.replace(short_window.stepping, resume_walking=resume))
    result = run_trial(TrialSpec(gait="walk", steps=4, phase=0.1, push=PushRequest("pelvis", 180.0, 0.6, 0.1)),
                       g1, tasks, metrics=True, stop_when_decided=True)
    assert not result.fell and result.metrics["capture_steps"] >= 1
    error = result.metrics["goal_error_m"]
    if resume:
        assert result.recovered and error < 0.05
    else:
        assert not result.recovered and error > short_window.gait.step_length
        assert result.final_com_speed_mps < short_window.trial.rest_velocity


# --- the start pose: pushes, log and metrics in the start heading frame --------------------------
def test_push_directions_are_relative_to_the_start_heading(g1):
    push = PushRequest("pelvis", 0.0, 0.2, 0.1)
    magnitude = 0.2 * g1.total_mass / 0.1
    assert push.push_spec(g1.total_mass, 1.0, yaw_deg=90.0).force == pytest.approx([0.0, magnitude, 0.0], abs=1e-9)
    left = dataclasses.replace(push, direction_deg=90.0)      # toward the robot's left: world −x at yaw 90°
    assert left.push_spec(g1.total_mass, 1.0, yaw_deg=90.0).force == pytest.approx([-magnitude, 0.0, 0.0], abs=1e-9)
    for direction in (0.0, 45.0, 90.0, 200.0, -30.0):   # at yaw 0: the world push of before, bit for bit
        request = dataclasses.replace(push, direction_deg=direction)
        before = PushSpec.from_delta_v("pelvis", direction, 0.2, g1.total_mass, 1.0, 0.1)
        assert request.push_spec(g1.total_mass, 1.0).force.tobytes() == before.force.tobytes()


def test_a_trial_at_a_yawed_start_pushes_along_its_heading(g1, short_window):
    run = TrialRun(TrialSpec(push=PushRequest("pelvis", 0.0, 0.2, 0.1), yaw_deg=90.0, start_position=(2.0, 1.0)),
                   g1, short_window)
    assert run.sim.pelvis_position()[:2] == pytest.approx([2.0, 1.0], abs=1e-12)
    (push,) = run.sim.pushes
    assert push.force[0] == pytest.approx(0.0, abs=1e-9) and push.force[1] > 0.0


def test_travel_is_measured_along_the_start_heading():
    start = np.array([1.0, 2.0, 0.75])
    heading = math.radians(30.0)
    forward, left = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])
    end = start.copy()
    end[:2] += 0.5 * forward + 0.05 * left      # half a metre ahead, 5 cm to the left of the initial heading
    moved = travel(start, end, yaw_deg=30.0)
    assert moved["distance_m"] == pytest.approx(0.5, abs=1e-12)
    assert moved["travel_heading_deg"] == pytest.approx(math.degrees(math.atan2(0.05, 0.5)), abs=1e-9)
    assert travel(start, end, yaw_deg=0.0)["distance_m"] == end[0] - start[0]     # at yaw 0: along world x


def test_the_log_is_in_the_start_heading_frame():
    start = StartPose(90.0, 1.0, -2.0)      # facing world +y, from (1, −2)
    log = TrialLog(start)
    n = 3
    rng = np.random.default_rng(0)
    raw = {k: [rng.normal(size=(2,) if k in ("zmp_true", "zmp_est", "zmp_measured", "cmp", "cog_moment",
                                             "regulator_angle", "zmp_reference") else (2, 3) if k == "feet" else (3,))
               for _ in range(n)] for k in TrialLog.FIELDS}
    raw["push_direction_deg"] = [100.0, -170.0, float("nan")]
    log.columns = {k: list(v) for k, v in raw.items()}
    out = log.arrays()
    # truth's points: from the start, turned (world (x, y) -> heading (y − y0, −(x − x0)) at yaw 90°)
    com = np.asarray(raw["com_true"])
    assert out["com_true"] == pytest.approx(np.c_[com[:, 1] + 2.0, -(com[:, 0] - 1.0), com[:, 2]], abs=1e-12)
    feet = np.asarray(raw["feet"])
    assert out["feet"][..., 0] == pytest.approx(feet[..., 1] + 2.0, abs=1e-12)
    # the controller's points start at the start already: only turned; vectors only turned
    for key in ("com_est", "zmp_measured", "am_true", "com_vel_true", "cog_moment"):
        v = np.asarray(raw[key])
        assert out[key][:, :2] == pytest.approx(np.c_[v[:, 1], -v[:, 0]], abs=1e-12), key
    # the controller's heading-frame quantities stay as they are
    assert out["push_direction_deg"].tobytes() == np.asarray(raw["push_direction_deg"]).tobytes()
    assert out["regulator_angle"].tobytes() == np.asarray(raw["regulator_angle"]).tobytes()
    # the zero pose: the recorded numbers, unchanged
    level = TrialLog()
    level.columns = {k: list(v) for k, v in raw.items()}
    for key, values in level.arrays().items():
        assert values.tobytes() == np.asarray(raw[key]).tobytes(), key


def test_the_pd_baseline_at_a_yawed_start_moves_as_it_does_at_yaw_0(g1, tasks):
    # The joint PD alone does not stand for long on the G1 (it tips over at ~1.4 s at any yaw): the same motion,
    # in the start heading frame, wherever and however it starts. The trajectories differ by ~0.1 mm: the sole
    # spheres touch the floor at a distance of ±1e-16 m, and which side of 0 a start's rounding lands on decides
    # whether the first physics step has the contacts.
    level = run_trial(TrialSpec(variant="pd", duration=2.0), g1, tasks, keep_log=True)
    assert level.fell and level.fall_time > 1.0
    for yaw, position in ((60.0, (1.5, -2.0)), (-135.0, (-3.0, 0.7))):
        turned = run_trial(TrialSpec(variant="pd", duration=2.0, yaw_deg=yaw, start_position=position), g1, tasks,
                           keep_log=True)
        assert turned.fall_time == pytest.approx(level.fall_time, abs=0.011)
        up = int(np.searchsorted(level.log["t"], 1.0))      # the ticks up to 1 s (both runs have them)
        for key in ("com_true", "pelvis", "feet"):
            assert turned.log[key][:up] == pytest.approx(level.log[key][:up], abs=1e-3), key
        assert turned.max_pelvis_drift_m == pytest.approx(level.max_pelvis_drift_m, abs=5e-3)


def test_push_bounds_are_along_the_push_relative_to_the_heading(g1, tasks):
    sims = [Simulation(g1, tasks.sim), Simulation(g1, tasks.sim, yaw_deg=-135.0, position=(0.4, 3.0))]
    for sim in sims:
        for _ in range(5):      # held in the standing posture: the soles on the floor
            sim.step()
    for direction in (0.0, 90.0, 225.0):
        level, turned = (push_bounds(sim, direction, g1, tasks) for sim in sims)
        for key in ("bound_dv0_mps", "bound_dv1_mps", "bound_dvN_mps"):
            assert turned[key] == pytest.approx(level[key], abs=2e-3), (direction, key)


@pytest.mark.parametrize(("spec", "field"), [
    (TrialSpec(duration=-5.0), "TrialSpec.duration"),
    (TrialSpec(duration=math.nan), "TrialSpec.duration"),
    (TrialSpec(push=PushRequest("nosuch_link", 0.0, 0.2, 0.1)), "PushRequest.body"),
    (TrialSpec(push=PushRequest("pelvis", 0.0, -1.0, 0.1)), "push.dv"),
    (TrialSpec(push=PushRequest("pelvis", 0.0, 0.2, 0.0)), "push.duration"),
    (TrialSpec(push=PushRequest("pelvis", math.inf, 0.2, 0.1)), "push.direction_deg"),
    (TrialSpec(steps=0), "TrialSpec.steps"),
    (TrialSpec(seed=-1), "TrialSpec.seed"),
    (TrialSpec(start_position=(0.0, math.nan)), "TrialSpec.start_position"),
])
def test_a_trial_spec_that_cannot_run_is_refused_naming_its_field(g1, tasks, spec, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        run_trial(spec, g1, tasks)


@pytest.mark.slow
def test_the_fast_walk_takes_its_20_steps_at_over_half_a_metre_a_second_tracking_the_cog_within_3_cm(g1):
    """`walk --steps 20 --tasks fast`: every step taken, no false push, the COG within 3 cm RMS of the pattern."""
    from wbc_push.taskfile import load_tasks
    fast = load_tasks("fast")
    g = fast.controller.gait
    assert g.step_length / (g.single_support + g.double_support) >= 0.5
    run = TrialRun(TrialSpec(tasks="fast", gait="walk", steps=20), g1, fast)
    while not run.done:
        run.tick()
    result = run.result()
    assert not result.fell
    assert result.metrics["steps_taken"] == 21
    assert result.metrics["com_tracking_rms_m"] < 0.03
    assert run.controller.push_sensing.monitor.detections == 0
