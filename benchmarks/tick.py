"""Per-tick cost of our whole-body controller against PlaCo's `DynamicsSolver`, in one process.

Measured (wall clock, `time.perf_counter`), our tick and PlaCo's in turns in one process, tick by tick (who
goes first alternates), so that whatever the machine does to one it does to the other:

1. ``step``: `PushRecoveryController.step(state)` in closed loop with the MuJoCo simulation (read state ->
   step -> apply -> simulate one control period). Only `step()` is timed; it covers the input checks, the
   estimator, the model terms (kinematics, Jacobians, mass matrix, bias forces), push sensing, the regulator,
   locomotion, building the QP, solving it and the command. Its ``qp_layer`` is the model terms + QP build +
   QP solve (what PlaCo's solve does), and each stage (`wbc_push.controller.STAGES`) is reported.
2. ``placo``: PlaCo's peer on the same URDF in the same nominal standing posture, with the same problem as
   far as PlaCo's dynamics API can express it: both soles as unilateral planar contacts (friction cone,
   CoP rectangle inside the sole polygon shrunk by the CoP margin), CoM task, torso and pelvis orientation
   tasks, posture task, torque limits (scaled like ours), joint position and velocity limits. Its tick is
   `robot.update_kinematics()` + `solver.solve(True)`, both timed apart; `ratio` is our step against the
   solve alone. `solve(True)` integrates PlaCo's own robot state over one control period, which is how PlaCo's
   dynamics examples run a control loop (``--placo-mode frozen`` instead resets the state to the standing
   posture before every tick, untimed, and calls `solve(False)`).

Gains, weights, friction, margins and the control period come from the task file and the robot file, so
both solvers see the same numbers. Known differences: PlaCo has no angular-momentum task in its dynamics
solver (ours has one, 3 rows), no minimum normal force or torsion bound in its planar contact, and it
regularises torques (``torque_cost``) where we regularise accelerations and wrenches.

Cases: ``standing`` (after `--warmup` untimed pairs), ``walking_single_support`` (the robot walks the task
file's gait after the trial's settle time; only its single-support ticks count, each beside the PlaCo solve
timed with it). ``cold_start``: importing the controller's modules (the compiled kernels are loaded from their
cache, or compiled, then), a new controller's construction, its first and second `step()`.

    .venv/bin/python benchmarks/tick.py --robot g1 [--ticks N] [--walk-steps N] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import math
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbc_push.extras import MissingExtraError, require

try:
    placo = require("placo", "benchmarks/tick.py (PlaCo's DynamicsSolver as the peer)")
except MissingExtraError as exc:
    raise SystemExit(str(exc)) from None

from wbc_push.controller import QP_LAYER, STAGES, PushRecoveryController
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

class OurLoop:
    """Our controller in closed loop with MuJoCo; `tick()` runs one control period and times `step()` only."""

    def __init__(self, robot: RobotSpec, tasks: TaskConfig) -> None:
        self.tasks = tasks
        self.sim = Simulation(robot, tasks.sim)
        start = time.perf_counter()
        self.ctrl = PushRecoveryController(robot, tasks.controller, self.sim.control_period)
        self.init_s = time.perf_counter() - start

    def tick(self) -> float:
        sim = self.sim
        state = sim.read_state()
        t0 = time.perf_counter()
        cmd = self.ctrl.step(state)
        dt = time.perf_counter() - t0
        sim.apply(cmd)
        sim.step()
        return dt


def add_stages(timing: Timing, info: Any) -> None:
    """A tick's stage times (`controller.STAGES`) and the QP layer (model terms + QP build + QP solve)."""
    for name in STAGES:
        timing.add_part(name, info.stage_times.get(name, 0.0))
    timing.add_part("qp_layer", sum(info.stage_times.get(name, 0.0) for name in QP_LAYER))


def in_single_support_walk(info: Any) -> bool:
    return info is not None and info.locomotion.mode is Mode.WALK and len(info.references.stance) == 1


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


