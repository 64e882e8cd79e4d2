"""Task files (`wbc_push/tasks/<name>.toml`, or a path): the controller's settings, and an experiment's.

A task file holds the controller's tables (`[wbc]`, `[estimation]`, `[push_monitor]`, `[regulator]`,
`[gait]`, `[stepping]`, `[stream]`: `ControllerConfig`, all a deployment needs, `load_controller_config`) and an
experiment's (`[sim]`, `[trial]`, `[fall]`, with the controller's: `TaskConfig`, `load_tasks`), plus tables
that only some commands read (`EXPERIMENT_TABLES`: `[demo]`, `[reproduce]`, read through `task_table`).
A file may start with `extends = "<name>"` (a shipped task file) or `extends = "<path>.toml"` (relative to
the extending file) and override only what differs, key by key. Every key of every table is validated, and
a key that nothing reads is an error naming the file it is written in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wbc_push.config import (
    ConfigError,
    Section,
    check_known_keys,
    key_sources,
    load_toml,
    resolve_data_file,
    shipped_names,
)

SOLVERS_NATIVE = ("proxsuite",)


@dataclass(frozen=True)
class PDTask:
    """A weighted task with PD gains (vectors per axis where the file gives them)."""

    weight: float
    kp: np.ndarray
    kd: np.ndarray


@dataclass(frozen=True)
class WbcConfig:
    solver: str
    friction_coefficient: float
    cop_margin: float
    min_normal_force: float
    stance_velocity_gain: float
    joint_limit_horizon: float
    torque_limit_scale: float
    com: PDTask
    angular_momentum_weight: float
    angular_momentum_kd: float
    torso_orientation: PDTask
    pelvis_orientation: PDTask
    posture: PDTask
    swing_foot: PDTask                # 6 gains: position xyz, orientation xyz
    acceleration_weight: float
    wrench_weight: np.ndarray        # per sole-wrench component (f_x, f_y, f_z, m_x, m_y, m_z)
    solver_eps_abs: float            # ProxQP's absolute tolerance
    solver_max_iter: int             # ProxQP's iteration limit
    check_tolerance: float           # a solution breaking a torque or contact row by more than this is rejected


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of white noise added to what the simulated robot reports."""

    joint_position: float = 0.0
    joint_velocity: float = 0.0
    joint_torque: float = 0.0
    gyro: float = 0.0
    accelerometer: float = 0.0
    force_torque: float = 0.0

    def any(self) -> bool:
        return any(v > 0 for v in vars(self).values())


@dataclass(frozen=True)
class SimConfig:
    timestep: float
    floor_friction: float
    noise: SensorNoise = SensorNoise()


@dataclass(frozen=True)
class TrialConfig:
    settle: float
    recovery_window: float
    rest_velocity: float
    walk_rest: float
    bound_steps: int
    max_capture_steps: int        # walking: more capture steps than this since the push, and it is not recovered
    fall_height_fraction: float
    fall_max_roll: float
    fall_max_pitch: float


@dataclass(frozen=True)
class EstimationConfig:
    """COG Kalman filter covariances (per axis, paper Table I), wrench observer and contact settings."""

    process_cov: np.ndarray       # Q, 3x3 over (x_COG, ẋ_COG, x_ZMP)
    sensor_cov: np.ndarray        # R, 3x3 over (x_COG, x_ZMP, ẍ_COG) measurements
    wrench_cutoff_hz: float
    wrench_damping: float
    wrench_singular_value: float      # leg Jacobian singular values below this are damped ...
    wrench_singular_damping: float    # ... up to this (selective damped least squares)
    wrench_max_normal_fraction: float # an observed foot normal force beyond this many robot weights is rejected
    contact_on_fraction: float    # of the robot's weight
    contact_off_fraction: float
    acceleration_cutoff_hz: float  # low-pass on the IMU's horizontal acceleration (push sensing)
    warmup_s: float               # filters settle for this long before pushes are looked for
    reanchor_distance: float      # a foot landing closer than this to where it left keeps its old anchor
    slip_load_share: float        # a foot in contact carrying less than this share follows the loaded one
    slip_tolerance: float         # both loaded: anchors this far off the legs' sole-to-sole vector mean a slip
    slip_memory: float            # a slip this soon after the last is the same foot's
    slip_friction_time: float     # time constant of the friction use that decides which foot slid
    anchor_max_tilt: float        # a foot tilted more than this (rad) is rocking on an edge: it does not anchor


