"""The controller's door (`wbc_push.validation`): every malformed sample gets the safe command, `step()` never
raises, and a standing robot fed malformed samples between its good ones keeps standing."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from wbc_push.command import hold_command
from wbc_push.controller import PushRecoveryController
from wbc_push.robot import RobotSpec
from wbc_push.sim import Simulation
from wbc_push.taskfile import TaskConfig
from wbc_push.types import JointCommand, RobotState
from wbc_push.validation import (
    ARRAY_FIELDS,
    GAP,
    REASONS,
    TIME_STEP_SHORT,
    TIME_STILL,
    TIME_WENT_BACK,
    RejectedSampleError,
    StreamClock,
    checked_state,
)


def assert_command_ok(robot: RobotSpec, cmd: object) -> None:
    """A command of the robot file's shapes, finite, inside the joint, velocity and effort limits."""
    assert isinstance(cmd, JointCommand)
    n = robot.n_joints
    for name in ("q", "dq", "tau", "kp", "kd"):
        arr = getattr(cmd, name)
        assert isinstance(arr, np.ndarray) and arr.shape == (n,) and arr.dtype == np.float64, name
        assert np.isfinite(arr).all(), name
    assert np.all(cmd.q >= robot.q_min) and np.all(cmd.q <= robot.q_max)
    assert np.all(np.abs(cmd.dq) <= robot.v_max)
    assert np.all(np.abs(cmd.tau) <= robot.tau_max)
    assert np.array_equal(cmd.kp, robot.kp) and np.array_equal(cmd.kd, robot.kd)


class StandingStream:
    """A G1 standing in MuJoCo under a controller: good ticks step the simulation with the controller's
    command; malformed samples go to the controller in between or in a tick's place. Every command is
    checked, every safe command counted."""

    def __init__(self, robot: RobotSpec, tasks: TaskConfig) -> None:
        self.robot, self.tasks = robot, tasks
        self.sim = Simulation(robot, tasks.sim)
        self.ctrl = PushRecoveryController(robot, tasks.controller, self.sim.control_period)
        self.malformed = self.safe = self.ticks = 0
        self.fell = False
        self.run_good(0.3)

    def send(self, state: object) -> JointCommand:
        cmd = self.ctrl.step(state)         # never raises: an exception fails the test here
        assert_command_ok(self.robot, cmd)
        self.safe += cmd.safe_fallback
        return cmd

    def tick(self, state: object) -> JointCommand:
        """`state` in the place of this tick's reading; the simulation steps under its command."""
        cmd = self.send(state)
        self.sim.apply(cmd)
        self.sim.step()
        self.ticks += 1
        self.fell = self.fell or self.sim.fallen(self.tasks.trial)
        return cmd

    def run_good(self, seconds: float) -> list[JointCommand]:
        end = self.sim.time + seconds
        commands = []
        while self.sim.time < end - 1e-9:
            commands.append(self.tick(self.sim.read_state()))
        return commands


def settled(robot: RobotSpec, tasks: TaskConfig, ticks: int = 5) -> tuple[Simulation, PushRecoveryController]:
    sim = Simulation(robot, tasks.sim)
    ctrl = PushRecoveryController(robot, tasks.controller, sim.control_period)
    for _ in range(ticks):
        sim.apply(ctrl.step(sim.read_state()))
        sim.step()
    return sim, ctrl


# --- the rows ----------------------------------------------------------------------------------------

def test_q_of_20_entries_gets_the_safe_command_of_the_robot_files_shape(g1, tasks):
    sim, ctrl = settled(g1, tasks)
    before = sim.read_state()
    sim.apply(ctrl.step(before))
    sim.step()
    good = sim.read_state()
    cmd = ctrl.step(dataclasses.replace(good, q=good.q[:20]))
    assert cmd.safe_fallback
    assert_command_ok(g1, cmd)
    assert ctrl.stats.invalid_inputs == 1 and ctrl.stats.failure_reasons == {"q: wrong shape": 1}
    # it holds the last accepted posture (the tick before's), not the malformed one nor the nominal one
    np.testing.assert_array_equal(cmd.q, np.clip(before.q, g1.q_min, g1.q_max))
    assert not ctrl.step(good).safe_fallback
    ctrl.step(dataclasses.replace(good, q=good.q[:20]))     # a safe command: a stale sample after it gets one too
    held = ctrl.step(dataclasses.replace(good, t=good.t + 0.4 * sim.control_period))   # too soon: stale
    assert held.safe_fallback and ctrl.stats.stale_inputs == 1
    np.testing.assert_array_equal(held.q, np.clip(good.q, g1.q_min, g1.q_max))