class PlacoLoop:
    """PlaCo's tick: `update_kinematics()` + `solve()`, timed apart; see the module docstring for the modes."""

    def __init__(self, setup: PlacoSetup, mode: str) -> None:
        self.setup, self.integrate = setup, mode == "integrate"
        self.qd0 = np.zeros(setup.robot.model.nv)
        self.weight = setup.robot.total_mass() * 9.81
        self.worst_support = 0.0

    def tick(self) -> tuple[float, float, bool]:
        """(update_kinematics s, solve s, success)."""
        wrapper, solver = self.setup.robot, self.setup.solver
        if not self.integrate:
            wrapper.state.q = self.setup.q_standing
            wrapper.state.qd = self.qd0
        t0 = time.perf_counter()
        wrapper.update_kinematics()
        t1 = time.perf_counter()
        result = solver.solve(self.integrate)
        t2 = time.perf_counter()
        if result.success:
            fz = sum(float(c.wrench[2]) for c in self.setup.contacts)
            self.worst_support = max(self.worst_support, abs(fz - self.weight) / self.weight)
        return t1 - t0, t2 - t1, bool(result.success)

    def extra(self) -> dict[str, float]:
        return {"max_joint_drift_rad": float(np.max(np.abs(self.setup.robot.state.q[7:] - self.setup.q_standing[7:]))),
                "max_support_force_error": self.worst_support}   # |Σ f_z − m g| / (m g): the answer is a standing one


def add_placo(timing: Timing, sample: tuple[float, float, bool]) -> None:
    kinematics, solve, ok = sample
    timing.total.append(solve)
    timing.add_part("update_kinematics", kinematics)
    timing.add_part("tick", kinematics + solve)
    timing.failures += not ok


def interleaved(ours: OurLoop, peer: PlacoLoop, ticks: int, warmup: int, keep: Callable[[Any], bool],
                limit_s: float = math.inf) -> tuple[Timing, Timing]:
    """Our tick and PlaCo's, one after the other, in turns (who goes first alternates), so that what the machine
    does to one it does to both. A pair counts when `keep(ours.ctrl.last_info)` after the `warmup` first pairs;
    it stops at `ticks` counted pairs or at `limit_s` of simulated time."""
    mine, theirs = Timing(), Timing()
    pair = 0
    with stdout_to_stderr():
        while len(mine.total) < ticks and ours.sim.time < limit_s:
            if pair % 2 == 0:
                step = ours.tick()
                placo = peer.tick()
            else:
                placo = peer.tick()
                step = ours.tick()
            pair += 1
            info = ours.ctrl.last_info
            if pair <= warmup or not keep(info):
                continue
            mine.total.append(step)
            add_stages(mine, info)
            add_placo(theirs, placo)
    mine.failures = ours.ctrl.stats.qp_failures
    mine.extra = {"control_period_s": ours.sim.control_period, "fallen": bool(ours.sim.fallen(ours.tasks.trial)),
                  "safe_commands": int(sum(ours.ctrl.stats.failure_reasons.values())),
                  "steps_taken": ours.ctrl.locomotion.steps_taken}
    theirs.extra = peer.extra()
    return mine, theirs


IMPORT_CODE = "import time; t = time.perf_counter(); import wbc_push.controller; print(time.perf_counter() - t)"


def cold_start(robot: RobotSpec, tasks: TaskConfig) -> dict[str, float]:
    """`import_s`: importing the controller in a new interpreter (its compiled kernels are loaded from their
    cache, or compiled, then); a new controller's construction in this process, its first and second `step()`."""
    result = subprocess.run([sys.executable, "-c", IMPORT_CODE], capture_output=True, text=True, check=True)
    ours = OurLoop(robot, tasks)
    first = ours.tick()
    second = ours.tick()
    return {"import_s": float(result.stdout.split()[-1]), "controller_init_s": ours.init_s, "first_step_s": first,
            "second_step_s": second}


# --- report -----------------------------------------------------------------------------------------

def compared(ours: Timing, peer: Timing) -> dict[str, Any]:
    """Our step and its parts against PlaCo's solve, measured in the same pairs of ticks."""
    step, solve = median_us(ours.total), median_us(peer.total)
    layer = median_us(ours.parts["qp_layer"])
    out: dict[str, Any] = {
        "ticks": len(ours.total),
        "step_median_us": step, "step_p99_us": percentile_us(ours.total, 99),
        "step_mean_us": float(np.mean(ours.total) * 1e6), "step_max_us": float(np.max(ours.total) * 1e6),
        "placo_solve_median_us": solve, "placo_solve_p99_us": percentile_us(peer.total, 99),
        "placo_tick_median_us": median_us(peer.parts["tick"]),
        "placo_update_kinematics_median_us": median_us(peer.parts["update_kinematics"]),
        "ratio": step / solve,
        "p99_ratio": percentile_us(ours.total, 99) / percentile_us(peer.total, 99),
        "qp_layer_median_us": layer, "qp_layer_ratio": layer / solve,
        "stage_median_us": {name: median_us(ours.parts[name]) for name in STAGES},
        "qp_failures": ours.failures, "placo_failures": peer.failures,
    }
    out["stage_median_sum_us"] = float(sum(out["stage_median_us"].values()))
    out.update({k: v for k, v in ours.extra.items() if k != "control_period_s"})
    out.update({f"placo_{k}": v for k, v in peer.extra.items()})
    return out