@dataclass(frozen=True)
class PushMonitorConfig:
    threshold: float              # eq. (8) x_thre on ‖CMP − ZMP‖
    release_threshold: float
    min_duration: float
    walking_threshold: float      # while walking the pelvis IMU's acceleration strays further from the COG's
    walking_release_threshold: float
    flight_force_fraction: float  # a vertical ground reaction below this share of the weight is flight: no CMP
    side_within_deg: float        # a push direction this close to ±90° of the heading is a side push
    expected_motion: str          # "none", "walking", "always": when eq. (8) discounts the plan's own CMP − ZMP


@dataclass(frozen=True)
class RegulatorConfig:
    inertia: float                # M_d of eq. (7)
    natural_frequency_hz: float
    damping_ratio: float
    max_angle: float              # the upper-body angle target is clipped to ± this
    momentum_cutoff_hz: float     # low-pass on the measured angular momentum
    hold: float                   # stays enabled this long after the push state clears
    release: float                # then its weight ramps to zero over this long


@dataclass(frozen=True)
class GaitConfig:
    step_length: float
    step_width: float
    single_support: float
    double_support: float
    swing_height: float
    initial_double_support: float
    final_double_support: float
    initial_hold: float
    final_hold: float             # the last part of the final double support, the ZMP held at the stance centre
    landing_tolerance: float      # a walking foot that lands farther than this from its plan moves the rest of the walk
    side_by_side_tolerance: float # feet closer than this along the heading are side by side: the left one steps first
    goal_tolerance: float         # a walk that ends farther than this from its goal steps on to it, once


@dataclass(frozen=True)
class SteppingConfig:
    step_time: float              # duration of a capture step
    swing_height: float
    support_margin: float         # a step starts when the capture point leaves the support shrunk by this
    min_width: float              # lateral band of the landing point from the stance foot (no crossing)
    max_width: float
    long_step_min_width: float    # the band's lower end for long steps (feet that pass each other)
    wide_until: float             # fore-aft distance up to which min_width holds
    long_step_from: float         # fore-aft distance from which long_step_min_width holds (linear between)
    rest_time: float              # after a capture step, at rest this long before walking resumes
    trigger_time: float           # the capture point must stay outside this long before a step starts
    retarget_until: float         # the landing point follows the capture point until this share of the swing
    walking_lateral_retarget_until: float   # ... sideways, for a step replacing a walking swing
    resume_walking: bool          # after a capture step and a rest, walk the steps that were left
    cooldown: float               # no new standing capture step this soon after a landing
    swing_choice_margin: float    # standing capture steps swing the foot that captures better by more than this
    replan_tolerance: float       # walking: a push is left to the pattern if it moves the capture step this little
    walking_push_memory: float    # walking: a capture step may start this long after the push state cleared
    min_swing_time: float         # walking: a capture step replacing a swing under way takes at least this
    extension_window: float       # walking: a push the stance foot takes moves the next footstep by the capture
                                  # point's deviation from the plan, measured for this long after detection
    adjust_after: float           # walking: this long into a swing, a sideways DCM error moves the landing ...
    adjust_tolerance: float       # ... when it exceeds this
    far_foot_beyond: float        # standing: feet split along the heading by more than this after a capture step ...
    far_foot_after: float         # ... this long after its landing: the foot farther from the capture point steps
    recentre_after: float         # standing, feet side by side: this long after a capture step's landing the COG
    recentre_time: float          # target moves to the middle of the feet with this time constant
    resume_max_width: float       # a walk resumes from sole centres at most this far apart sideways; from a wider
                                  # stance the foot farther from the capture point first steps in
    resume_rest_velocity: float   # "at rest" before an interrupted walk resumes: horizontal COG speed below this
    recent_landing: float         # a standing capture step this soon after the last landing lifts its stance foot
    side_step_ratio: float        # from double support, ξ off the feet's middle sideways by more than this times its
                                  # fore-aft offset: the foot on that side steps (when the shortfalls do not decide)
    toe_heel_within_deg: float    # a support edge whose normal is within this of the heading is a toe or heel edge


