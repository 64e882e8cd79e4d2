"""Per-tick cost of our whole-body controller against PlaCo's `DynamicsSolver`, in one process.

Measured (wall clock, `time.perf_counter`, after an untimed warm-up):

1. ``step``: `PushRecoveryController.step(state)` on the standing robot, in closed loop with the MuJoCo
   simulation (read state -> step -> apply -> simulate one control period). Only `step()` is timed; it
   covers the estimator, the model terms (kinematics, Jacobians, mass matrix, bias forces), building the
   QP and solving it.
2. ``placo``: PlaCo's peer on the same URDF in the same nominal standing posture, with the same problem as
   far as PlaCo's dynamics API can express it: both soles as unilateral planar contacts (friction cone,
   CoP rectangle inside the sole polygon shrunk by the CoP margin), CoM task, torso and pelvis orientation
   tasks, posture task, torque limits (scaled like ours), joint position and velocity limits. The timed
   tick is `robot.update_kinematics()` + `solver.solve(True)`: `solve()` reads the kinematics but does not
   update them itself, while our `step()` computes its own, so both figures cover "state in -> torques
   out". `solve(True)` integrates PlaCo's own robot state over one control period, which is how PlaCo's
   dynamics examples run a control loop (``--placo-mode frozen`` instead resets the state to the standing
   posture before every tick, untimed, and calls `solve(False)`).

Gains, weights, friction, margins and the control period come from the task file and the robot file, so
both solvers see the same numbers. Known differences: PlaCo has no angular-momentum task in its dynamics
solver (ours has one, 3 rows), no minimum normal force or torsion bound in its planar contact, and it
regularises torques (``torque_cost``) where we regularise accelerations and wrenches.

3. ``walking_single_support``: the same `step()` while the robot walks (task file gait), split into its
   stages (`wbc_push.controller.STAGES`: model terms, estimator, push sensing, regulator, locomotion, QP build, QP
   solve, QP finish), medians over the single-support ticks.

    .venv/bin/python benchmarks/tick.py --robot g1 [--ticks N] [--walk-steps N] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import os
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbc_push.extras import MissingExtraError, require

try:
    placo = require("placo", "benchmarks/tick.py (PlaCo's DynamicsSolver as the peer)")
except MissingExtraError as exc:
    raise SystemExit(str(exc)) from None

from wbc_push.controller import STAGES, PushRecoveryController
from wbc_push.estimation import yaw_rotation
from wbc_push.locomotion import Mode
from wbc_push.robot import RobotSpec, load_robot, standing_configuration
from wbc_push.sim.simulation import Simulation
from wbc_push.taskfile import TaskConfig, load_tasks

DEFAULT_TICKS = 2000
DEFAULT_WARMUP = 200
PLACO_MODES = ("integrate", "frozen")


@dataclass
class Timing:
    """Per-tick samples (seconds) of one measured loop, plus counters."""

    total: list[float] = field(default_factory=list)
    parts: dict[str, list[float]] = field(default_factory=dict)
    failures: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def add_part(self, name: str, seconds: float) -> None:
        self.parts.setdefault(name, []).append(seconds)


def median_us(samples: list[float]) -> float:
    return float(np.median(samples) * 1e6)


def percentile_us(samples: list[float], pct: float) -> float:
    return float(np.percentile(samples, pct) * 1e6)


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 to stderr (C++ libraries print there), so `--json` stays one clean object."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


# --- our controller ---------------------------------------------------------------------------------

def timed_tick(sim: Simulation, ctrl: PushRecoveryController) -> float:
    """One closed-loop control period; returns the seconds `ctrl.step` took (only it is timed)."""
    state = sim.read_state()
    t0 = time.perf_counter()
    cmd = ctrl.step(state)
    dt = time.perf_counter() - t0
    sim.apply(cmd)
    sim.step()
    return dt


def measure_controller(robot: RobotSpec, tasks: TaskConfig, ticks: int, warmup: int) -> Timing:
    """Closed loop with MuJoCo; time `PushRecoveryController.step` only."""
    sim = Simulation(robot, tasks.sim)
    ctrl = PushRecoveryController(robot, tasks.controller, sim.control_period)
    timing = Timing()
    for i in range(warmup + ticks):
        dt = timed_tick(sim, ctrl)
        if i < warmup:
            continue
        timing.total.append(dt)
        info = ctrl.last_info
        if info is not None and info.solution is not None:
            timing.add_part("qp_build", info.solution.build_time_s)
            timing.add_part("qp_solve", info.solution.solve_time_s)
    timing.failures = ctrl.stats.qp_failures
    timing.extra = {
        "control_period_s": sim.control_period,
        "fallen": bool(sim.fallen(tasks.trial)),
        "safe_commands": int(sum(ctrl.stats.failure_reasons.values())),
    }
    return timing


def measure_walking_stages(robot: RobotSpec, tasks: TaskConfig, ticks: int, steps: int) -> Timing:
    """Closed loop, walking `steps` steps with the task file's gait after the trial's settle time; per-stage
    times (`controller.STAGES`) of the ticks in single support, up to `ticks` of them."""
    sim = Simulation(robot, tasks.sim)
    ctrl = PushRecoveryController(robot, tasks.controller, sim.control_period)
    timing = Timing()
    g = tasks.gait
    walk_time = (g.initial_hold + g.initial_double_support + (steps + 1) * (g.single_support + g.double_support)
                 + g.final_double_support)
    requested = False
    while sim.time < tasks.trial.settle + walk_time and len(timing.total) < ticks:
        if not requested and sim.time >= tasks.trial.settle:
            ctrl.walk(steps)
            requested = True
        dt = timed_tick(sim, ctrl)
        info = ctrl.last_info
        if info is None or info.locomotion.mode is not Mode.WALK or len(info.references.stance) != 1:
            continue
        timing.total.append(dt)
        for name in STAGES:
            timing.add_part(name, info.stage_times.get(name, 0.0))
    timing.failures = ctrl.stats.qp_failures
    timing.extra = {"fallen": bool(sim.fallen(tasks.trial)), "steps_taken": ctrl.locomotion.steps_taken}
    return timing


# --- PlaCo ------------------------------------------------------------------------------------------

def sole_centre_offset(robot: RobotSpec, foot_index: int) -> np.ndarray:
    """Centre of the sole polygon's bounding box, in the foot link (PlaCo's contact rectangle is centred)."""
    foot = robot.feet[foot_index]
    lo, hi = foot.sole_polygon.min(axis=0), foot.sole_polygon.max(axis=0)
    centre = 0.5 * (lo + hi)
    return foot.sole_offset + np.array([centre[0], centre[1], 0.0])


def sole_rectangle(robot: RobotSpec, foot_index: int, margin: float) -> tuple[float, float]:
    """(length, width) of the largest centred rectangle in the sole polygon's x-range, shrunk by margin."""
    poly = robot.feet[foot_index].sole_polygon
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    centre_y = 0.5 * (lo[1] + hi[1])
    half_width = float(np.min(np.abs(poly[:, 1] - centre_y)))
    return float(hi[0] - lo[0]) - 2.0 * margin, 2.0 * half_width - 2.0 * margin


