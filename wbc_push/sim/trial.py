"""Trials (DESIGN: "Trials and benchmarks"): a robot, a task file, a gait, a push, a seed -> a result + log.

Fell: pelvis below 60 % of its nominal height, |roll| > 0.8 rad or |pitch| > 1.0 rad, or any body but the
feet on the floor. Recovered: judged when the recovery window after the push ends (see `TrialRun`): not
fallen, and at rest (standing: horizontal COG speed under the rest threshold) or walking again (walking).

A trial may start the robot at any heading and position (`TrialSpec.yaw_deg`, `start_position`); push
directions, the log and the metrics are all in the start heading frame (`wbc_push.sim.pose`), so a trial's
numbers do not depend on where in the world it was run.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pickle
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wbc_push.capturability import convex_hull, lipm_omega
from wbc_push.capture_plan import capturable_delta_v, plan_capture
from wbc_push.controller import TickInfo
from wbc_push.gait import support_of_stride_phase
from wbc_push.locomotion import Mode
from wbc_push.output import atomic_file
from wbc_push.robot import RobotSpec, load_robot, sole_centre
from wbc_push.sim.metrics import (
    angular_momentum_decay,
    detection,
    estimator_rms,
    false_detections,
    travel,
    zmp_peak_to_peak,
)
from wbc_push.sim.pose import StartPose
from wbc_push.sim.reality.profile import load_profile
from wbc_push.sim.simulation import Simulation
from wbc_push.stepping import StepLimits
from wbc_push.taskfile import TaskConfig, load_tasks
from wbc_push.types import JointCommand, PushSpec, other_foot
from wbc_push.variants import can_switch, make_controller, switch_variant

GAITS = ("stand", "walk")


@dataclass(frozen=True)
class PushRequest:
    """A horizontal push given as ΔV (impulse / total mass) in a direction relative to the robot's initial
    heading (0° = forward along its initial facing, 90° = toward its left; at yaw 0, +x and +y)."""

    body: str = "pelvis"
    direction_deg: float = 0.0
    dv: float = 0.2
    duration: float = 0.1

    def push_spec(self, mass: float, start: float, yaw_deg: float = 0.0) -> PushSpec:
        """The world push for a robot of `mass` that started at heading `yaw_deg`, from `start` (s): its force
        is R_z(yaw) times the force in the heading frame (the same numbers, bit for bit, at yaw 0)."""
        world_deg = StartPose(yaw_deg).world_direction_deg(self.direction_deg)
        return PushSpec.from_delta_v(self.body, world_deg, self.dv, mass, start, self.duration)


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
    ankle_ft: bool | None = None        # simulate ankle F/T sensors (and let the estimator use them)
    noise: bool = False                 # add the task file's [sim.noise] to every reading
    steps: int = 4                      # gait "walk": steps forward, then a closing step
    phase: float = 0.0                  # gait "walk": push at this fraction of a stride (0 = left single support)
    yaw_deg: float = 0.0                # the robot's heading at start (about world z, counter-clockwise)
    start_position: tuple[float, float] = (0.0, 0.0)   # where its base starts on the floor (world x, y)
    reality: str | None = None          # a reality profile (name or path, `wbc_push.sim.reality`); None: none
    trial_seed: int = 0                 # with `reality`: every drawn parameter and sample noise comes from it
    reality_off: tuple[str, ...] = ()   # with `reality`: its tables switched off (`RealityProfile.without`)

    @property
    def start(self) -> StartPose:
        return StartPose(float(self.yaw_deg), float(self.start_position[0]), float(self.start_position[1]))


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
    metrics: dict[str, object] = field(default_factory=dict)
    log: dict[str, np.ndarray] = field(repr=False, default_factory=dict)

    def save_log(self, path: str | Path) -> Path:
        """Write the per-tick log as a compressed .npz (`.npz` added to a name without it, as numpy does),
        atomically: a kill while it is written leaves no file, or the previous one, never part of one."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        with atomic_file(path, "wb") as f:
            np.savez_compressed(f, **self.log)
        return path