def test_a_state_of_python_lists_gives_the_command_its_arrays_give(g1, tasks):
    sim, ctrl = settled(g1, tasks)
    _, twin = settled(g1, tasks)
    good = sim.read_state()
    as_lists = dataclasses.replace(good, **{k: getattr(good, k).tolist() for k in ARRAY_FIELDS[:-1]},
                                   t=int(good.t * 1000) / 1000)
    from_lists, from_arrays = ctrl.step(as_lists), twin.step(dataclasses.replace(good, t=as_lists.t))
    assert not from_lists.safe_fallback and ctrl.stats.failure_reasons == {}
    # (two controllers' ProxQP answers to the same problem differ in the last bits with where each one's
    # workspace sits on the heap: docs/findings.md, "Knife-edge cells")
    for name in ("q", "dq", "tau"):
        np.testing.assert_allclose(getattr(from_lists, name), getattr(from_arrays, name), rtol=1e-9, atol=1e-9)


def test_q_of_shape_1x29_gets_a_safe_command_of_shape_29(g1, tasks):
    sim, ctrl = settled(g1, tasks)
    good = sim.read_state()
    cmd = ctrl.step(dataclasses.replace(good, q=good.q[None, :]))
    assert cmd.safe_fallback and cmd.q.shape == (g1.n_joints,)
    assert_command_ok(g1, cmd)
    assert ctrl.stats.failure_reasons == {"q: wrong shape": 1}


def test_a_time_jump_of_100_s_is_a_stream_interruption_and_the_next_sample_starts_afresh(g1, tasks):
    sim, ctrl = settled(g1, tasks, ticks=150)
    assert ctrl.last_info.estimate.settled              # past the estimator's warm-up
    good = sim.read_state()
    cmd = ctrl.step(dataclasses.replace(good, t=good.t + 100.0))
    assert cmd.safe_fallback and ctrl.stats.stream_interruptions == 1 and ctrl.stats.failure_reasons == {GAP: 1}
    assert_command_ok(g1, cmd)
    sim.apply(cmd)
    sim.step()
    after = ctrl.step(dataclasses.replace(sim.read_state(), t=good.t + 100.0 + sim.control_period))
    assert not after.safe_fallback and ctrl.stats.restarts == 1
    assert not ctrl.last_info.estimate.settled          # the estimator started again: warming up
    assert ctrl.stats.ticks == 152                      # the stats were kept


def test_step_never_raises_whatever_it_is_given(g1, tasks):
    sim, ctrl = settled(g1, tasks)
    for thing in (None, 42, "state", object(), sim.read_state().q, RobotState):
        cmd = ctrl.step(thing)
        assert cmd.safe_fallback
        assert_command_ok(g1, cmd)
    assert ctrl.stats.failure_reasons == {"not a RobotState": 6}


def test_the_safe_command_has_the_robot_files_shapes_whatever_q_and_tau_are(g1):
    nominal = np.clip(g1.q_standing, g1.q_min, g1.q_max)
    for q in (None, np.zeros(20), np.full(g1.n_joints, np.nan), np.zeros((1, g1.n_joints)), "q", [1.0] * 3):
        for tau in (None, np.zeros(5), np.full(g1.n_joints, np.inf)):
            cmd = hold_command(g1, q, tau)
            assert_command_ok(g1, cmd)
            assert cmd.safe_fallback and np.array_equal(cmd.q, nominal) and np.all(cmd.tau == 0.0)
    q = g1.q_standing + 0.01
    cmd = hold_command(g1, q.tolist(), np.full(g1.n_joints, 1e9))
    assert np.allclose(cmd.q, np.clip(q, g1.q_min, g1.q_max)) and np.array_equal(cmd.tau, g1.tau_max)


def test_after_an_exception_inside_a_tick_the_next_good_sample_starts_the_stages_afresh(g1, tasks):
    sim, ctrl = settled(g1, tasks, ticks=150)
    real = ctrl.locomotion.update

    def broken(est, push):
        raise RuntimeError("a bug")

    ctrl.locomotion.update = broken
    cmd = ctrl.step(sim.read_state())
    ctrl.locomotion.update = real
    assert cmd.safe_fallback and ctrl.stats.internal_errors == 1 and ctrl.stats.restarts == 0
    sim.apply(cmd)
    sim.step()
    assert not ctrl.step(sim.read_state()).safe_fallback and ctrl.stats.restarts == 1
    assert not ctrl.last_info.estimate.settled