def placo_urdf(robot: RobotSpec) -> str:
    """The robot's URDF with absolute mesh paths and a fixed, massless link per sole, at the polygon centre.

    `placo.RobotWrapper` loads the visual meshes and cannot resolve ``package://`` URIs by itself.
    """
    tree = ET.parse(robot.urdf_path)
    root = tree.getroot()
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename", "")
        if filename.startswith("package://"):
            mesh.set("filename", f"{robot.package_dir}/{filename.removeprefix('package://')}")
    links = {link.get("name") for link in root.iter("link")}
    for i, foot in enumerate(robot.feet):
        if foot.sole_frame in links:
            raise ValueError(f"the URDF already has a link named {foot.sole_frame}")
        ET.SubElement(root, "link", name=foot.sole_frame)
        joint = ET.SubElement(root, "joint", name=f"{foot.sole_frame}_fixed_joint", type="fixed")
        ET.SubElement(joint, "parent", link=foot.link)
        ET.SubElement(joint, "child", link=foot.sole_frame)
        x, y, z = sole_centre_offset(robot, i)
        ET.SubElement(joint, "origin", xyz=f"{float(x)!r} {float(y)!r} {float(z)!r}", rpy="0 0 0")
    return ET.tostring(root, encoding="unicode")


@dataclass
class PlacoSetup:
    robot: Any  # placo.RobotWrapper
    solver: Any  # placo.DynamicsSolver
    contacts: list[Any]
    q_standing: np.ndarray


