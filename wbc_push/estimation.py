"""State estimation from what a real humanoid reports (no simulator truth): paper §II.A, eqs. (1)-(4).

`StateEstimator` runs once per tick:
1. floating-base orientation and angular velocity from the IMU;
2. base position and linear velocity from leg kinematics, anchored at the feet in contact (weighted by
   their load; a tilted foot does not anchor while the other is flat; a foot the controller is lifting
   does not anchor even while its torques still read load; a foot that slides is re-anchored from the
   other when the anchors stop agreeing with the legs' sole-to-sole vector);
3. the model terms (Pinocchio) at that state, shared with the whole-body QP;
4. foot wrenches: from ankle F/T sensors when the robot has them, otherwise estimated from the measured
   joint torques through the contact Jacobians and the model's dynamics (`JointTorqueWrenchObserver`);
5. contact per foot from the wrenches, with hysteresis;
6. the ZMP from the foot wrenches, eq. (4) in 2-D, and the COG state from `CogKalmanFilter`, eqs. (2)-(3).

The arithmetic of each step is a compiled kernel of `estimation_kernels`; here are the pinocchio calls, the
state kept between ticks and the order of the steps.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from wbc_push.estimation_kernels import (
    EIGEN,
    base_state,
    contact_hysteresis,
    contacts_and_cog,
    filter_wrenches,
    kalman_step,
    leg_odometry,
    observe_wrenches,
    state_rows,
    zmp_from_foot_wrenches,  # noqa: F401  (part of this module's API: eq. (4))
)
from wbc_push.physics import GRAVITY, low_pass_alpha, time_constant_alpha
from wbc_push.robot import RobotSpec
from wbc_push.taskfile import EstimationConfig
from wbc_push.types import RobotState
from wbc_push.wbc.terms import ModelTerms, ModelTermsComputer

STEADY_GAIN_TOLERANCE = 1e-9   # relative change of the Kalman gain below which it is taken as converged

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def quat_wxyz_to_matrix(quat: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = (float(c) for c in quat)
    norm = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def yaw_rotation(rotation: np.ndarray) -> np.ndarray:
    """The rotation about world z that has the same heading as `rotation`."""
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class JointTorqueWrenchObserver:
    """Foot wrenches from measured joint torques, for robots without ankle F/T sensors (the G1).

    The actuated rows of the whole-body dynamics, M_a(q) v̇ + h_a(q, v) = τ + Σ_i J_{i,a}ᵀ f_i, with v̇ by
    finite differences over one tick, give J_aᵀ f = M_a v̇ + h_a − τ_measured. Only the actuated rows are
    used: a force on the floating base (a push on the pelvis) does not enter them, so it does not leak into
    the foot wrenches, and each leg's six joints see only their own foot (a square, well-conditioned block
    away from a stretched knee). Solved by damped least squares, then low-pass filtered (first order,
    cut-off from the task file). Wrenches are in each sole frame, moments about its origin.

    Near a singular leg (a knee stretched straight, as a long step's swing leg passes through) the wrench
    along the lost direction is not observable: the plain solve multiplies the torque and finite-difference
    noise there by up to 1/(2√λ) (with λ = 1e-6: 10⁵ N seen on a swinging foot, which then anchored the
    kinematics). So the damping is selective (Maciejewski-Klein): on JJᵀ = V diag(σ²) Vᵀ,
    f = V diag(1 / (σ² + λ(σ))) Vᵀ J g with λ(σ) = λ₀ + λ_s max(0, 1 − σ²/ε²): healthy directions keep λ₀,
    directions with σ < ε are damped up to λ_s (the gain along them stays below 1/(2√λ_s)).

    An impact (a stance foot slapping down) jumps the joint velocities within a tick; the finite-difference
    v̇ then puts thousands of newtons on both feet for a few ticks (±4 kN seen, their sum near the weight).
    A foot whose raw normal force is beyond ±`max_normal_force` keeps its last filtered wrench for that
    tick instead; `rejected` counts such foot-ticks.
    """

    def __init__(self, n_joints: int, period: float, cutoff_hz: float, damping: float,
                 singular_value: float = 0.0, singular_damping: float = 0.0,
                 max_normal_force: float = math.inf) -> None:
        self.n_joints, self.period, self.damping = n_joints, period, damping
        self.singular_value_sq, self.singular_damping = singular_value * singular_value, singular_damping
        self.max_normal_force = max_normal_force
        self.rejected = 0
        self.alpha = low_pass_alpha(cutoff_hz, period)
        self._v_prev: np.ndarray | None = None
        self._buffers: tuple[np.ndarray, ...] | None = None   # JJᵀ, J g, raw, filtered (NaN: none yet)

    def reset(self) -> None:
        self._v_prev = None
        if self._buffers is not None:
            self._buffers[3][:] = np.nan

    def _buffers_for(self, n_feet: int) -> tuple[np.ndarray, ...]:
        buffers = self._buffers
        if buffers is None or buffers[3].shape[0] != n_feet:
            k = 6 * n_feet
            buffers = self._buffers = (np.empty((k, k)), np.empty(k), np.empty(k), np.full((n_feet, 6), np.nan))
        return buffers

    def _eigen_solve(self, JJt: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """(JJᵀ + λ(σ)) f = J g with the selective damping, on the eigen-decomposition JJᵀ = V diag(σ²) Vᵀ (LAPACK
        directly: numpy's wrappers cost several times these 12x12 problems themselves). Only when a direction
        may be near singular (`estimation_kernels.observe_wrenches` says so); else the plain damped solve there
        is the same answer, without the decomposition."""
        eigenvalues, vectors, info = lapack.dsyevd(JJt)
        if info != 0:
            raise np.linalg.LinAlgError(f"wrench observer: eigen-decomposition failed (LAPACK info {info})")
        damping = self.damping
        if self.singular_value_sq > 0.0:
            damping = damping + self.singular_damping * np.maximum(1.0 - eigenvalues / self.singular_value_sq, 0.0)
        denominator = np.maximum(eigenvalues, 0.0) + damping
        # (no damping at all and an exactly singular leg: its lost direction gets nothing, as least squares would)
        gain = np.divide(1.0, denominator, out=np.zeros_like(denominator), where=denominator > 1e-12)
        return vectors @ ((vectors.T @ rhs) * gain)

    def update(self, terms: ModelTerms, tau_measured: np.ndarray, jacobians: Sequence[np.ndarray],
               periods: int = 1) -> np.ndarray:
        """The filtered foot wrenches, one row per foot. `periods`: control periods since the last sample (a
        stream that skipped samples): v̇ = (v − v_prev) / (n T), and the low-pass steps n periods,
        α_n = 1 − (1 − α)ⁿ."""
        v = terms.v
        period = self.period if periods == 1 else periods * self.period
        alpha = self.alpha if periods == 1 else 1.0 - (1.0 - self.alpha) ** periods
        JJt, rhs, raw, filtered = self._buffers_for(len(jacobians))
        first = self._v_prev is None
        status, rejected = observe_wrenches(tuple(jacobians), terms.mass_matrix, terms.nonlinear, tau_measured, v,
                                            v if first else self._v_prev, not first, period, self.damping,
                                            self.singular_value_sq, JJt, rhs, raw, filtered, alpha,
                                            self.max_normal_force)
        if status == EIGEN:
            raw[:] = self._eigen_solve(JJt, rhs)
            rejected = filter_wrenches(raw, filtered, bool(np.isnan(filtered[0, 0])), alpha,
                                       self.max_normal_force)
        self._v_prev = v.copy()
        self.rejected += rejected
        return filtered.copy()


def ground_wrench_from_ankle_ft(measured: np.ndarray, foot_mass: float, foot_com: np.ndarray,
                                sole_rotation: np.ndarray) -> np.ndarray:
    """Ground wrench on a foot from its ankle F/T reading (the load the foot passes up to the leg).

    The foot is taken at rest: ground + leg + gravity wrenches sum to zero, so the ground wrench is the
    reading minus the foot's own weight (force m g down at the foot's COG `foot_com`, sole frame).
    """
    weight = sole_rotation.T @ np.array([0.0, 0.0, -foot_mass * GRAVITY])
    return np.concatenate([measured[:3] - weight, measured[3:] - np.cross(foot_com, weight)])


class CogKalmanFilter:
    """COG and ZMP per horizontal axis from the LIPM, eqs. (1)-(3): a Kalman filter (`estimation_kernels.kalman_step`,
    filterpy's predict and update, then its steady-state recursion once the gain has converged).

    Per axis the state is (x_COG, ẋ_COG, x_ZMP) and the discrete model (2) with ω² = g / z0 is

        [x, ẋ, p]_{t+1} = [[1, T, 0], [ω²T, 1, −ω²T], [0, 0, 1]] [x, ẋ, p]_t + [0, 0, T]ᵀ u_t,

    u_t = ṗ_t the ZMP velocity (a virtual input: the planned ZMP's rate, zero while standing; the measured
    ZMP's finite difference would feed its noise, amplified by 1/T, straight into the prediction). The sensor
    model (3) observes (x_COG from kinematics, x_ZMP from the foot wrenches, ẍ_COG from the IMU) as
    H = [[1, 0, 0], [0, 0, 1], [ω², 0, −ω²]]. Both axes run in one 6-state filter, block-diagonal, so the
    axes stay independent; Q and R are the per-axis 3x3 covariances of the task file (paper Table I).
    `F`, `B`, `H`, `Q`, `R` are those 6-state matrices; `x`, `P`, `K` the state, its covariance and the gain.
    """

    def __init__(self, period: float, cog_height: float, process_cov: np.ndarray, sensor_cov: np.ndarray,
                 gravity: float = GRAVITY) -> None:
        self.period = period
        self.omega2 = gravity / cog_height
        T, w2 = period, self.omega2
        F_axis = np.array([[1.0, T, 0.0], [w2 * T, 1.0, -w2 * T], [0.0, 0.0, 1.0]])
        B_axis = np.array([[0.0], [0.0], [T]])
        H_axis = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [w2, 0.0, -w2]])
        self.F = np.kron(np.eye(2), F_axis)
        self.B = np.kron(np.eye(2), B_axis)
        self.H = np.kron(np.eye(2), H_axis)
        self.Q = np.kron(np.eye(2), np.asarray(process_cov, dtype=float))
        self.R = np.kron(np.eye(2), np.asarray(sensor_cov, dtype=float))
        self.x = np.zeros(6)
        self.P = np.eye(6)
        self.K = np.zeros((6, 6))
        self._steady_step = np.zeros((6, 6 + 2 + 6))   # [(I − KH)F, (I − KH)B, K]
        self._flags = np.zeros(2, dtype=np.int64)       # initialised, steady
        self._no_rate = np.zeros(2)
        # what `estimation_kernels.kalman_step` works on (the same arrays, changed in place)
        self.arrays = (self.x, self.P, self.K, self.F, self.B, self.H, self.Q, self.R, self._steady_step, self._flags)

    @property
    def initialised(self) -> bool:
        return bool(self._flags[0])

    @property
    def steady(self) -> bool:
        """On the steady-state recursion; set False, the next update runs the full covariance update again."""
        return bool(self._flags[1])

    @steady.setter
    def steady(self, value: bool) -> None:
        self._flags[1] = value

    def reset(self) -> None:
        self._flags[:] = 0

    def update(self, com_xy: np.ndarray, zmp_xy: np.ndarray, com_acc_xy: np.ndarray,
               zmp_rate_xy: np.ndarray | None, periods: int = 1) -> np.ndarray:
        """`periods` predictions (the control periods since the last sample: more than one when the stream
        skipped samples), then one update; returns the state as a (2, 3) array: rows x, y; columns COG, COG
        rate, ZMP. `zmp_rate_xy` None: zero."""
        out = np.empty((2, 3))
        kalman_step(self.arrays, self.rate(zmp_rate_xy), com_xy, zmp_xy, com_acc_xy, periods, STEADY_GAIN_TOLERANCE,
                    out)
        return out

    def rate(self, zmp_rate_xy: np.ndarray | None) -> np.ndarray:
        """The filter's input u: the ZMP rate, zero when None."""
        return self._no_rate if zmp_rate_xy is None else zmp_rate_xy


class ContactDetector:
    """Foot contact from the normal force, with hysteresis: on above `on_force`, off below `off_force`
    (`estimation_kernels.contact_hysteresis`). `in_contact`: per foot of `feet`."""

    def __init__(self, feet: tuple[str, ...], on_force: float, off_force: float) -> None:
        if not off_force < on_force:
            raise ValueError(f"contact hysteresis needs off < on, got {off_force} >= {on_force}")
        self.feet, self.on_force, self.off_force = feet, on_force, off_force
        self.reset()

    def reset(self) -> None:
        self.in_contact = np.ones(len(self.feet), dtype=bool)  # standing on both feet at start

    def update(self, normal_forces: dict[str, float]) -> tuple[str, ...]:
        """The feet in contact after these normal forces (a foot not given keeps its state)."""
        forces = np.array([normal_forces.get(f, math.nan) for f in self.feet])   # NaN passes neither threshold
        contact_hysteresis(forces, self.in_contact, self.on_force, self.off_force)
        return tuple(f for f, on in zip(self.feet, self.in_contact, strict=True) if on)


@dataclass(frozen=True)
class EstimatedState:
    """The robot's state as the controller believes it, from sensors only.

    q, v: Pinocchio configuration (x, y, z, qx, qy, qz, qw, joints) and velocity. `foot_wrenches` are the
    ground wrenches in each sole frame (left, right); `grf` their world sum; `zmp_measured` eq. (4);
    `cog` the Kalman filter's (2, 3) state (rows x, y; columns COG, COG rate, ZMP); `com_acceleration` the
    horizontal acceleration the IMU feels, which unlike the filter's LIPM includes what a push does.
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    stance: tuple[str, ...]
    sole_positions: dict[str, np.ndarray]
    terms: ModelTerms
    foot_wrenches: np.ndarray
    grf: np.ndarray
    zmp_measured: np.ndarray
    cog: np.ndarray
    com_acceleration: np.ndarray  # horizontal, from the pelvis IMU, low-pass filtered
    settled: bool                 # past the estimator's warm-up (filters initialised)
    heading: np.ndarray           # the heading frame: yaw of the estimated base at the first sample (3x3)

    com: np.ndarray = dataclasses.field(init=False)           # Kalman COG in x, y; kinematic COG height
    com_velocity: np.ndarray = dataclasses.field(init=False)  # its rate, likewise
    zmp: np.ndarray = dataclasses.field(init=False)           # the Kalman filter's ZMP

    def __post_init__(self) -> None:
        # computed once per tick and read by many, so read-only
        rows = state_rows(self.cog, self.terms.com, self.terms.com_velocity)
        rows.flags.writeable = False   # (its rows, views, inherit that)
        object.__setattr__(self, "com", rows[0])
        object.__setattr__(self, "com_velocity", rows[1])
        object.__setattr__(self, "zmp", rows[2, :2])


class StateEstimator:
    """The whole estimation chain of one tick (see the module docstring). Reads sensors only.

    Its state between ticks: `anchors` (world sole positions, one row per foot), `load_share` and `friction_use`
    per foot (last tick's), the stance, the last re-anchored slide, the filters'. The arithmetic runs in
    `estimation_kernels`; here the pinocchio calls and the order of the steps."""

    def __init__(self, robot: RobotSpec, config: EstimationConfig, period: float,
                 contact_frames: tuple[str, ...], orientation_frames: tuple[str, ...]) -> None:
        self.robot, self.config, self.period = robot, config, period
        self.model = robot.model
        imu = self.model.frames[self.model.getFrameId(robot.imu_link)]
        base = self.model.frames[self.model.getFrameId(robot.base_link)]
        if imu.parentJoint != base.parentJoint:
            raise ValueError(f"{robot.path}: sensors.imu_link '{robot.imu_link}' must be rigidly attached to "
                             f"the base '{robot.base_link}'")
        self.imu_in_base = (base.placement.inverse() * imu.placement).rotation
        qib = pin.Quaternion(self.imu_in_base)
        self._base_in_imu = np.array([qib.w, -qib.x, -qib.y, -qib.z])  # (w, x, y, z) of the inverse rotation
        self.feet = tuple(f.name for f in robot.feet)
        n = len(self.feet)
        # the stance as `update_contacts`' bit mask -> the feet's names, and (name, index) pairs
        self._stance_names = [tuple(f for i, f in enumerate(self.feet) if mask >> i & 1) for mask in range(1 << n)]
        self._stance_rows = [tuple((f, i) for i, f in enumerate(self.feet) if mask >> i & 1) for mask in range(1 << n)]
        self._sole_ids = [self.model.getFrameId(f.sole_frame) for f in robot.feet]
        self._flat_cosine = float(np.cos(config.anchor_max_tilt))
        self._sole_frames = tuple(f.sole_frame for f in robot.feet)
        frames = tuple(dict.fromkeys((*self._sole_frames, *contact_frames)))
        self.terms_computer = ModelTermsComputer(self.model, frames, orientation_frames)
        self.data = self.model.createData()   # the leg odometry's kinematics
        weight = robot.total_mass * GRAVITY
        self.contacts = ContactDetector(self.feet, config.contact_on_fraction * weight,
                                        config.contact_off_fraction * weight)
        self.observer = JointTorqueWrenchObserver(robot.n_joints, period, config.wrench_cutoff_hz,
                                                  config.wrench_damping, config.wrench_singular_value,
                                                  config.wrench_singular_damping,
                                                  config.wrench_max_normal_fraction * weight)
        self.kalman = CogKalmanFilter(period, robot.nominal_cog_height, config.process_cov, config.sensor_cov)
        self._acc_alpha = low_pass_alpha(config.acceleration_cutoff_hz, period)
        self._friction_alpha = time_constant_alpha(config.slip_friction_time, period)
        self._foot_inertia = []
        for foot in robot.feet:
            frame = self.model.frames[self.model.getFrameId(foot.link)]
            inertia = self.model.inertias[frame.parentJoint]
            sole_in_joint = frame.placement * pin.SE3(np.eye(3), foot.sole_offset)
            self._foot_inertia.append((inertia.mass, sole_in_joint.actInv(inertia.lever)))
        self._R = np.empty((3, 3))   # this tick's base rotation
        self._lifting: dict[tuple[str, ...], np.ndarray] = {}   # the feet a controller lifts -> a mask over `feet`
        self.reset()

    def reset(self) -> None:
        n = len(self.feet)
        self.terms_time_s = 0.0
        self.anchors = np.full((n, 3), np.nan)   # world sole positions, one row per foot (NaN: none yet)
        self._in_stance = np.ones(n, dtype=bool)
        self.stance = self.feet
        self.contacts.reset()
        self.observer.reset()
        self.kalman.reset()
        self._acc_filtered = np.full(2, np.nan)   # NaN: none yet
        self._ticks = 0               # control periods since the first sample
        self._last_t: float | None = None
        self.load_share = np.full(n, 1.0 / n)
        self.friction_use = np.zeros(n)   # |f_xy| / f_z per foot (sole frame), low-pass filtered
        self._last_slip = np.array([-1.0, np.nan])   # (foot index, time) of the last re-anchored slide; −1: none
        self.heading: np.ndarray | None = None

    def update(self, state: RobotState, zmp_rate_reference: np.ndarray | None = None,
               lifting: tuple[str, ...] = ()) -> EstimatedState:
        """One tick. `zmp_rate_reference`: the planned ZMP velocity (the filter's virtual input), default 0.
        `lifting`: feet the controller is lifting (its planned swing feet): they do not anchor the leg
        kinematics while their wrenches still feel them on the floor (a foot peeling off moves with its leg)."""
        model, R = self.model, self._R
        q, v = np.empty(model.nq), np.empty(model.nv)
        norm = base_state(state.imu_quat, self._base_in_imu, self.imu_in_base, state.imu_gyro, state.q, state.dq,
                          q, v, R)
        if not norm > 0.5:
            raise ValueError(f"IMU quaternion {state.imu_quat} is not a rotation")
        # control periods since the last sample: a stream with jitter or drops skips some (each filter and
        # finite difference below steps that long)
        periods = 1 if self._last_t is None else max(1, round((state.t - self._last_t) / self.period))
        self._last_t = state.t
        self._leg_odometry(state.t, q, v)
        mark = time.perf_counter()
        terms = self.terms_computer.compute(q, v)
        self.terms_time_s = time.perf_counter() - mark   # the model terms, shared with the QP (benchmarks)
        if self.heading is None:
            self.heading = yaw_rotation(terms.orientations[self.robot.base_link].rotation)
        sole_terms = [terms.contacts[frame] for frame in self._sole_frames]
        positions = tuple([sole.translation for sole in sole_terms])
        rotations = tuple([sole.rotation for sole in sole_terms])
        wrenches = self._foot_wrenches(terms, state, rotations, periods)
        lifted = self._lifting.get(lifting)
        if lifted is None:
            lifted = self._lifting[lifting] = np.array([f in lifting for f in self.feet])
        contacts = self.contacts
        zmp, grf, cog = np.empty(2), np.empty(3), np.empty((2, 3))
        mask = contacts_and_cog(wrenches, positions, rotations, lifted, _per_periods(self._friction_alpha, periods),
                                contacts.on_force, contacts.off_force, self.config.reanchor_distance,
                                self.friction_use, self.load_share, contacts.in_contact, self._in_stance, self.anchors,
                                terms.com, R, self.imu_in_base, state.imu_acc, _per_periods(self._acc_alpha, periods),
                                self._acc_filtered, self.kalman.arrays, self.kalman.rate(zmp_rate_reference), periods,
                                STEADY_GAIN_TOLERANCE, zmp, grf, cog)
        self.stance = self._stance_names[mask]
        self._ticks += periods
        anchors = self.anchors.copy()
        soles = {f: anchors[i] for f, i in self._stance_rows[mask]}
        return EstimatedState(state.t, q, v, self.stance, soles, terms, wrenches, grf, zmp, cog,
                              self._acc_filtered.copy(), self._ticks * self.period >= self.config.warmup_s,
                              self.heading)

    def _leg_odometry(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """The base position and linear velocity (q[:3], v[:3], written in place) from the leg kinematics at the
        base's orientation (`estimation_kernels.leg_odometry`: anchored at the feet in contact, slides re-anchored);
        the soles relative to the base from one kinematics pass with the base at the origin, at rest."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v)
        soles = tuple([pin.updateFramePlacement(model, data, fid).homogeneous for fid in self._sole_ids])
        velocities = tuple([pin.getFrameVelocity(model, data, fid, LWA).linear for fid in self._sole_ids])
        config = self.config
        leg_odometry(t, soles, velocities, self._R, self.anchors, self.load_share, self.friction_use,
                     self._in_stance, self._last_slip, self._flat_cosine, config.slip_load_share,
                     config.slip_tolerance, config.slip_memory, q, v)

    def _foot_wrenches(self, terms: ModelTerms, state: RobotState, rotations: np.ndarray,
                       periods: int = 1) -> np.ndarray:
        """Ground wrenches in each sole frame: from the ankle F/T sensors when the robot has them, else from the
        joint torques (`JointTorqueWrenchObserver`). `rotations`: the sole frames' (world from sole)."""
        if self.robot.has_ankle_ft and state.foot_wrenches is not None:
            return np.array([ground_wrench_from_ankle_ft(state.foot_wrenches[i], mass, com, rotations[i])
                             for i, (mass, com) in enumerate(self._foot_inertia)])
        return self.observer.update(terms, state.tau, [terms.contacts[f].jacobian for f in self._sole_frames],
                                    periods)


def _per_periods(alpha: float, periods: int) -> float:
    """A first-order low pass's α over `periods` control periods at once: 1 − (1 − α)ⁿ."""
    return alpha if periods == 1 else 1.0 - (1.0 - alpha) ** periods