def print_case(name: str, c: dict[str, Any]) -> None:
    print(f"  {name} ({c['ticks']} pairs of ticks, ours and PlaCo's in turns):")
    print(f"    ours  step():      median {c['step_median_us']:8.1f} us   p99 {c['step_p99_us']:8.1f} us   "
          f"max {c['step_max_us']:8.1f} us")
    print(f"          QP layer (model terms + QP build + QP solve): median {c['qp_layer_median_us']:.1f} us")
    print(f"    placo solve():     median {c['placo_solve_median_us']:8.1f} us   p99 {c['placo_solve_p99_us']:8.1f} us"
          f"   (with update_kinematics: {c['placo_tick_median_us']:.1f} us)")
    print(f"    ratio step / placo solve (medians) {c['ratio']:.2f}; p99s {c['p99_ratio']:.2f}; "
          f"QP layer / placo solve {c['qp_layer_ratio']:.2f}")
    print(f"    QP failures {c['qp_failures']}, PlaCo failures {c['placo_failures']}, fallen {c['fallen']}")
    width = max(len(n) for n in c["stage_median_us"])
    for stage, us in c["stage_median_us"].items():
        print(f"          {stage:<{width}} {us:8.1f} us")
    print(f"          {'sum':<{width}} {c['stage_median_sum_us']:8.1f} us (sum of medians)")


def print_human(out: dict[str, Any]) -> None:
    print(f"robot {out['robot']}: control period {out['control_period_s'] * 1e3:.1f} ms, PlaCo {out['placo_version']} "
          f"({out['placo_mode']})")
    cold = out["cold_start"]
    print(f"  cold start: import {cold['import_s'] * 1e3:.0f} ms, controller {cold['controller_init_s'] * 1e3:.0f} ms, "
          f"first step {cold['first_step_s'] * 1e3:.1f} ms, second {cold['second_step_s'] * 1e3:.2f} ms")
    print_case("standing", out["standing"])
    if "walking_single_support" in out:
        print_case("walking, single support", out["walking_single_support"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="g1", help="robot file name or path (default: g1)")
    parser.add_argument("--tasks", default="default", help="task file name or path (default: default)")
    parser.add_argument("--ticks", type=int, default=DEFAULT_TICKS, help="timed ticks per case")
    parser.add_argument("--warmup", type=int, default=DEFAULT_WARMUP, help="untimed ticks before timing")
    parser.add_argument("--placo-mode", choices=PLACO_MODES, default="integrate",
                        help="integrate PlaCo's own state (default) or reset it to standing every tick")
    parser.add_argument("--walk-steps", type=int, default=4,
                        help="steps walked for the walking single-support case (0: skip it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args(argv)
    if args.ticks < 1 or args.warmup < 0:
        parser.error("--ticks must be >= 1 and --warmup >= 0")

    robot = load_robot(args.robot)
    tasks = load_tasks(args.tasks)
    out: dict[str, Any] = {"robot": robot.name, "placo_mode": args.placo_mode,
                           "placo_version": importlib.metadata.version("placo"),
                           "cold_start": cold_start(robot, tasks)}
    ours = OurLoop(robot, tasks)
    out["control_period_s"] = period = ours.sim.control_period
    peer = PlacoLoop(build_placo(robot, tasks, period), args.placo_mode)
    out["standing"] = compared(*interleaved(ours, peer, args.ticks, args.warmup, lambda info: info is not None))
    if args.walk_steps > 0:
        walker = OurLoop(robot, tasks)
        g = tasks.gait
        walk_time = (g.initial_hold + g.initial_double_support
                     + (args.walk_steps + 1) * (g.single_support + g.double_support) + g.final_double_support)
        for _ in range(round(tasks.trial.settle / period)):
            walker.tick()
        walker.ctrl.walk(args.walk_steps)
        peer = PlacoLoop(build_placo(robot, tasks, period), args.placo_mode)
        out["walking_single_support"] = compared(*interleaved(walker, peer, args.ticks, 0, in_single_support_walk,
                                                              tasks.trial.settle + walk_time))
    # the headline figures of the standing case, at the top level as before
    for key in ("step_median_us", "step_p99_us", "placo_solve_median_us", "placo_solve_p99_us", "ratio",
                "qp_layer_median_us", "qp_layer_ratio"):
        out[key] = out["standing"][key]
    if args.json:
        print(json.dumps(out))
    else:
        print_human(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
