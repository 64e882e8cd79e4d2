"""Trials: the recovery verdict's window, lean trials, and finishing forked copies of a run (envelopes)."""

from __future__ import annotations

import dataclasses
import os

import pytest

from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec, run_trial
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
        assert forked.metrics["bound_dv1_mps"] == pytest.approx(fresh.metrics["bound_dv1_mps"])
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
    steps.extend([None] * TrialRun.MAX_RECOVERY_STEPS)
    run.tick()
    assert run.verdict is None and not run.done  # at the budget: still open
    steps.append(None)
    run.tick()
    assert run.verdict is False and run.done and not run.fell
    assert run.sim.time < run.window_end - 0.5