class TrialLog:
    """Per-tick arrays: simulator truth beside the controller's estimates (see DESIGN's trial log), in the
    start heading frame: x along the robot's initial facing, y to its left, origin where its base started.

    Ticks are recorded as they come (truth in the world; the controller's quantities in its own frame) and
    turned into the heading frame once, in `arrays`. The controller's frame has the world's axes (its IMU
    reads the world's yaw) and its origin where the base started (its leg odometry starts there), so its
    positions only turn. At the zero start pose `arrays` gives the recorded numbers unchanged.
    """

    FIELDS = ("t", "com_true", "com_vel_true", "com_est", "com_vel_est", "zmp_true", "zmp_est", "zmp_measured",
              "cmp", "cog_moment", "am_true", "regulator_angle", "pushed", "push_direction_deg", "pelvis",
              "push_active", "qp_ok", "step_time_s", "tau_cmd", "zmp_reference", "feet")
    WORLD_POINTS = ("com_true", "zmp_true", "pelvis", "feet")       # truth's points: moved and turned
    TURNED = ("com_vel_true", "am_true",                             # truth's vectors, and the controller's
              "com_est", "zmp_est", "zmp_measured", "cmp", "zmp_reference",     # points and vectors: turned
              "com_vel_est", "cog_moment")
    # (the regulator's angles and the push direction are the controller's, in its heading frame already)

    def __init__(self, start: StartPose | None = None) -> None:
        self.start = start or StartPose()
        self.columns: dict[str, list] = {k: [] for k in self.FIELDS}

    def record(self, sim: Simulation, info: TickInfo | None, command: JointCommand, pelvis: np.ndarray) -> None:
        c = self.columns
        nan2, nan3 = np.full(2, np.nan), np.full(3, np.nan)
        est = info.estimate if info is not None else None
        c["t"].append(sim.time)
        c["com_true"].append(sim.true_com())
        c["com_vel_true"].append(sim.true_com_velocity())
        c["am_true"].append(sim.true_angular_momentum())
        c["zmp_true"].append(sim.true_zmp())
        c["pelvis"].append(pelvis)
        c["push_active"].append(any(p.active(sim.time) for p in sim.pushes))
        c["qp_ok"].append(not command.safe_fallback)
        c["tau_cmd"].append(command.tau)
        c["com_est"].append(est.com if est is not None else nan3)
        c["com_vel_est"].append(est.com_velocity if est is not None else nan3)
        c["zmp_est"].append(est.zmp if est is not None else nan2)
        c["zmp_measured"].append(est.zmp_measured if est is not None else nan2)
        c["cmp"].append(info.sensing.cmp if info is not None else nan2)
        c["cog_moment"].append(info.sensing.cog_moment if info is not None else nan2)
        regulator = info.regulation.impedance if info is not None else None
        c["regulator_angle"].append(regulator.angle if regulator is not None else nan2)
        push = info.sensing.push if info is not None else None
        c["pushed"].append(bool(push.pushed) if push is not None else False)
        c["push_direction_deg"].append(push.direction_deg if push is not None and push.direction_deg is not None
                                       else np.nan)
        c["step_time_s"].append(info.step_time_s if info is not None else np.nan)
        c["zmp_reference"].append(info.references.zmp if info is not None else nan2)
        c["feet"].append(sim.foot_positions())

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.asarray(v) for k, v in self.columns.items()}
        start = self.start
        for k in self.WORLD_POINTS:
            if out[k].size:
                out[k] = start.to_heading_positions(out[k])
        for k in self.TURNED:
            if out[k].size:
                out[k] = start.to_heading_vectors(out[k])
        return out


