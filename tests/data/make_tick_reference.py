"""Records `tick_reference.json.gz` for tests/test_kernels.py: a short closed loop's sensor samples and what the
controller made of them, to check that a rewrite of the tick's arithmetic (compiled kernels, fewer model
calls) gives the same numbers.

The loop: the G1 with the task file's sensor noise (seed 3) stands, is pushed at the pelvis (0.2 m/s, 45°,
from 0.22 s for 0.08 s), and is asked at tick 200 to walk two steps with a short start (initial hold 0.1 s,
initial double support 0.3 s: the first single support starts near tick 400). Stored:

- every tick's `RobotState` (the inputs: replayed into a new controller they give the same ticks);
- every third tick the estimator's outputs (q, v, foot wrenches, ZMP, COG state, ground force, filtered IMU
  acceleration, stance) and the QP's answer (accelerations, torques, the command);
- at a few ticks (double and single support) the whole QP problem as built;
- every tick's estimator inputs from the controller (planned ZMP rate, lifted feet), and a new `StateEstimator`
  alone on those samples and inputs with harder cases added (`replay_estimator`: samples dropped, a foot read on
  its edge, an anchor moved off its foot twice in a row): every tick's estimate, anchors and load shares.

The estimator and the QP problem depend only on the samples (not on earlier QP answers): a replay must give
them to rounding. The QP's answer depends on the warm start too: to the solver's tolerance.

    .venv/bin/python tests/data/make_tick_reference.py [--estimator]

`--estimator` records only the estimator-alone part, into the existing file (its other arrays kept).
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np

from wbc_push.controller import PushRecoveryController
from wbc_push.robot import RobotSpec, load_robot
from wbc_push.sim.simulation import Simulation
from wbc_push.taskfile import TaskConfig, load_tasks
from wbc_push.types import PushSpec, RobotState

OUT = Path(__file__).with_name("tick_reference.json.gz")   # JSON floats round-trip exactly
FEET = ("left", "right")
TICKS = 660
WALK_TICK = 200
EVERY = 3
PROBLEM_TICKS = (150, 260, 450, 600)
STATE_FIELDS = ("q", "dq", "tau", "imu_quat", "imu_gyro", "imu_acc")
PROBLEM_FIELDS = ("H", "g", "A", "b", "C", "lower", "upper", "lb", "ub")
# `replay_estimator`'s harder cases: samples it never gets (the stream drops them: the next one is n periods on),
# ticks at which the left ankle roll reads this much more (the sole on its edge), and ticks at which the left
# anchor is moved this far along y before the update (a slide found; the second within the slip memory)
DROPPED = (120, 301, 302, 533)
TILTED, TILT = range(60, 75), 0.2
MOVED = {170: 0.011, 180: -0.009}
ALONE_FIELDS = ("q", "v", "foot_wrenches", "zmp_measured", "cog", "grf", "com_acceleration", "com",
                "com_velocity", "zmp", "stance", "anchors", "load_share", "friction_use", "settled")


def _stored_arrays():
    """make_warm_start_sequence.py as a module: its `save` and `load` (arrays as gzipped JSON) serve here too."""
    spec = importlib.util.spec_from_file_location("make_warm_start_sequence",
                                                  Path(__file__).with_name("make_warm_start_sequence.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_reference(path: Path = OUT) -> dict[str, np.ndarray]:
    """The stored arrays (`record`'s)."""
    return _stored_arrays().load(path)


def tasks_of_reference() -> TaskConfig:
    """The default task file with the short walk start."""
    tasks = load_tasks("default")
    gait = dataclasses.replace(tasks.gait, initial_hold=0.1, initial_double_support=0.3)
    return dataclasses.replace(tasks, controller=dataclasses.replace(tasks.controller, gait=gait))


def controller_of_reference(robot: RobotSpec, tasks: TaskConfig, period: float) -> PushRecoveryController:
    """A new controller whose QP keeps a copy of the problems it builds at `PROBLEM_TICKS` (`problems`)."""
    ctrl = PushRecoveryController(robot, tasks.controller, period)
    build = ctrl.qp.build
    ctrl.problems = {}

    def recording_build(terms, stance):
        problem = build(terms, stance)
        tick = ctrl.stats.ticks - 1
        if tick in PROBLEM_TICKS:
            ctrl.problems[tick] = {k: np.array(getattr(problem, k)) for k in PROBLEM_FIELDS}
        return problem

    ctrl.qp.build = recording_build
    return ctrl


def outputs(ctrl: PushRecoveryController, command) -> dict[str, np.ndarray]:
    """What one tick made of its sample (see the module docstring)."""
    info = ctrl.last_info
    est, sol = info.estimate, info.solution
    return {"est_q": est.q, "est_v": est.v, "foot_wrenches": est.foot_wrenches, "zmp_measured": est.zmp_measured,
            "cog": est.cog, "grf": est.grf, "com_acceleration": est.com_acceleration,
            "est_stance": np.array([f in est.stance for f in FEET]),
            "qp_stance": np.array([f in info.references.stance for f in FEET]),
            "qp_acceleration": sol.acceleration, "qp_tau": sol.tau,
            "command": np.array([command.q, command.dq, command.tau])}


def replay(states: list[RobotState], robot: RobotSpec, tasks: TaskConfig, period: float,
           estimator_inputs: list | None = None) -> tuple[dict[str, np.ndarray], dict[int, dict[str, np.ndarray]]]:
    """The samples through a new controller (the walk asked for at `WALK_TICK`): every `EVERY`-th tick's
    outputs stacked, and the problems built at `PROBLEM_TICKS`. `estimator_inputs` gets, per tick, the planned
    ZMP rate (NaN: none) and the lifted feet (a mask over `FEET`) the controller passed its estimator."""
    ctrl = controller_of_reference(robot, tasks, period)
    if estimator_inputs is not None:
        update = ctrl.estimator.update

        def recording_update(state, zmp_rate=None, lifting=()):
            estimator_inputs.append((np.full(2, np.nan) if zmp_rate is None else np.array(zmp_rate),
                                     np.array([f in lifting for f in FEET])))
            return update(state, zmp_rate, lifting)

        ctrl.estimator.update = recording_update
    rows = []
    for k, state in enumerate(states):
        if k == WALK_TICK:
            ctrl.walk(2)
        command = ctrl.step(state)
        if k % EVERY == 0:
            rows.append(outputs(ctrl, command))
    assert ctrl.stats.qp_failures == 0 and not ctrl.stats.failure_reasons, ctrl.stats
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}, ctrl.problems