def build_placo(robot: RobotSpec, tasks: TaskConfig, dt: float) -> PlacoSetup:
    wbc = tasks.wbc
    with stdout_to_stderr():
        flags = int(placo.Flags.ignore_collisions)  # also keeps its self-collision report off stdout
        wrapper = placo.RobotWrapper(str(robot.urdf_path), flags, placo_urdf(robot))
    if list(wrapper.joint_names()) != list(robot.joint_names):
        raise RuntimeError("PlaCo's joint order differs from the robot file's")
    wrapper.model.armature[6:] = robot.armature  # same mass matrix as ours (pinocchio's CRBA adds armature)
    q0 = standing_configuration(robot)
    wrapper.state.q = q0.copy()
    wrapper.state.qd = np.zeros(wrapper.model.nv)
    wrapper.update_kinematics()

    solver = placo.DynamicsSolver(wrapper)
    solver.dt = dt

    # Stance feet: hard frame tasks with kp = 0, kd = our stance gain, i.e. J a + dJ v = -K_s J v as in ours.
    contacts = []
    centres = []
    for i, foot in enumerate(robot.feet):
        T_world_sole = wrapper.get_T_world_frame(foot.sole_frame)
        centres.append(T_world_sole[:3, 3])
        frame_task = solver.add_frame_task(foot.sole_frame, T_world_sole)
        frame_task.configure(foot.sole_frame, "hard", 1.0, 1.0)
        for sub in (frame_task.position(), frame_task.orientation()):
            sub.kp = 0.0
            sub.kd = wbc.stance_velocity_gain
        contact = solver.add_planar_contact(frame_task)
        contact.length, contact.width = sole_rectangle(robot, i, wbc.cop_margin)
        contact.mu = wbc.friction_coefficient
        contacts.append(contact)

    # Same targets as our controller: CoM above the middle of the soles at the nominal height, torso and
    # pelvis upright with the pelvis' heading, posture = nominal standing joints.
    com_target = np.mean(centres, axis=0) + np.array([0.0, 0.0, robot.nominal_cog_height])
    com = solver.add_com_task(com_target)
    com.configure("com", "soft", wbc.com.weight)
    com.kp, com.kd = float(wbc.com.kp[0]), float(wbc.com.kd[0])  # PlaCo's CoM gains are scalar
    heading = yaw_rotation(wrapper.get_T_world_frame(robot.base_link)[:3, :3])
    for link, cfg in ((robot.torso_link, wbc.torso_orientation), (robot.base_link, wbc.pelvis_orientation)):
        task = solver.add_orientation_task(link, heading)
        task.configure(link, "soft", cfg.weight)
        task.kp, task.kd = float(cfg.kp[0]), float(cfg.kd[0])
    posture = solver.add_joints_task()
    posture.set_joints({name: float(v) for name, v in zip(robot.joint_names, robot.q_standing, strict=True)})
    posture.configure("posture", "soft", wbc.posture.weight)
    posture.kp, posture.kd = float(wbc.posture.kp[0]), float(wbc.posture.kd[0])

    solver.enable_torque_limits(True)
    for name, tau in zip(robot.joint_names, robot.tau_max, strict=True):
        solver.set_torque_limit(name, float(wbc.torque_limit_scale * tau))
    solver.enable_joint_limits(True)
    solver.enable_velocity_limits(True)  # ours bounds accelerations by position and velocity limits
    return PlacoSetup(wrapper, solver, contacts, q0)


def measure_placo(setup: PlacoSetup, ticks: int, warmup: int, mode: str) -> Timing:
    """Time `update_kinematics()` + `solve()` per tick; see the module docstring for the two modes."""
    wrapper, solver = setup.robot, setup.solver
    integrate = mode == "integrate"
    qd0 = np.zeros(wrapper.model.nv)
    timing = Timing()
    weight = setup.robot.total_mass() * 9.81
    worst_support = 0.0
    for i in range(warmup + ticks):
        if not integrate:
            wrapper.state.q = setup.q_standing
            wrapper.state.qd = qd0
        t0 = time.perf_counter()
        wrapper.update_kinematics()
        t1 = time.perf_counter()
        result = solver.solve(integrate)
        t2 = time.perf_counter()
        if i < warmup:
            continue
        timing.total.append(t2 - t0)
        timing.add_part("update_kinematics", t1 - t0)
        timing.add_part("solve", t2 - t1)
        if not result.success:
            timing.failures += 1
        else:
            fz = sum(float(c.wrench[2]) for c in setup.contacts)
            worst_support = max(worst_support, abs(fz - weight) / weight)
    timing.extra = {
        "max_joint_drift_rad": float(np.max(np.abs(wrapper.state.q[7:] - setup.q_standing[7:]))),
        "max_support_force_error": worst_support,  # |Σ f_z − m g| / (m g): the answer is a standing one
    }
    return timing


# --- report -----------------------------------------------------------------------------------------

def report(robot: RobotSpec, ticks: int, warmup: int, mode: str, ours: Timing,
           peer: Timing) -> dict[str, Any]:
    step_median = median_us(ours.total)
    placo_median = median_us(peer.total)
    out: dict[str, Any] = {
        "robot": robot.name,
        "ticks": ticks,
        "warmup_ticks": warmup,
        "control_period_s": ours.extra["control_period_s"],
        "step_median_us": step_median,
        "step_p99_us": percentile_us(ours.total, 99),
        "step_mean_us": float(np.mean(ours.total) * 1e6),
        "step_max_us": float(np.max(ours.total) * 1e6),
        "placo_median_us": placo_median,
        "placo_p99_us": percentile_us(peer.total, 99),
        "placo_mean_us": float(np.mean(peer.total) * 1e6),
        "placo_max_us": float(np.max(peer.total) * 1e6),
        "ratio": step_median / placo_median,
        "qp_failures": ours.failures,
        "safe_commands": ours.extra["safe_commands"],
        "sim_fallen": ours.extra["fallen"],
        "placo_failures": peer.failures,
        "placo_mode": mode,
        "placo_max_joint_drift_rad": peer.extra["max_joint_drift_rad"],
        "placo_max_support_force_error": peer.extra["max_support_force_error"],
        "placo_version": importlib.metadata.version("placo"),
    }
    for name, samples in ours.parts.items():
        out[f"step_{name}_median_us"] = median_us(samples)
    for name, samples in peer.parts.items():
        out[f"placo_{name}_median_us"] = median_us(samples)
    return out


