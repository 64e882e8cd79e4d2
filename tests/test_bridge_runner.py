"""The runner on the in-process (lock-step) transport with a manual clock: no real sleeping anywhere."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wbc_push import PushRecoveryController, load_robot
from wbc_push.bridge.clock import ManualClock
from wbc_push.bridge.config import RunnerConfig, load_runner_config
from wbc_push.bridge.inprocess import SimulatorTransport
from wbc_push.bridge.runner import Runner
from wbc_push.config import ConfigError
from wbc_push.sim import Simulation
from wbc_push.taskfile import load_tasks


@pytest.fixture(scope="module")
def robot():
    return load_robot("g1")


@pytest.fixture(scope="module")
def tasks():
    return load_tasks("default")


def make(robot, tasks, clock: ManualClock | None = None, stamp_clock: bool = True, **overrides):
    """A runner on a fresh simulation; `overrides` replace `[runner]` values (short ramps keep tests quick)."""
    config = dataclasses.replace(load_runner_config(tasks), **{"ramp_s": 0.1, **overrides})
    clock = clock or ManualClock()
    sim = Simulation(robot)
    transport = SimulatorTransport(sim, clock if stamp_clock else None, record=True)
    return Runner(PushRecoveryController(robot, tasks.controller), transport, config, clock), transport, sim


def modes(report: dict) -> list[tuple[str, str, int]]:
    return [(c["from"], c["to"], c["tick"]) for c in report["mode_changes"]]


def test_runner_table_is_validated(tmp_path, tasks):
    config = load_runner_config(tasks)
    assert isinstance(config, RunnerConfig) and config.ramp_s == 2.0 and config.stale_after_periods == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "default"\n[runner]\nramp_seconds = 2.0\n')
    with pytest.raises(ConfigError) as err:
        load_runner_config(load_tasks(str(bad)))
    assert "bad.toml" in str(err.value) and "runner.ramp_seconds" in str(err.value) and "ramp_s" in str(err.value)
    bad.write_text('extends = "default"\n[runner]\nstale_after_periods = 2.5\n')
    with pytest.raises(ConfigError, match=r"runner\.stale_after_periods"):
        load_runner_config(load_tasks(str(bad)))


def test_waits_for_a_valid_state_then_ramps_gains_and_posture(robot, tasks):
    runner, transport, _ = make(robot, tasks, ramp_s=0.1, ramp_gain_start=0.5, ramp_torque_start=0.0,
                                  stop_damping_s=0.0)
    transport.drop_states(4)          # no state for 4 ticks, then one with NaN encoders: nothing is sent
    transport.corrupt_states(1)
    report = runner.run(duration=0.2)
    changes = modes(report)
    assert changes[0] == ("waiting", "ramp", 5)
    assert changes[1][:2] == ("ramp", "control") and changes[1][2] == 5 + 50   # 0.1 s at 500 Hz
    sent = transport.sent
    assert transport.stats.sent == len(sent) == report["commands_sent"]
    assert len(sent) == 100 - 5           # ticks 5..99 sent, then the stop (no damping asked for)
    first, mid = sent[0], sent[25]
    np.testing.assert_allclose(first.kp, 0.5 * robot.kp)      # the ramp starts at ramp_gain_start
    np.testing.assert_allclose(first.tau, 0.0, atol=1e-12)    # and at ramp_torque_start = 0 of the torque
    np.testing.assert_allclose(mid.kp, 0.75 * robot.kp)       # halfway: halfway
    np.testing.assert_allclose(sent[50].kp, robot.kp)
    np.testing.assert_allclose(first.kd, robot.kd)
    assert not report["accounting"]["deadline_misses"]


def test_watchdog_damps_within_stale_after_and_ramps_back(robot, tasks):
    runner, transport, sim = make(robot, tasks, ramp_s=0.05, ramp_again_s=0.04, ramp_torque_start=1.0,
                                  stale_after_periods=3, stop_damping_s=0.0)

    def stall(r: Runner) -> None:
        if r.tick == 60:
            transport.drop_states(10)
    report = runner.run(duration=0.4, on_tick=stall)
    changes = modes(report)
    assert ("control", "damping", 62) in changes      # ticks 60, 61, 62 without a state: the third damps
    assert ("damping", "ramp", 70) in changes          # the first fresh state: the ramp again
    assert changes[changes.index(("damping", "ramp", 70)) + 1] == ("ramp", "control", 90)   # ramp_again_s
    sent = transport.sent
    start = 60 - 0     # commands in ticks 0..59 are 60; ticks 60 and 61 resend the last command
    assert report["resent_commands"] == 2
    assert sent[start] is sent[start - 1] and sent[start + 1] is sent[start - 1]
    for command in sent[start + 2: start + 10]:           # ticks 62..69: damping
        np.testing.assert_array_equal(command.kp, 0.0)
        np.testing.assert_array_equal(command.kd, robot.drive.damping_kd)
        np.testing.assert_array_equal(command.tau, 0.0)
        assert command.safe_fallback
    assert report["damping_commands"] == 8 and report["ramps"] == 2
    assert report["mode"] == "stopped" and sim.pelvis_position()[2] > 0.6   # standing still: it stayed up


def test_lost_connection_escalates_and_latches(robot, tasks):
    runner, transport, _ = make(robot, tasks, ramp_s=0.0, ramp_again_s=0.0, lost_connection_s=0.05,
                                stop_damping_s=0.01)

    def stall(r: Runner) -> None:
        if r.tick == 10:
            transport.drop_states(40)
    report = runner.run(duration=0.2, on_tick=stall)
    changes = modes(report)
    assert [c[1] for c in changes] == ["ramp", "control", "damping", "escalated", "stopping", "stopped"]
    escalated = changes[3][2]
    assert 10 + 25 <= escalated <= 10 + 27       # 0.05 s = 25 periods after the last state
    assert list(report["escalations"]) == ["lost connection: no state for 0.05 s"]
    # states came back at tick 50: still damping (latched)
    for command in transport.sent[escalated:]:
        np.testing.assert_array_equal(command.kp, 0.0)


def test_long_safe_command_run_escalates(robot, tasks):
    runner, transport, _ = make(robot, tasks, ramp_s=0.0, max_safe_run_s=0.02, stop_damping_s=0.0)

    def corrupt(r: Runner) -> None:
        if r.tick == 20:
            transport.corrupt_states(100)
    report = runner.run(duration=0.1, on_tick=corrupt)
    changes = modes(report)
    assert changes[2][1] == "escalated" and changes[2][2] == 20 + 11     # more than 0.02 s = 10 periods
    assert report["controller"]["invalid_inputs"] == 12        # ticks 20..31: the 12th is answered with damping
    assert report["escalations"] == {"safe command for more than 0.02 s": 1}


@pytest.mark.parametrize("key, value, reason", [("max_joint_velocity_radps", 0.0, "termination: joint speed"),
                                                 ("max_tilt_rad", 0.0, "termination: tilt")])
def test_client_side_terminations_escalate(robot, tasks, key, value, reason):
    runner, transport, _ = make(robot, tasks, ramp_s=0.0, stop_damping_s=0.0, **{key: value})
    report = runner.run(duration=0.02)
    assert report["escalations"] == {reason: 1}
    to = [c[1] for c in modes(report)]
    assert to[:2] == ["ramp", "control"] and to[2] == "escalated"   # the first state is exactly at rest and level
    np.testing.assert_array_equal(transport.sent[-1].kp, 0.0)


def test_stop_damps_for_stop_damping_s_then_stops(robot, tasks):
    runner, transport, _ = make(robot, tasks, ramp_s=0.0, stop_damping_s=0.5)

    def stop(r: Runner) -> None:
        if r.tick == 10:
            r.request_stop("signal SIGTERM")
    report = runner.run(on_tick=stop)
    changes = modes(report)
    assert changes[-2] == ("control", "stopping", 10) and changes[-1] == ("stopping", "stopped", 260)
    assert report["mode_changes"][-2]["reason"] == "signal SIGTERM"
    assert report["mode_changes"][-1]["t_s"] == pytest.approx(0.52)
    assert report["damping_commands"] == 250
    assert all(not c.kp.any() for c in transport.sent[10:]) and all(c.kp.any() for c in transport.sent[:10])


def test_walk_starts_after_control(robot, tasks):
    runner, _, _ = make(robot, tasks, ramp_s=0.02, stop_damping_s=0.0)
    runner.walk(2, after_s=0.04)
    calls = []

    def watch(r: Runner) -> None:
        calls.append(r.controller.locomotion.walking)
    report = runner.run(duration=0.2, on_tick=watch)
    assert report["walks_started"] == 1
    assert not any(calls[:30]) and any(calls)      # control at tick 10, the walk 20 ticks later
    assert calls.index(True) == 31                  # asked for in tick 30, seen at the start of tick 31


@pytest.mark.parametrize("cost_periods, misses", [(0.4, False), (0.6, True)])
def test_accounting_compute_lateness_and_misses(robot, tasks, cost_periods, misses):
    period = 1.0 / robot.control_rate_hz
    clock = ManualClock(read_cost=cost_periods * period)       # each clock read takes that long
    runner, _, _ = make(robot, tasks, clock=clock, stamp_clock=False, ramp_s=0.0, stop_damping_s=0.0)
    report = runner.run(duration=0.1)["accounting"]
    assert report["compute_ms"]["median"] == pytest.approx(cost_periods * period * 1e3)
    assert report["state_age_ms"]["count"] == report["ticks"] - 1       # the stop tick reads no state
    if misses:
        assert report["deadline_misses"] > 0.5 * report["ticks"] and report["skipped_ticks"] > 0
        assert report["deadline_miss_fraction"] > 0.5
    else:
        assert report["deadline_misses"] == 0 and report["skipped_ticks"] == 0
        assert report["lateness_ms"]["max"] == pytest.approx(cost_periods * period * 1e3)


def test_a_walk_stopped_through_the_runner_ends_at_the_next_double_support(robot, tasks):
    runner, _, _ = make(robot, tasks, ramp_s=0.02, stop_damping_s=0.0)
    runner.walk(6, after_s=0.0)
    runner.stop_walking(after_s=0.1)
    calls = []

    def watch(r: Runner) -> None:
        calls.append(r.controller.locomotion.walking)
    report = runner.run(duration=0.2, on_tick=watch)
    assert report["walks_started"] == 1 and report["walks_stopped"] == 1
    # control at tick 10: the walk passed on in tick 11 (seen from tick 12; it waits for the estimator's
    # warm-up), the stop 50 ticks later drops it before it starts (a walk under way: tests/test_locomotion.py)
    assert calls.index(True) == 12 and calls.index(False, 12) == 62
    with pytest.raises(ValueError, match="after_s >= 0"):
        runner.stop_walking(-1.0)