def replay_estimator(data: dict[str, np.ndarray], robot: RobotSpec, tasks: TaskConfig) -> dict[str, np.ndarray]:
    """The stored samples and estimator inputs (`est_in_zmp_rate`, `est_in_lifting`) through a new
    `StateEstimator` alone, with `DROPPED`, `TILTED` and `MOVED` (see there): per tick it gets (`alone_tick`)
    its estimate's fields and its anchors, load shares and friction use after the update."""
    from wbc_push.estimation import StateEstimator
    from wbc_push.wbc.qp import WholeBodyQP

    qp = WholeBodyQP(robot, tasks.controller.wbc)
    estimator = StateEstimator(robot, tasks.controller.estimation, float(data["period"]), qp.contact_frames,
                               qp.orientation_frames)
    roll = robot.joint_names.index("left_ankle_roll_joint")
    rows = []
    for k, state in enumerate(states_of(data)):
        if k in DROPPED:
            continue
        if k in TILTED:
            q = state.q.copy()
            q[roll] += TILT
            state = dataclasses.replace(state, q=q)
        if k in MOVED:
            estimator.anchors[0, 1] += MOVED[k]
        rate, lifted = data["est_in_zmp_rate"][k], data["est_in_lifting"][k]
        est = estimator.update(state, None if np.isnan(rate).any() else rate,
                               tuple(f for f, on in zip(FEET, lifted, strict=True) if on))
        row = {f: np.array(getattr(est, f)) for f in ALONE_FIELDS[:10]}
        row["stance"] = np.array([f in est.stance for f in FEET])
        row["anchors"] = np.array(estimator.anchors)
        row["load_share"], row["friction_use"] = np.array(estimator.load_share), np.array(estimator.friction_use)
        row["settled"], row["tick"] = np.array(est.settled), np.array(k)
        rows.append(row)
    return {f"alone_{key}": np.array([row[key] for row in rows]) for key in rows[0]}


def states_of(data: dict[str, np.ndarray]) -> list[RobotState]:
    """The stored samples as `RobotState`s."""
    return [RobotState(float(data["t"][k]), *(data[f][k] for f in STATE_FIELDS)) for k in range(len(data["t"]))]


def record(robot: RobotSpec, tasks: TaskConfig) -> dict[str, np.ndarray]:
    sim = Simulation(robot, tasks.sim, seed=3, noise=True)
    sim.add_push(PushSpec.from_delta_v("pelvis", 45.0, 0.2, robot.total_mass, 0.22, 0.08))
    ctrl = PushRecoveryController(robot, tasks.controller, sim.control_period)
    states = []
    for k in range(TICKS):
        if k == WALK_TICK:
            ctrl.walk(2)
        state = sim.read_state()
        states.append(state)
        sim.apply(ctrl.step(state))
        sim.step()
    assert not sim.fallen(tasks.trial)
    data = {"t": np.array([s.t for s in states]), "period": np.array(sim.control_period)}
    data.update({f: np.array([getattr(s, f) for s in states]) for f in STATE_FIELDS})
    inputs: list = []
    stacked, problems = replay(states, robot, tasks, sim.control_period, inputs)
    data.update(stacked)
    data["est_in_zmp_rate"], data["est_in_lifting"] = (np.array(column) for column in zip(*inputs, strict=True))
    data.update(replay_estimator(data, robot, tasks))
    for tick, problem in problems.items():
        data.update({f"problem{tick}_{k}": v for k, v in problem.items()})
    return data


def record_estimator(data: dict[str, np.ndarray], robot: RobotSpec, tasks: TaskConfig) -> dict[str, np.ndarray]:
    """`data` (a stored reference) with the estimator inputs and `replay_estimator`'s arrays recorded anew."""
    inputs: list = []
    replay(states_of(data), robot, tasks, float(data["period"]), inputs)
    data = {k: v for k, v in data.items() if not k.startswith(("alone_", "est_in_"))}
    data["est_in_zmp_rate"], data["est_in_lifting"] = (np.array(column) for column in zip(*inputs, strict=True))
    data.update(replay_estimator(data, robot, tasks))
    return data


if __name__ == "__main__":
    import sys

    g1, tasks = load_robot("g1"), tasks_of_reference()
    arrays = record_estimator(load_reference(), g1, tasks) if "--estimator" in sys.argv[1:] else record(g1, tasks)
    _stored_arrays().save(arrays, OUT)
    single = arrays["qp_stance"].sum(axis=1) == 1
    print(f"{OUT}: {len(arrays['t'])} ticks, {int(single.sum()) * EVERY} in single support, "
          f"{OUT.stat().st_size} bytes")