def walking_report(timing: Timing) -> dict[str, Any]:
    """Median per stage in walking single support, and their sum beside the median whole tick."""
    stages = {name: median_us(timing.parts[name]) for name in STAGES if timing.parts.get(name)}
    return {"ticks": len(timing.total), "step_median_us": median_us(timing.total) if timing.total else None,
            "step_p99_us": percentile_us(timing.total, 99) if timing.total else None,
            "stage_median_us": stages, "stage_median_sum_us": float(sum(stages.values())),
            "qp_failures": timing.failures, **timing.extra}


def print_human(out: dict[str, Any]) -> None:
    print(f"robot {out['robot']}: {out['ticks']} timed ticks after {out['warmup_ticks']} warm-up, "
          f"control period {out['control_period_s'] * 1e3:.1f} ms")
    print(f"  ours  step():      median {out['step_median_us']:8.1f} us   p99 {out['step_p99_us']:8.1f} us   "
          f"max {out['step_max_us']:8.1f} us")
    print(f"        of which QP build {out.get('step_qp_build_median_us', float('nan')):.1f} us, "
          f"QP solve {out.get('step_qp_solve_median_us', float('nan')):.1f} us (medians)")
    print(f"        QP failures {out['qp_failures']}, safe commands {out['safe_commands']}, "
          f"fallen {out['sim_fallen']}")
    print(f"  placo tick ({out['placo_mode']}): median {out['placo_median_us']:8.1f} us   "
          f"p99 {out['placo_p99_us']:8.1f} us   max {out['placo_max_us']:8.1f} us")
    print(f"        of which update_kinematics {out['placo_update_kinematics_median_us']:.1f} us, "
          f"solve {out['placo_solve_median_us']:.1f} us (medians)")
    print(f"        failures {out['placo_failures']}, "
          f"max joint drift {out['placo_max_joint_drift_rad']:.2e} rad, "
          f"support force error {100 * out['placo_max_support_force_error']:.2f} %")
    print(f"  ratio ours / placo (medians): {out['ratio']:.2f}")
    walk = out.get("walking_single_support")
    if walk and walk["ticks"]:
        print(f"  ours, walking single support ({walk['ticks']} ticks): median {walk['step_median_us']:.1f} us, "
              f"p99 {walk['step_p99_us']:.1f} us; QP failures {walk['qp_failures']}, fallen {walk['fallen']}")
        width = max(len(n) for n in walk["stage_median_us"])
        for name, us in walk["stage_median_us"].items():
            print(f"        {name:<{width}} {us:8.1f} us")
        print(f"        {'sum':<{width}} {walk['stage_median_sum_us']:8.1f} us (sum of medians)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="g1", help="robot file name or path (default: g1)")
    parser.add_argument("--tasks", default="default", help="task file name or path (default: default)")
    parser.add_argument("--ticks", type=int, default=DEFAULT_TICKS, help="timed ticks per loop")
    parser.add_argument("--warmup", type=int, default=DEFAULT_WARMUP, help="untimed ticks before timing")
    parser.add_argument("--placo-mode", choices=PLACO_MODES, default="integrate",
                        help="integrate PlaCo's own state (default) or reset it to standing every tick")
    parser.add_argument("--walk-steps", type=int, default=4,
                        help="steps walked for the per-stage breakdown in single support (0: skip it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args(argv)
    if args.ticks < 1 or args.warmup < 0:
        parser.error("--ticks must be >= 1 and --warmup >= 0")

    robot = load_robot(args.robot)
    tasks = load_tasks(args.tasks)
    ours = measure_controller(robot, tasks, args.ticks, args.warmup)
    setup = build_placo(robot, tasks, ours.extra["control_period_s"])
    with stdout_to_stderr():
        peer = measure_placo(setup, args.ticks, args.warmup, args.placo_mode)
    out = report(robot, args.ticks, args.warmup, args.placo_mode, ours, peer)
    if args.walk_steps > 0:
        out["walking_single_support"] = walking_report(measure_walking_stages(robot, tasks, args.ticks,
                                                                              args.walk_steps))
    if args.json:
        print(json.dumps(out))
    else:
        print_human(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