def support_polygon(sim: Simulation) -> np.ndarray:
    """Convex hull of the soles touching the floor, world (simulator truth, for reporting only)."""
    points = []
    touching = sim.feet_on_floor()
    for foot, body in zip(sim.robot.feet, sim.index.foot_bodies, strict=True):
        if body not in touching:
            continue
        R = sim.data.xmat[body].reshape(3, 3)
        origin = sim.data.xpos[body] + R @ foot.sole_offset
        for x, y in foot.sole_polygon:
            points.append((origin + R @ np.array([x, y, 0.0]))[:2])
    return convex_hull(np.array(points))


def push_bounds(sim: Simulation, direction_deg: float, robot: RobotSpec, tasks: TaskConfig,
                swing: tuple[str, float] | None = None) -> dict[str, float]:
    """LIPM capturability bounds for the current COG and feet (simulator truth) along the push direction
    (relative to the robot's start heading, `sim.start`): ΔV_0, ΔV_1 and ΔV_N the largest pushes the legs'
    0-, 1- and N-step plans (`capture_plan`, with the robot file's step length, the task file's step time and
    lateral band: no crossing step) still catch from the COG's state, its walking velocity included (standing
    still, ΔV_0 = ω r, r the distance to the support's edge), N = `[trial] bound_steps`. `swing`: the foot in
    the air and the swing time it has left (walking, single support; it may land as soon as `[stepping]
    min_swing_time_s`); None: both feet down."""
    angle = np.deg2rad(sim.start.world_direction_deg(direction_deg))
    com, velocity = sim.true_com()[:2], sim.true_com_velocity()[:2]
    omega = lipm_omega(robot.nominal_cog_height)
    st = tasks.stepping
    heading = sim.start.rotation()[:2, :2]
    limits = StepLimits.of(robot.max_step_length, st)
    polygon = robot.feet[0].sole_polygon - sole_centre(robot.feet[0])
    centres = {f.name: c[:2] for f, c in zip(robot.feet, sim.foot_positions(), strict=True)}
    foot, left = swing if swing is not None else (None, None)
    earliest = None if left is None else min(st.min_swing_time, left)     # a swing may land early

    def sole(centre: np.ndarray) -> np.ndarray:
        return centre + polygon @ heading.T

    def bound(n: int) -> float:
        return capturable_delta_v(com, velocity, np.array([math.cos(angle), math.sin(angle)]), omega,
                                  lambda xi: plan_capture(xi, centres, sole, omega, limits, st.step_time, n,
                                                          foot, left, heading, earliest))

    n_steps = tasks.trial.bound_steps
    return {"bound_dv0_mps": bound(0), "bound_dv1_mps": bound(1),
            "bound_dvN_mps": bound(n_steps), "bound_steps": n_steps}


def check_trial_spec(spec: TrialSpec, robot: RobotSpec) -> None:
    """Raise a ValueError naming the first field of `spec` a trial cannot run with (`wbc-push` checks its
    arguments the same way before it builds one)."""
    def finite(name: str, value: float, ok: bool = True, allowed: str = "a finite number") -> None:
        if not (isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and ok):
            raise ValueError(f"TrialSpec.{name}: {allowed} (got {value!r})")

    if spec.duration is not None:
        finite("duration", spec.duration, spec.duration > 0, "seconds, a number > 0")
    if not (isinstance(spec.steps, int) and spec.steps >= 1):
        raise ValueError(f"TrialSpec.steps: an integer >= 1 (got {spec.steps!r})")
    if not (isinstance(spec.seed, int) and spec.seed >= 0):
        raise ValueError(f"TrialSpec.seed: an integer >= 0 (got {spec.seed!r})")
    if not (isinstance(spec.trial_seed, int) and spec.trial_seed >= 0):
        raise ValueError(f"TrialSpec.trial_seed: an integer >= 0 (got {spec.trial_seed!r})")
    finite("yaw_deg", spec.yaw_deg)
    for value in spec.start_position:
        finite("start_position", value)
    if spec.push is not None:
        push = spec.push
        if push.body not in robot.body_names:
            raise ValueError(f"PushRequest.body: a body of the robot, one of {list(robot.body_names)} "
                             f"(got {push.body!r})")
        finite("push.direction_deg", push.direction_deg)
        finite("push.dv", push.dv, push.dv >= 0, "m/s, a number >= 0")
        finite("push.duration", push.duration, push.duration > 0, "seconds, a number > 0")