# --- the door, piece by piece --------------------------------------------------------------------------------

def test_checked_state_gives_float_arrays_of_its_own(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    good = sim.read_state()
    source = dataclasses.replace(good, q=good.q.astype(np.float32), dq=good.dq.tolist(), tau=tuple(good.tau),
                                 imu_gyro=np.array([0, 0, 1]), t=np.float32(good.t))
    state = checked_state(source, g1, tasks.stream)
    for name in ARRAY_FIELDS[:-1]:
        arr = getattr(state, name)
        assert isinstance(arr, np.ndarray) and arr.dtype == np.float64
        assert not np.shares_memory(arr, getattr(good, name))
    assert type(state.t) is float and state.foot_wrenches is None
    wrenches = checked_state(dataclasses.replace(good, foot_wrenches=[[0.0] * 6] * 2), g1, tasks.stream)
    assert wrenches.foot_wrenches.shape == (2, 6)


@pytest.mark.parametrize(("field", "value", "reason"), [
    ("q", np.zeros(28), "q: wrong shape"),
    ("dq", [0.0] * 28 + ["x"], "dq: not an array of real numbers"),
    ("tau", [[0.0] * 29, [0.0]], "tau: not an array of real numbers"),            # ragged
    ("imu_quat", np.array([1, 0, 0, 0], dtype=bool), "imu_quat: not an array of real numbers"),
    ("imu_quat", np.array([1.5, 0.0, 0.0, 0.0]), "imu_quat: norm too far from 1"),
    ("imu_gyro", np.array([0.0, np.nan, 0.0]), "imu_gyro: not finite"),
    ("imu_acc", np.array([0.0, 0.0, 9.8], dtype=complex), "imu_acc: not an array of real numbers"),
    ("foot_wrenches", np.zeros(12), "foot_wrenches: wrong shape"),
    ("t", "1.0", "t: not a real number"),
    ("t", True, "t: not a real number"),
    ("t", math.inf, "t: not finite"),
    ("q", np.full(29, np.finfo(np.longdouble).max, dtype=np.longdouble), "q: not finite"),
])
def test_each_malformed_field_has_its_own_reason(g1, tasks, field, value, reason):
    good = Simulation(g1, tasks.sim).read_state()
    with pytest.raises(RejectedSampleError) as rejected:
        checked_state(dataclasses.replace(good, **{field: value}), g1, tasks.stream)
    assert rejected.value.reason == reason and rejected.value.kind == REASONS[reason] == "invalid"


def test_the_stream_clock_rejects_implausible_steps_and_restarts_after_a_gap(tasks):
    period = 0.002
    clock = StreamClock(tasks.stream, period)
    gap = tasks.stream.max_gap
    assert clock.advance(1.0) is False
    for t, reason in ((1.0, TIME_STILL), (0.999, TIME_WENT_BACK), (1.0 + 0.4 * period, TIME_STEP_SHORT)):
        with pytest.raises(RejectedSampleError) as rejected:
            clock.advance(t)
        assert rejected.value.reason == reason and rejected.value.kind == "stale"
    assert clock.advance(1.0 + period) is False and clock.advance(1.0 + 2 * period + 0.9 * gap) is False
    with pytest.raises(RejectedSampleError) as rejected:
        clock.advance(200.0)                            # ahead by more than the gap
    assert rejected.value.kind == "interruption"
    with pytest.raises(RejectedSampleError) as rejected:
        clock.advance(1.1)                              # and back again: the glitch's clock was the wrong one
    assert rejected.value.kind == "interruption"
    assert clock.advance(1.1 + period) is True          # the first good sample after: start afresh
    assert clock.advance(1.1 + 2 * period) is False


def test_a_gap_no_longer_than_the_control_period_is_refused_at_construction(g1, tasks):
    stream = dataclasses.replace(tasks.stream, max_gap=0.01)
    config = tasks.with_controller(stream=stream).controller
    PushRecoveryController(g1, config, 0.005)
    with pytest.raises(ValueError, match=r"stream\.max_gap_s"):
        PushRecoveryController(g1, config, 0.01)


# --- malformed samples, built from a good one ------------------------------------------------------------

KINDS = ("not a state", "field type", "shape", "shape", "dtype", "non-finite", "non-finite", "quaternion norm",
         "time", "time", "time type")
WEIRD_VALUES = (None, "1.0", b"\x00", {"q": 1.0}, 1.5, 7, True, [[1.0, 2.0], [3.0]], [None, 1.0], ["0.1", "0.2"],
                object(), (x for x in range(3)), np.float64(2.0), np.array("text"), np.array([1 + 2j]))
BAD_NUMBERS = (math.nan, math.inf, -math.inf)


def _field_value(good: RobotState, name: str, robot: RobotSpec) -> np.ndarray:
    value = getattr(good, name)
    return np.zeros((len(robot.feet), 6)) if value is None else np.asarray(value, dtype=float)


def _time_offset(data: st.DataObject, max_gap: float, min_step: float) -> float:
    """A time step the door rejects: back, none, too short, or a jump either way past the gap."""
    return data.draw(st.one_of(
        st.floats(-max_gap, 0.0, exclude_max=True),                       # back a little: stale
        st.just(0.0),                                                     # the same time: stale
        st.floats(0.0, min_step, exclude_min=True, exclude_max=True),     # a duplicate: stale
        st.floats(max_gap, 1e9, exclude_min=True),                        # a jump ahead: interruption
        st.floats(-1e9, -max_gap, exclude_max=True),                      # a clock that restarted: interruption
    ), label="dt")


def malformed(data: st.DataObject, good: RobotState, last_t: float | None, robot: RobotSpec,
              stream: StandingStream) -> tuple[object, bool]:
    """A sample made from `good` that the door must reject, and whether it really is malformed (a quaternion
    scaled by a factor within the tolerance of 1 is a good sample)."""
    kind = data.draw(st.sampled_from(KINDS), label="kind")
    name = data.draw(st.sampled_from(ARRAY_FIELDS), label="field")
    if kind == "not a state":
        return data.draw(st.sampled_from((None, 0.0, "state", (good.t, good.q), dataclasses.asdict(good),
                                          np.zeros(3), [good]))), True
    if kind == "field type":
        value = data.draw(st.sampled_from(WEIRD_VALUES))
        return dataclasses.replace(good, **{name: value}), not (name == "foot_wrenches" and value is None)
    if kind == "time type":
        bad_t = data.draw(st.sampled_from((None, "0.5", True, np.bool_(False), [good.t], np.array([good.t]),
                                           complex(good.t, 0.0), *BAD_NUMBERS)))
        return dataclasses.replace(good, t=bad_t), True
    value = _field_value(good, name, robot)
    if kind == "shape":
        size = value.size
        shape = data.draw(st.sampled_from(((size - 1,), (size + 1,), (0,), (), (1, size), (size, 1), (2, size),
                                           (size // 2,), (size + 7,), (2, 5), (3, 6), (12,), (1, 2, 6))))
        if shape == value.shape:
            shape = (size + 1,)
        return dataclasses.replace(good, **{name: np.resize(value, shape)}), True
    if kind == "dtype":
        dtype = data.draw(st.sampled_from((complex, bool, str, object, "datetime64[s]", bytes)))
        with np.errstate(all="ignore"):
            converted = value.astype(dtype) if dtype != "datetime64[s]" else value.astype(np.int64).astype(dtype)
        return dataclasses.replace(good, **{name: converted}), True
    if kind == "non-finite":
        bad = value.copy()
        number = data.draw(st.sampled_from(BAD_NUMBERS))
        if data.draw(st.booleans(), label="everywhere"):
            bad[...] = number
        else:
            bad.flat[data.draw(st.integers(0, bad.size - 1))] = number
        return dataclasses.replace(good, **{name: bad}), True
    if kind == "quaternion norm":
        scale = data.draw(st.one_of(st.just(0.0), st.floats(0.0, 2.0), st.floats(2.0, 1e300),
                                    st.floats(1e-300, 1e-6)), label="scale")
        direction = data.draw(st.sampled_from((1.0, -1.0)))
        quat = direction * scale * np.asarray(good.imu_quat) / np.linalg.norm(good.imu_quat)
        tolerance = stream.tasks.stream.quaternion_norm_tolerance
        return dataclasses.replace(good, imu_quat=quat), not abs(scale - 1.0) <= tolerance * 1.0001
    # time: any step the door rejects, from the last accepted sample
    base = good.t if last_t is None else last_t
    config = stream.tasks.stream
    offset = _time_offset(data, config.max_gap, config.min_step_periods * stream.sim.control_period)
    return dataclasses.replace(good, t=base + offset), True


def disguised(data: st.DataObject, good: RobotState) -> RobotState:
    """A good sample in other array-likes: lists, tuples, float32 or integer-free float16-safe arrays."""
    form = data.draw(st.sampled_from(("list", "tuple", "float32", "longdouble", "numpy t")), label="form")
    fields = {}
    for name in ARRAY_FIELDS:
        value = getattr(good, name)
        if value is None:
            continue
        arr = np.asarray(value)
        fields[name] = {"list": arr.tolist(), "tuple": tuple(arr.tolist()), "float32": arr.astype(np.float32),
                        "longdouble": arr.astype(np.longdouble), "numpy t": arr}[form]
    t = np.float64(good.t) if form == "numpy t" else good.t
    return dataclasses.replace(good, t=t, **fields)


def feed_malformed(stream: StandingStream, data: st.DataObject, n_malformed: int) -> int:
    """Ticks of the standing robot until `n_malformed` malformed samples went in: before each tick's reading
    0-6 malformed samples, and the reading itself as it is, in other array-likes, or replaced by a malformed
    one (the simulation then steps under that sample's command)."""
    robot = stream.robot
    sent = 0
    while sent < n_malformed:
        good = stream.sim.read_state()
        for _ in range(data.draw(st.integers(2, 6), label="extra")):
            sample, bad = malformed(data, good, stream.ctrl.clock.last_t, robot, stream)
            stream.send(sample)
            sent += bad
        how = data.draw(st.sampled_from(("as is", "as is", "disguised", "replaced")), label="tick")
        if how == "replaced":
            sample, bad = malformed(data, good, stream.ctrl.clock.last_t, robot, stream)
            sent += bad
        else:
            sample = good if how == "as is" else disguised(data, good)
        stream.tick(sample)
        assert not stream.fell, f"fell at t = {stream.sim.time:.3f} s"
    return sent


def run_fuzz(robot: RobotSpec, tasks: TaskConfig, n_malformed: int, per_example: int = 50) -> StandingStream:
    stream = StandingStream(robot, tasks)
    examples = math.ceil(n_malformed / per_example)

    @settings(max_examples=examples, deadline=None, database=None, derandomize=True, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def feed(data: st.DataObject) -> None:
        stream.malformed += feed_malformed(stream, data, per_example)

    feed()
    return stream


def check_after_fuzz(stream: StandingStream, n_malformed: int) -> None:
    ctrl = stream.ctrl
    assert stream.malformed >= n_malformed
    assert ctrl.stats.internal_errors == 0, ctrl.stats.failure_reasons
    # every safe command counted once, each under a reason from a short, fixed list
    assert sum(ctrl.stats.failure_reasons.values()) == stream.safe
    assert set(ctrl.stats.failure_reasons) <= set(REASONS) | {r for r in ctrl.stats.failure_reasons
                                                                  if r.startswith("QP failed: ")}
    assert ctrl.stats.invalid_inputs + ctrl.stats.stale_inputs + ctrl.stats.stream_interruptions >= stream.malformed
    # good samples again: the robot stands, under the controller's own commands
    after = stream.run_good(1.0)
    assert not stream.fell
    assert not any(c.safe_fallback for c in after[-250:])
    assert stream.sim.pelvis_position()[2] > 0.9 * stream.sim.nominal_pelvis_height


def test_a_standing_robot_takes_2000_malformed_samples_between_good_ones(g1, tasks):
    stream = run_fuzz(g1, tasks, 2000)
    check_after_fuzz(stream, 2000)


@pytest.mark.slow
def test_a_standing_robot_takes_100000_malformed_samples_between_good_ones(g1, tasks):
    started = time.perf_counter()
    stream = run_fuzz(g1, tasks, 100_000)
    check_after_fuzz(stream, 100_000)
    print(f"\n{stream.malformed} malformed samples, {stream.ticks} ticks ({stream.sim.time:.1f} s simulated), "
          f"{stream.safe} safe commands, {stream.ctrl.stats.restarts} restarts in "
          f"{time.perf_counter() - started:.0f} s; stats: {stream.ctrl.stats}")
