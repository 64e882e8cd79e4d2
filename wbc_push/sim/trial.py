"""Trials (DESIGN: "Trials and benchmarks"): a robot, a task file, a gait, a push, a seed -> a result + log.

Fell: pelvis below 60 % of its nominal height, |roll| > 0.8 rad or |pitch| > 1.0 rad, or any body but the
feet on the floor. Recovered (standing): not fallen for the recovery window after the push ends and the
COG's horizontal speed back under the rest threshold at the end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wbc_push.capturability import bound_delta_v, convex_hull, distance_to_edge, lipm_omega
from wbc_push.controller import make_controller
from wbc_push.robot import RobotSpec, load_robot
from wbc_push.sim.simulation import Simulation
from wbc_push.taskfile import TaskConfig, load_tasks
from wbc_push.types import PushSpec

GAITS = ("stand",)


@dataclass(frozen=True)
class PushRequest:
    """A horizontal push given as ΔV (impulse / total mass) in a direction (0° = +x, 90° = +y)."""

    body: str = "pelvis"
    direction_deg: float = 0.0
    dv: float = 0.2
    duration: float = 0.1


@dataclass(frozen=True)
class TrialSpec:
    robot: str = "g1"
    tasks: str = "default"
    variant: str = "full"
    gait: str = "stand"
    push: PushRequest | None = None
    duration: float | None = None      # default: settle + push + recovery window
    seed: int = 0
    control_rate_hz: float | None = None
    ankle_ft: bool | None = None


@dataclass
class TrialResult:
    fell: bool
    fall_time: float | None
    recovered: bool
    duration_s: float
    ticks: int
    qp_failures: int
    max_pelvis_drift_m: float
    final_com_speed_mps: float
    bound_dv0_mps: float | None
    log: dict[str, np.ndarray] = field(repr=False, default_factory=dict)

    def save_log(self, path: str | Path) -> None:
        np.savez_compressed(path, **self.log)


def support_polygon(sim: Simulation) -> np.ndarray:
    """Convex hull of both soles in the world (simulator truth, for reporting only)."""
    points = []
    for foot, body in zip(sim.robot.feet, sim.index.foot_bodies, strict=True):
        R = sim.data.xmat[body].reshape(3, 3)
        origin = sim.data.xpos[body] + R @ foot.sole_offset
        for x, y in foot.sole_polygon:
            points.append((origin + R @ np.array([x, y, 0.0]))[:2])
    return convex_hull(np.array(points))


def zero_step_bound(sim: Simulation, direction_deg: float, cog_height: float) -> float:
    """ΔV_0 = ω·r for the current COG and support polygon along the push direction."""
    r = distance_to_edge(sim.true_com()[:2], np.deg2rad(direction_deg), support_polygon(sim))
    return bound_delta_v(max(r, 0.0), lipm_omega(cog_height))


def run_trial(spec: TrialSpec, robot: RobotSpec | None = None, tasks: TaskConfig | None = None,
              keep_log: bool = False, on_tick: Callable[[Simulation], None] | None = None) -> TrialResult:
    """Run one closed-loop trial in MuJoCo. The controller only ever sees `Simulation.read_state()`.

    `on_tick(sim)` runs after every control period (for rendering); it must not change the simulation.
    """
    if spec.gait not in GAITS:
        raise ValueError(f"unknown gait '{spec.gait}'; expected one of {list(GAITS)}")
    robot = robot or load_robot(spec.robot)
    tasks = tasks or load_tasks(spec.tasks)
    sim = Simulation(robot, tasks.sim, spec.control_rate_hz, spec.ankle_ft, seed=spec.seed)
    controller = make_controller(spec.variant, robot, tasks, sim.control_period)
    push_start = tasks.trial.settle
    push_end = push_start
    if spec.push is not None:
        p = spec.push
        sim.add_push(PushSpec.from_delta_v(p.body, p.direction_deg, p.dv, robot.total_mass, push_start, p.duration))
        push_end = push_start + p.duration
    duration = spec.duration if spec.duration is not None else push_end + tasks.trial.recovery_window

    columns: dict[str, list] = {k: [] for k in (
        "t", "com_true", "com_vel_true", "com_est", "com_vel_est", "zmp_true", "pelvis", "push_active",
        "qp_ok", "step_time_s", "tau_cmd")}
    pelvis0 = sim.pelvis_position()
    drift = 0.0
    bound = None
    fell, fall_time = False, None
    ticks = 0
    while sim.time < duration - 1e-9:
        if spec.push is not None and bound is None and sim.time >= push_start - 1e-9:
            bound = zero_step_bound(sim, spec.push.direction_deg, robot.nominal_cog_height)
        state = sim.read_state()
        command = controller.step(state)
        sim.apply(command)
        sim.step()
        ticks += 1
        if on_tick is not None:
            on_tick(sim)
        pelvis = sim.pelvis_position()
        drift = max(drift, float(np.linalg.norm(pelvis[:2] - pelvis0[:2])))
        if keep_log:
            info = controller.last_info
            columns["t"].append(sim.time)
            columns["com_true"].append(sim.true_com())
            columns["com_vel_true"].append(sim.true_com_velocity())
            columns["com_est"].append(info.com if info is not None else np.full(3, np.nan))
            columns["com_vel_est"].append(info.com_velocity if info is not None else np.full(3, np.nan))
            columns["zmp_true"].append(sim.true_zmp())
            columns["pelvis"].append(pelvis)
            columns["push_active"].append(any(p.active(sim.time) for p in sim.pushes))
            columns["qp_ok"].append(not command.safe_fallback)
            columns["step_time_s"].append(info.step_time_s if info is not None else np.nan)
            columns["tau_cmd"].append(command.tau)
        if sim.fallen(tasks.trial):
            fell, fall_time = True, sim.time
            break
    final_speed = float(np.linalg.norm(sim.true_com_velocity()[:2]))
    recovered = (not fell) and final_speed < tasks.trial.rest_velocity
    log = {k: np.asarray(v) for k, v in columns.items()} if keep_log else {}
    return TrialResult(fell, fall_time, recovered, sim.time, ticks, controller.stats.qp_failures, drift,
                       final_speed, bound, log)