def walk_goal(start_com: np.ndarray, steps: int, step_length: float, yaw_deg: float) -> np.ndarray:
    """Where a walk of `steps` steps from feet side by side, the COG at `start_com` (world x, y) between them,
    brings the COG to rest: `steps` step lengths ahead along the start heading (`gait.plan_footsteps`: each
    step lands a step length ahead of the other foot, and a closing step brings the feet side by side)."""
    heading = math.radians(yaw_deg)
    return np.asarray(start_com, float)[:2] + steps * step_length * np.array([math.cos(heading), math.sin(heading)])


def _push_start(spec: TrialSpec, tasks: TaskConfig, control_period: float) -> float:
    g = tasks.gait
    start = tasks.trial.settle
    if spec.gait == "walk":
        # the pattern starts one tick after the walk request; its first single support stands on the right
        # foot, the second (the first "left single support") one step later
        stride = 2.0 * (g.single_support + g.double_support)
        start += (control_period + g.initial_hold + g.initial_double_support + g.single_support
                  + g.double_support + spec.phase * stride)
    return start


class TrialRun:
    """One trial, stepped in the open: `run_trial` runs it to the end; an envelope runs it to just before the
    push (`run_until_push`), then finishes copies of it with different push sizes (`finish_forked`).

    Recovered (DESIGN, "Trials and benchmarks"): not fallen, and, standing, back at rest when the recovery
    window after the push ends; walking, at the walk's goal once the walk is over (the robot stands, no walk
    to resume), after the window: its COG within one step length of where the unpushed walk ends
    (`walk_goal`), with at most `[trial] max_capture_steps` capture steps since the push. A trial that runs past its
    verdict must also stay up to its end; one given a `duration` that ends sooner is judged at its end. A
    walking trial that has taken more capture steps than that since the push is decided then: not recovered.
    With `stop_when_decided` the trial ends at the verdict. Without a push: not fallen, at rest at the end.
    """

    def __init__(self, spec: TrialSpec, robot: RobotSpec | None = None, tasks: TaskConfig | None = None,
                 keep_log: bool = False, on_tick: Callable[[Simulation], None] | None = None,
                 metrics: bool = True, stop_when_decided: bool = False) -> None:
        if spec.gait not in GAITS:
            raise ValueError(f"unknown gait '{spec.gait}'; expected one of {list(GAITS)}")
        robot = robot or load_robot(spec.robot)
        tasks = tasks or load_tasks(spec.tasks)
        check_trial_spec(spec, robot)
        if spec.ankle_ft is not None and spec.ankle_ft != robot.has_ankle_ft:
            robot = dataclasses.replace(robot, has_ankle_ft=spec.ankle_ft)
        self.spec, self.robot, self.tasks = spec, robot, tasks
        self.keep_log, self.on_tick = keep_log, on_tick
        self.metrics, self.stop_when_decided = metrics, stop_when_decided
        profile = load_profile(spec.reality) if spec.reality is not None else None
        if profile is not None and spec.reality_off:
            profile = profile.without(spec.reality_off)
        self.sim = sim = Simulation(robot, tasks.sim, spec.control_rate_hz, seed=spec.seed, noise=spec.noise,
                                    yaw_deg=spec.start.yaw_deg, position=(spec.start.x, spec.start.y),
                                    reality=profile, trial_seed=spec.trial_seed)
        self.start = sim.start          # (a reality may turn the robot: its model.initial_yaw_deg)
        self.controller = make_controller(spec.variant, robot, tasks.controller, sim.control_period)
        self.walking = spec.gait == "walk"
        g = tasks.gait
        if self.walking:
            if not hasattr(self.controller, "walk"):
                raise ValueError(f"variant '{spec.variant}' cannot walk")
            if not 0.0 <= spec.phase < 1.0:
                raise ValueError(f"push phase must be in [0, 1), got {spec.phase}")
        self.push_start = _push_start(spec, tasks, sim.control_period)
        self.push_end = self.push_start
        if spec.push is not None:
            self._add_push(spec.push)
            self.push_end = self.push_start + spec.push.duration
        self.window_end = self.push_end + tasks.trial.recovery_window
        duration = spec.duration if spec.duration is not None else self.window_end
        if self.walking and spec.duration is None:
            walk_time = (g.initial_hold + g.initial_double_support + (spec.steps + 1) * g.single_support
                         + spec.steps * g.double_support + g.final_double_support)
            st = tasks.stepping
            # a push interrupts the walk: capture steps, a rest, then the rest of the walk as a new pattern
            interruption = (tasks.trial.max_capture_steps * (st.step_time + st.cooldown) + st.rest_time + g.initial_hold
                            + g.initial_double_support + g.final_double_support + tasks.trial.walk_rest
                            ) if spec.push is not None else 0.0
            duration = max(duration, tasks.trial.settle + walk_time + tasks.trial.walk_rest + interruption)
        self.duration = duration
        self.log = TrialLog(self.start)
        self.pelvis0 = sim.pelvis_position()
        self.drift = 0.0
        self.bound: dict[str, float] | None = None
        self.fell, self.fall_time = False, None
        self.verdict: bool | None = None     # recovered, judged at the window's end
        self.ticks = 0
        self.walk_requested = False
        self.goal: np.ndarray | None = None     # walking: where the unpushed walk's COG comes to rest (world x, y)
        self.tracking: list[float] = []
        self._capture_steps_before_push: int | None = None

    def _add_push(self, push: PushRequest) -> None:
        self.sim.pushes.clear()
        self.sim.add_push(push.push_spec(self.robot.total_mass, self.push_start, self.start.yaw_deg))

    @property
    def done(self) -> bool:
        return (self.fell or self.sim.time >= self.duration - 1e-9
                or (self.stop_when_decided and self.verdict is not None))

    def _capture_steps(self) -> list:
        locomotion = getattr(self.controller, "locomotion", None)
        return locomotion.capture_steps if locomotion is not None else []

    def _capture_steps_since_push(self) -> int:
        return len(self._capture_steps()) - (self._capture_steps_before_push or 0)

    def _swing_at_push(self) -> tuple[str, float] | None:
        """Walking, the push in a single support: the swing foot and the swing time it has left (the pattern's
        timing); else None."""
        if not self.walking:
            return None
        g = self.tasks.gait
        where = support_of_stride_phase(self.spec.phase, g.single_support, g.double_support)
        if where is None:
            return None
        support, fraction = where
        return other_foot(support), (1.0 - fraction) * g.single_support

    def goal_error(self) -> float | None:
        """Walking: the COG's horizontal distance from the walk's goal (simulator truth), None before the walk."""
        if self.goal is None:
            return None
        com = self.sim.true_com()[:2]
        return math.hypot(com[0] - self.goal[0], com[1] - self.goal[1])

    def _walk_over(self) -> bool:
        """The controller stands with no walk to come (none playing, asked for, or to resume)."""
        locomotion = self.controller.locomotion
        return not locomotion.walking and locomotion.mode in (Mode.STAND, Mode.SETTLE)

    def _judge(self) -> bool:
        """The recovery verdict (see the class docstring): standing at the window's end, walking once the walk
        is over (or at the trial's end)."""
        speed = self.sim.true_com_velocity()[:2]
        at_rest = math.hypot(speed[0], speed[1]) < self.tasks.trial.rest_velocity
        if not self.walking:
            return at_rest
        error = self.goal_error()
        return (self._capture_steps_since_push() <= self.tasks.trial.max_capture_steps and error is not None
                and error <= self.tasks.gait.step_length)

    def tick(self) -> None:
        sim, controller, spec, tasks = self.sim, self.controller, self.spec, self.tasks
        if self.walking and not self.walk_requested and sim.time >= tasks.trial.settle - 1e-9:
            controller.walk(spec.steps)
            self.walk_requested = True
            self.goal = walk_goal(sim.true_com()[:2], spec.steps, tasks.gait.step_length, self.start.yaw_deg)
        if spec.push is not None and self.bound is None and sim.time >= self.push_start - 1e-9:
            self.bound = push_bounds(sim, spec.push.direction_deg, self.robot, tasks, self._swing_at_push())
            self._capture_steps_before_push = len(self._capture_steps())
        state = sim.read_state()
        command = controller.step(state)
        sim.apply(command)
        sim.step()
        self.ticks += 1
        if self.on_tick is not None:
            self.on_tick(sim)
        pelvis = sim.pelvis_position()
        self.drift = max(self.drift, math.hypot(pelvis[0] - self.pelvis0[0], pelvis[1] - self.pelvis0[1]))
        if self.metrics or self.keep_log:
            self.log.record(sim, controller.last_info, command, pelvis)
        info = controller.last_info
        if self.walking and info is not None and info.locomotion.mode is Mode.WALK:
            # the controller's target is in its frame: the world's axes, origin where the base started
            com, target, start = sim.true_com(), info.references.com.position, self.start
            if start.moved:
                com[0] -= start.x
                com[1] -= start.y
            self.tracking.append(math.hypot(com[0] - target[0], com[1] - target[1]))
        if sim.fallen(tasks.trial):
            self.fell, self.fall_time = True, sim.time
        if spec.push is not None and self.verdict is None:
            if self.fell:
                self.verdict = False
            elif (self.walking and self._capture_steps_before_push is not None
                  and self._capture_steps_since_push() > self.tasks.trial.max_capture_steps):
                self.verdict = False     # already decided: the window's verdict can only say the same
            elif sim.time >= self.window_end - 1e-9 and (not self.walking or self._walk_over()):
                self.verdict = self._judge()

    def run_until(self, t: float) -> None:
        while not self.done and self.sim.time < t - 1e-9:
            self.tick()

    def run_until_push(self) -> None:
        """Run up to the tick at which the push begins (the state every push size of this trial shares)."""
        self.run_until(self.push_start)

    def finish(self) -> TrialResult:
        while not self.done:
            self.tick()
        return self.result()

    def finish_forked(self, push: PushRequest, variant: str | None = None) -> TrialResult:
        """Finish a copy of this run, from where it stands, with `push` instead of the push it was made with,
        and with its controller turned into `variant` when given (`PushRecoveryController.become`: a variant
        that so far computed the same as this run's).

        The copy is a forked process (the same memory, so the result of a fresh `run_trial` with `push` and
        `variant`, to the last bits of rounding, which numpy's array alignment varies from process to process);
        this run stays where it is, for the next push. Only for runs stopped before the push began. Where
        `os.fork` does not exist, the trial is rerun from the start instead.
        """
        if self.spec.push is None or self.bound is not None:
            raise ValueError("finish_forked needs a push trial stopped before its push began")
        variant = self.spec.variant if variant is None else variant
        if not can_switch(self.controller, variant):
            raise ValueError(f"this '{self.spec.variant}' run cannot finish as '{variant}'")
        spec = dataclasses.replace(self.spec, push=push, variant=variant)
        if not hasattr(os, "fork"):
            return TrialRun(spec, self.robot, self.tasks, self.keep_log, None, self.metrics,
                            self.stop_when_decided).finish()
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: finish the trial, send the result, leave without running any cleanup
            code = 0
            try:
                os.close(read_end)
                if variant != self.spec.variant:
                    switch_variant(self.controller, variant)
                self.spec = spec
                self._add_push(push)
                payload = pickle.dumps(("result", self.finish()))
            except BaseException as exc:  # every failure goes back to the parent
                payload, code = pickle.dumps(("error", f"{type(exc).__name__}: {exc}")), 1
            with os.fdopen(write_end, "wb") as out:
                out.write(payload)
            os._exit(code)
        os.close(write_end)
        with os.fdopen(read_end, "rb") as received:
            data = received.read()
        os.waitpid(pid, 0)
        if not data:
            raise RuntimeError(f"forked trial (pid {pid}) died without a result")
        kind, value = pickle.loads(data)
        if kind != "result":
            raise RuntimeError(f"forked trial failed: {value}")
        return value

    def result(self) -> TrialResult:
        sim, spec, controller, tasks = self.sim, self.spec, self.controller, self.tasks
        speed = sim.true_com_velocity()[:2]
        final_speed = math.hypot(speed[0], speed[1])
        if spec.push is None:
            recovered = (not self.fell) and final_speed < tasks.trial.rest_velocity
        else:
            # a trial told to end before its window does is judged at its end
            verdict = self.verdict if self.verdict is not None or self.fell else self._judge()
            recovered = bool(verdict) and not self.fell
        arrays = self.log.arrays() if (self.metrics or self.keep_log) else {}
        metrics: dict[str, object] = {}
        if self.metrics:
            metrics["estimator"] = estimator_rms(arrays)
            if spec.push is not None:
                metrics["detection"] = detection(arrays, self.push_start)
                metrics["am_decay_s"] = angular_momentum_decay(arrays, self.push_start, self.push_end)
                metrics["zmp_p2p_m"] = zmp_peak_to_peak(arrays, self.push_end, spec.push.direction_deg)
            metrics["push_detections"] = false_detections(arrays)
        locomotion = getattr(controller, "locomotion", None)
        if self.walking or spec.push is not None:
            metrics["steps_taken"] = locomotion.steps_taken if locomotion is not None else 0
        if spec.push is not None and locomotion is not None:
            metrics["regulated_ticks"] = controller.regulator.regulated_ticks   # 0: the regulator never acted
        if self.walking:
            metrics.update(travel(self.pelvis0, sim.pelvis_position(), self.start.yaw_deg))
            metrics["goal_error_m"] = self.goal_error()
            tracking = self.tracking
            metrics["com_tracking_rms_m"] = float(np.sqrt(np.mean(np.square(tracking)))) if tracking else None
        if self.walking or spec.push is not None:
            steps = self._capture_steps()
            metrics["capture_steps"] = len(steps)
            extensions = [s.extension for s in steps if s.extension is not None]
            extensions += locomotion.walk_extensions if locomotion is not None else []
            metrics["step_extension_m"] = extensions[0] if extensions else (0.0 if self.walking else None)
        if self.bound is not None:
            metrics.update(self.bound)
        return TrialResult(self.fell, self.fall_time, recovered, sim.time, self.ticks, controller.stats.qp_failures,
                           self.drift, final_speed, None if self.bound is None else self.bound["bound_dv0_mps"],
                           metrics, arrays if self.keep_log else {})


def run_trial(spec: TrialSpec, robot: RobotSpec | None = None, tasks: TaskConfig | None = None,
              keep_log: bool = False, on_tick: Callable[[Simulation], None] | None = None,
              metrics: bool = True, stop_when_decided: bool = False) -> TrialResult:
    """Run one closed-loop trial in MuJoCo. The controller only ever sees `Simulation.read_state()`.

    `on_tick(sim)` runs after every control period (for rendering); it must not change the simulation.
    `metrics` False keeps no per-tick log and reports only the outcome (envelopes); `stop_when_decided`
    ends a push trial at its recovery verdict (see `TrialRun`).
    """
    return TrialRun(spec, robot, tasks, keep_log, on_tick, metrics, stop_when_decided).finish()