@dataclass(frozen=True)
class StreamConfig:
    """What the controller takes from the sensor stream (`wbc_push.validation`)."""

    max_gap: float                # a sample this long after the last one, or this far before it, is a stream
                                  # interruption: the safe command, then the stages start afresh
    min_step_periods: float       # a sample less than this many control periods after the last one is rejected
    quaternion_norm_tolerance: float   # an IMU quaternion whose norm is off 1 by more than this is not a rotation
    max_repeated_samples: int     # stale samples in a row after a solved tick that get its command again


EXPERIMENT_TABLES: dict[str, tuple[str, ...]] = {
    # the joint-stream runner, `wbc-push run` (wbc_push.bridge.config): deployment, not the controller's tick
    "runner": ("ramp_s", "ramp_again_s", "ramp_gain_start", "ramp_torque_start", "stale_after_periods",
               "max_safe_run_s", "lost_connection_s", "stop_damping_s", "max_tilt_rad", "max_joint_velocity_radps",
               "max_body_rate_radps"),
    # `wbc-push demo` (wbc_push.analysis.demo)
    "demo": ("dv_mps", "directions_deg", "push_duration_s", "push_body", "video_fps", "video_width", "video_height",
             "camera_distance_m", "camera_elevation_deg", "camera_azimuth_offset_deg", "walk_steps", "walk_dv_mps",
             "walk_push_in_single_support"),
    # `wbc-push reproduce` (wbc_push.analysis.reproduce)
    "reproduce": ("paper_force_n", "paper_duration_s", "paper_mass_kg", "scales", "steps", "push_body",
                  "push_in_single_support", "paper"),
    "reproduce.paper": ("am_decay_s", "back_extension_m", "front_stop_m", "back_stop_m",
                        "back_stop_past_reference_m"),
}
"""Tables only some commands read, each with its keys: known to the loaders, validated by their commands."""

EXPERIMENT_SECTIONS = ("sim", "trial", "fall")   # the tables `load_tasks` needs beyond the controller's


@dataclass(frozen=True)
class ControllerConfig:
    """The task file's settings the controller reads, and nothing else (no simulator, no trial)."""

    path: Path
    wbc: WbcConfig
    estimation: EstimationConfig
    push_monitor: PushMonitorConfig
    regulator: RegulatorConfig
    gait: GaitConfig
    stepping: SteppingConfig
    stream: StreamConfig


@dataclass(frozen=True)
class TaskConfig:
    """An experiment's task file: the controller's settings, the simulation's and the trials' (with the fall
    test). The controller's tables are also read through properties of the same names (`tasks.gait`)."""

    path: Path
    controller: ControllerConfig
    sim: SimConfig
    trial: TrialConfig

    @property
    def wbc(self) -> WbcConfig:
        return self.controller.wbc

    @property
    def estimation(self) -> EstimationConfig:
        return self.controller.estimation

    @property
    def push_monitor(self) -> PushMonitorConfig:
        return self.controller.push_monitor

    @property
    def regulator(self) -> RegulatorConfig:
        return self.controller.regulator

    @property
    def gait(self) -> GaitConfig:
        return self.controller.gait

    @property
    def stepping(self) -> SteppingConfig:
        return self.controller.stepping

    @property
    def stream(self) -> StreamConfig:
        return self.controller.stream

    def with_controller(self, **tables: object) -> TaskConfig:
        """A copy with some of the controller's tables replaced (`tasks.with_controller(wbc=...)`)."""
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller, **tables))


def _pd_task(sec: Section, dim: int) -> PDTask:
    def gain(key: str) -> np.ndarray:
        raw = sec.raw(key)
        if isinstance(raw, list):
            arr = sec.array(key, (dim,))
        else:
            arr = np.full(dim, sec.number(key))
        if np.any(arr < 0):
            raise ConfigError(sec.file_of(key), f"{sec.prefix}.{key}", "non-negative gains", raw)
        return arr

    return PDTask(sec.number("weight", low=0.0), gain("kp"), gain("kd"))


def _merged(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _read_chain(path: Path, seen: tuple[Path, ...]) -> tuple[dict, dict[str, Path]]:
    """A task file's tables merged over what it extends, and the file each dotted key is written in."""
    data = load_toml(path)
    parent = data.pop("extends", None)
    own = key_sources(data, path)
    if parent is None:
        return data, own
    if not isinstance(parent, str):
        raise ConfigError(path, "extends", "the name of a shipped task file, or a path to one (relative to this file)",
                          parent)
    try:
        parent_path = resolve_data_file("tasks", parent, relative_to=path.parent)
    except ConfigError as exc:
        raise ConfigError(path, "extends", f"one of {shipped_names('tasks')} or the path of a task file relative "
                          f"to this one (none at {exc.path})", parent) from exc
    if parent_path.resolve() in (*seen, path.resolve()):
        raise ConfigError(path, "extends", "a chain of task files without a cycle", parent)
    base, base_sources = _read_chain(parent_path, (*seen, path.resolve()))
    return _merged(base, data), {**base_sources, **own}


def read_task_file(path: Path) -> Section:
    """The root table of the task file at `path`, what it extends merged in, each key's own file remembered."""
    data, sources = _read_chain(path, ())
    root = Section(path, data, sources=sources)
    root.declare("extends")
    return root


def task_table(tasks: TaskConfig | ControllerConfig, name: str, keys: Sequence[str] | None = None) -> Section:
    """The `[name]` table of the task file behind `tasks` (what it extends included), for tables that only
    some commands read (`[demo]`, `[reproduce]`); a missing table or a key not in `keys` (by default the
    table's keys in `EXPERIMENT_TABLES`) is an error naming the file and the key."""
    keys = EXPERIMENT_TABLES[name] if keys is None else keys
    root = read_task_file(tasks.path)
    if not root.has(name):
        raise ConfigError(tasks.path, name, f"a [{name}] table (see wbc_push/tasks/default.toml)")
    sec = root.section(name)
    unknown = sorted(set(sec.keys()) - set(keys))
    if unknown:
        raise ConfigError(sec.file_of(unknown[0]), f"{name}.{unknown[0]}", f"a known key, one of {sorted(keys)}")
    return sec


def _wbc(root: Section) -> WbcConfig:
    w = root.section("wbc")
    solver = w.string("solver")
    if solver not in SOLVERS_NATIVE:
        import qpsolvers

        allowed = [*SOLVERS_NATIVE, *qpsolvers.available_solvers]
        if solver not in allowed:
            raise ConfigError(w.file_of("solver"), "wbc.solver", f"one of {allowed}", solver)
    am = w.section("angular_momentum")
    reg = w.section("regularisation")
    return WbcConfig(
        solver=solver,
        friction_coefficient=w.number("friction_coefficient", low=0.01, high=2.0),
        cop_margin=w.number("cop_margin_m", low=0.0, high=0.05),
        min_normal_force=w.number("min_normal_force_n", low=0.0),
        stance_velocity_gain=w.number("stance_velocity_gain", low=0.0),
        joint_limit_horizon=w.number("joint_limit_horizon_s", low=1e-4, high=1.0),
        torque_limit_scale=w.number("torque_limit_scale", low=0.1, high=1.0),
        com=_pd_task(w.section("com"), 3),
        angular_momentum_weight=am.number("weight", low=0.0),
        angular_momentum_kd=am.number("kd", low=0.0),
        torso_orientation=_pd_task(w.section("torso_orientation"), 3),
        pelvis_orientation=_pd_task(w.section("pelvis_orientation"), 3),
        posture=_pd_task(w.section("posture"), 1),
        swing_foot=_pd_task(w.section("swing_foot"), 6),
        acceleration_weight=reg.number("acceleration_weight", low=0.0),
        wrench_weight=reg.array("wrench_weight", (6,)),
        solver_eps_abs=w.number("solver_eps_abs", low=1e-12, high=1e-2),
        solver_max_iter=w.integer("solver_max_iter", low=1, high=1_000_000),
        check_tolerance=w.number("check_tolerance", low=0.0, high=1.0),
    )


def _estimation(root: Section) -> EstimationConfig:
    e = root.section("estimation")
    kalman = e.section("kalman")
    covariances = {}
    for key in ("Q", "R"):
        cov = kalman.array(key, (3, 3))
        if not np.allclose(cov, cov.T) or np.min(np.linalg.eigvalsh(cov)) < -1e-12:
            raise ConfigError(kalman.file_of(key), f"estimation.kalman.{key}",
                              "a symmetric positive semi-definite 3x3 matrix", cov.tolist())
        covariances[key] = cov
    if np.min(np.linalg.eigvalsh(covariances["R"])) <= 0:
        raise ConfigError(kalman.file_of("R"), "estimation.kalman.R", "a positive definite 3x3 matrix",
                          covariances["R"].tolist())
    contact = e.section("contact")
    on = contact.number("on_fraction_of_weight", low=0.0, high=1.0)
    off = contact.number("off_fraction_of_weight", low=0.0, high=1.0)
    if not off < on:
        raise ConfigError(contact.file_of("off_fraction_of_weight"), "estimation.contact.off_fraction_of_weight",
                          f"a number below on_fraction_of_weight ({on})", off)
    return EstimationConfig(
        process_cov=covariances["Q"], sensor_cov=covariances["R"],
        wrench_cutoff_hz=e.number("wrench_cutoff_hz", low=0.1, high=1000.0),
        wrench_damping=e.number("wrench_damping", low=0.0),
        wrench_singular_value=e.number("wrench_singular_value", low=0.0, high=10.0),
        wrench_singular_damping=e.number("wrench_singular_damping", low=0.0, high=10.0),
        wrench_max_normal_fraction=e.number("wrench_max_normal_fraction_of_weight", low=0.1, high=1000.0),
        contact_on_fraction=on, contact_off_fraction=off,
        acceleration_cutoff_hz=e.number("acceleration_cutoff_hz", low=0.1, high=1000.0),
        warmup_s=e.number("warmup_s", low=0.0, high=10.0),
        reanchor_distance=e.number("reanchor_distance_m", low=0.0, high=0.5),
        slip_load_share=e.number("slip_load_share", low=0.0, high=0.5),
        slip_tolerance=e.number("slip_tolerance_m", low=0.0, high=0.1),
        slip_memory=e.number("slip_memory_s", low=0.0, high=10.0),
        slip_friction_time=e.number("slip_friction_time_s", low=1e-4, high=1.0),
        anchor_max_tilt=e.number("anchor_max_tilt_rad", low=0.0, high=1.0),
    )


EXPECTED_MOTION = ("none", "walking", "always")


def _push_monitor(root: Section) -> PushMonitorConfig:
    pm = root.section("push_monitor")
    threshold = pm.number("threshold_m", low=1e-4, high=1.0)
    walking = pm.number("walking_threshold_m", low=1e-4, high=1.0)
    push_monitor = PushMonitorConfig(threshold, pm.number("release_threshold_m", low=1e-5, high=threshold),
                                     pm.number("min_duration_s", low=0.0, high=1.0), walking,
                                     pm.number("walking_release_threshold_m", low=1e-5, high=walking),
                                     pm.number("flight_force_fraction_of_weight", low=0.0, high=1.0),
                                     pm.number("side_within_deg", low=0.0, high=90.0),
                                     pm.string("expected_motion", EXPECTED_MOTION))
    for key, on, off in (("release_threshold_m", threshold, push_monitor.release_threshold),
                         ("walking_release_threshold_m", walking, push_monitor.walking_release_threshold)):
        if not off < on:
            raise ConfigError(pm.file_of(key), f"push_monitor.{key}", f"a number below its threshold ({on})", off)
    return push_monitor


def _regulator(root: Section) -> RegulatorConfig:
    rg = root.section("regulator")
    return RegulatorConfig(
        inertia=rg.number("inertia_kgm2", low=1e-3), natural_frequency_hz=rg.number("natural_frequency_hz", low=0.01),
        damping_ratio=rg.number("damping_ratio", low=0.0), max_angle=rg.number("max_angle_rad", low=0.0, high=1.5),
        momentum_cutoff_hz=rg.number("momentum_cutoff_hz", low=0.1, high=1000.0),
        hold=rg.number("hold_s", low=0.0, high=60.0), release=rg.number("release_s", low=0.0, high=60.0))


def _gait(root: Section) -> GaitConfig:
    gs = root.section("gait")
    gait = GaitConfig(
        step_length=gs.number("step_length_m", low=0.0, high=1.0),
        step_width=gs.number("step_width_m", low=0.05, high=1.0),
        single_support=gs.number("single_support_s", low=0.1, high=20.0),
        double_support=gs.number("double_support_s", low=0.0, high=20.0),
        swing_height=gs.number("swing_height_m", low=0.0, high=0.3),
        initial_double_support=gs.number("initial_double_support_s", low=0.1, high=20.0),
        final_double_support=gs.number("final_double_support_s", low=0.1, high=20.0),
        initial_hold=gs.number("initial_hold_s", low=0.0, high=20.0),
        final_hold=gs.number("final_hold_s", low=0.0, high=20.0),
        landing_tolerance=gs.number("landing_tolerance_m", low=0.0, high=1.0),
        side_by_side_tolerance=gs.number("side_by_side_tolerance_m", low=0.0, high=0.5),
        goal_tolerance=gs.number("goal_tolerance_m", low=0.0, high=1.0),
    )
    if not gait.final_hold < gait.final_double_support:
        raise ConfigError(gs.file_of("final_hold_s"), "gait.final_hold_s",
                          f"a number below final_double_support_s ({gait.final_double_support})", gait.final_hold)
    return gait


def _stepping(root: Section) -> SteppingConfig:
    st = root.section("stepping")
    stepping = SteppingConfig(
        step_time=st.number("step_time_s", low=0.1, high=5.0),
        swing_height=st.number("swing_height_m", low=0.0, high=0.3),
        support_margin=st.number("support_margin_m", low=-0.2, high=0.2),
        min_width=st.number("min_width_m", low=0.05, high=1.0),
        max_width=st.number("max_width_m", low=0.05, high=1.5),
        long_step_min_width=st.number("long_step_min_width_m", low=0.0, high=1.0),
        wide_until=st.number("wide_until_m", low=0.0, high=1.0),
        long_step_from=st.number("long_step_from_m", low=0.0, high=1.5),
        rest_time=st.number("rest_time_s", low=0.0, high=20.0),
        trigger_time=st.number("trigger_time_s", low=0.0, high=1.0),
        retarget_until=st.number("retarget_until", low=0.0, high=1.0),
        walking_lateral_retarget_until=st.number("walking_lateral_retarget_until", low=0.0, high=1.0),
        resume_walking=st.boolean("resume_walking"),
        cooldown=st.number("cooldown_s", low=0.0, high=5.0),
        swing_choice_margin=st.number("swing_choice_margin_m", low=0.0, high=10.0),
        replan_tolerance=st.number("replan_tolerance_m", low=0.0, high=1.0),
        walking_push_memory=st.number("walking_push_memory_s", low=0.0, high=5.0),
        min_swing_time=st.number("min_swing_time_s", low=0.05, high=5.0),
        extension_window=st.number("extension_window_s", low=0.0, high=5.0),
        adjust_after=st.number("adjust_after_s", low=0.0, high=5.0),
        adjust_tolerance=st.number("adjust_tolerance_m", low=0.0, high=1.0),
        far_foot_beyond=st.number("far_foot_step_beyond_m", low=0.0, high=5.0),
        far_foot_after=st.number("far_foot_step_after_s", low=0.0, high=10.0),
        recentre_after=st.number("recentre_after_s", low=0.0, high=10.0),
        recentre_time=st.number("recentre_time_constant_s", low=0.01, high=10.0),
        resume_max_width=st.number("resume_max_width_m", low=0.0, high=5.0),
        resume_rest_velocity=st.number("resume_rest_velocity_mps", low=0.0, high=1.0),
        recent_landing=st.number("recent_landing_s", low=0.0, high=10.0),
        side_step_ratio=st.number("side_step_ratio", low=0.0, high=100.0),
        toe_heel_within_deg=st.number("toe_heel_within_deg", low=0.0, high=90.0),
    )
    if not stepping.min_width < stepping.max_width:
        raise ConfigError(st.file_of("max_width_m"), "stepping.max_width_m",
                          f"a number above min_width_m ({stepping.min_width})", stepping.max_width)
    if not stepping.long_step_min_width <= stepping.min_width:
        raise ConfigError(st.file_of("long_step_min_width_m"), "stepping.long_step_min_width_m",
                          f"a number at most min_width_m ({stepping.min_width})", stepping.long_step_min_width)
    if not stepping.wide_until < stepping.long_step_from:
        raise ConfigError(st.file_of("long_step_from_m"), "stepping.long_step_from_m",
                          f"a number above wide_until_m ({stepping.wide_until})", stepping.long_step_from)
    return stepping


def _stream(root: Section) -> StreamConfig:
    sm = root.section("stream")
    return StreamConfig(max_gap=sm.number("max_gap_s", low=1e-4, high=10.0),
                        min_step_periods=sm.number("min_step_periods", low=0.0, high=1.0),
                        quaternion_norm_tolerance=sm.number("quaternion_norm_tolerance", low=0.0, high=0.5),
                        max_repeated_samples=sm.integer("max_repeated_samples", low=0, high=100))


def _controller(root: Section) -> ControllerConfig:
    return ControllerConfig(root.path, _wbc(root), _estimation(root), _push_monitor(root), _regulator(root),
                            _gait(root), _stepping(root), _stream(root))


def _sim(root: Section) -> SimConfig:
    s = root.section("sim")
    noise = SensorNoise()
    if s.has("noise"):
        ns = s.section("noise")
        noise = SensorNoise(**{k: ns.number(k, low=0.0, default=0.0) for k in vars(SensorNoise())})
    return SimConfig(timestep=s.number("timestep_s", low=1e-4, high=0.002),
                     floor_friction=s.number("floor_friction", low=0.0, high=5.0), noise=noise)


def _trial_settings(root: Section) -> dict[str, float | int]:
    t = root.section("trial")
    return dict(settle=t.number("settle_s", low=0.0), recovery_window=t.number("recovery_window_s", low=0.0),
                rest_velocity=t.number("rest_velocity_mps", low=0.0), walk_rest=t.number("walk_rest_s", low=0.0),
                bound_steps=t.integer("bound_steps", low=1, high=20),
                max_capture_steps=t.integer("max_capture_steps", low=0, high=50))


def _fall_settings(root: Section) -> dict[str, float]:
    f = root.section("fall")
    return dict(fall_height_fraction=f.number("height_fraction", low=0.0, high=1.0),
                fall_max_roll=f.number("max_roll_rad", low=0.0), fall_max_pitch=f.number("max_pitch_rad", low=0.0))


def load_controller_config(name_or_path: str = "default") -> ControllerConfig:
    """Load and validate the controller's tables of a task file (a shipped name, or a path).

    The file needs only `[wbc]`, `[estimation]`, `[push_monitor]`, `[regulator]`, `[gait]`, `[stepping]` and
    `[stream]` (a deployment's file); `[sim]`, `[trial]` and `[fall]`, where present, are validated all the same."""
    root = read_task_file(resolve_data_file("tasks", name_or_path))
    controller = _controller(root)
    if root.has("sim"):
        _sim(root)
    if root.has("trial"):
        _trial_settings(root)
    if root.has("fall"):
        _fall_settings(root)
    check_known_keys(root, EXPERIMENT_TABLES)
    return controller


def load_tasks(name_or_path: str = "default") -> TaskConfig:
    """Load and validate an experiment's task file (a shipped name such as "default", or a path): the
    controller's tables, and `[sim]`, `[trial]` and `[fall]`, which it must have."""
    path = resolve_data_file("tasks", name_or_path)
    root = read_task_file(path)
    controller = _controller(root)
    for name in EXPERIMENT_SECTIONS:
        if not root.has(name):
            raise ConfigError(path, name, f"a [{name}] table: an experiment's task file needs "
                              f"{', '.join(f'[{n}]' for n in EXPERIMENT_SECTIONS)} (a file with only the "
                              "controller's tables loads with load_controller_config)")
    sim = _sim(root)
    trial = TrialConfig(**_trial_settings(root), **_fall_settings(root))
    check_known_keys(root, EXPERIMENT_TABLES)
    return TaskConfig(path, controller, sim, trial)
