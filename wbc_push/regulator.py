"""COG angular-momentum regulator, paper §II.B, eq. (7), for pitch and roll.

    M_d θ̈ + B_d θ̇ + K_d θ = T_ext − T_d,   T_d = 0

The rotational state of the robot about its COG is read as an angle θ (roll about +x, pitch about +y) with
M_d θ̇ = L, L the measured centroidal angular momentum (A_g v from the estimated state). Physically
L̇ = T_ext + T_GRF, where T_GRF is the moment of the ground reaction about the COG, which the whole-body
QP chooses. Asking the QP for T_GRF = −B_d θ̇ − K_d θ (its centroidal angular-momentum task) closes eq. (7)
with T_ext the moment the controller does not make: the push. The robot then answers a push's moment as
the mass-damper-spring of Fig. 3, and the upper body is given the orientation θ (its orientation task).
K_d = M_d ω_n², B_d = 2 ζ ω_n M_d from the natural frequency and damping ratio of the task file.

T_COG of eq. (6) is the paper's measure of that moment; `external_torque` maps it to (roll, pitch):
T_COG,x (sagittal) is minus the moment about +y, T_COG,y the moment about +x. It is logged with the
regulator state for comparison with θ̈ (tests/test_regulator.py checks the second-order response).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wbc_push.cmp import PushSensingOutput
from wbc_push.estimation import EstimatedState
from wbc_push.physics import low_pass_alpha
from wbc_push.taskfile import RegulatorConfig


@dataclass(frozen=True)
class ImpedanceGains:
    inertia: float
    damping: float
    stiffness: float

    @staticmethod
    def from_frequency(inertia: float, natural_frequency_hz: float, damping_ratio: float) -> ImpedanceGains:
        """M_d, B_d = 2ζω_n M_d, K_d = ω_n² M_d."""
        omega = 2.0 * math.pi * natural_frequency_hz
        return ImpedanceGains(inertia, 2.0 * damping_ratio * omega * inertia, omega * omega * inertia)


@dataclass(frozen=True)
class RegulatorOutput:
    angle: np.ndarray                 # θ = (roll about +x, pitch about +y), rad
    rate: np.ndarray                  # θ̇
    momentum_rate: np.ndarray         # world (L̇x, L̇y, 0) asked of the ground reaction: −B θ̇ − K θ
    external_torque: np.ndarray       # T_COG of eq. (6) as (roll, pitch) torques, for logs


def external_torque(cog_moment: np.ndarray) -> np.ndarray:
    """(roll, pitch) torques from T_COG per axis of eq. (6): roll ← T_COG,y, pitch ← −T_COG,x."""
    return np.array([cog_moment[1], -cog_moment[0]])


class AngularMomentumRegulator:
    """Eq. (7) for roll and pitch; `update(dt, L, T_COG)` advances one tick."""

    def __init__(self, gains: ImpedanceGains, max_angle: float, momentum_cutoff_hz: float) -> None:
        self.gains, self.max_angle = gains, max_angle
        self.momentum_cutoff_hz = momentum_cutoff_hz
        self.reset()

    def _alpha(self, dt: float) -> float:
        if dt != self._alpha_dt:
            self._alpha_dt, self._alpha_value = dt, low_pass_alpha(self.momentum_cutoff_hz, dt)
        return self._alpha_value

    def reset(self) -> None:
        self._alpha_dt, self._alpha_value = -1.0, 1.0
        self.angle = np.zeros(2)
        self.rate = np.zeros(2)
        self._momentum: np.ndarray | None = None

    def update(self, dt: float, momentum: np.ndarray, cog_moment: np.ndarray) -> RegulatorOutput:
        """`momentum`: measured centroidal angular momentum (world x, y, z); `cog_moment`: eq. (6).

        The measured momentum is low-pass filtered (first order) before it defines θ̇: it comes from joint
        velocities, and their noise would otherwise reach the motors through the −B θ̇ term.
        """
        g = self.gains
        measured = np.array([momentum[0], momentum[1]])
        if self._momentum is None:
            self._momentum = measured
        else:
            self._momentum = self._momentum + self._alpha(dt) * (measured - self._momentum)
        self.rate = self._momentum / g.inertia
        self.angle = np.clip(self.angle + dt * self.rate, -self.max_angle, self.max_angle)
        rate = -(g.damping * self.rate + g.stiffness * self.angle)
        return RegulatorOutput(self.angle.copy(), self.rate.copy(), np.array([rate[0], rate[1], 0.0]),
                               external_torque(cog_moment))


def rotation_roll_pitch(roll: float, pitch: float) -> np.ndarray:
    """R_y(pitch) R_x(roll)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True)
class LocomotionFlags:
    """What the regulator's schedule needs to know of the last tick's locomotion."""

    walking: bool          # a walking pattern plays (or is about to start)
    stepping: bool         # a capture step is in the air
    stepping_soon: bool    # the capture point is outside the support: a step may be about to start


@dataclass(frozen=True)
class Regulation:
    """The regulator stage's answer for one tick. `impedance` is eq. (7)'s state in the heading frame (roll
    about its x axis, pitch about its y axis), None while the regulator does not act; then the angular-momentum
    task is off and the upper body keeps the heading. The momentum target and rate are world vectors."""

    impedance: RegulatorOutput | None
    momentum_target: np.ndarray      # L* (world), the measured momentum while acting
    momentum_rate: np.ndarray        # L̇* = −B θ̇ − K θ while acting
    momentum_weight: float           # the angular-momentum task's weight this tick
    torso_tilt: np.ndarray           # (roll, pitch) of the upper-body target in the heading frame

    @staticmethod
    def idle() -> Regulation:
        return Regulation(None, np.zeros(3), np.zeros(3), 0.0, np.zeros(2))


class RegulatorStage:
    """Eq. (7) with its schedule. As in the paper, the regulator is enabled when a push is detected. After the
    push state clears it stays on for `hold_s`, then hands back over `release_s`: its task weight and the
    upper body's tilt ramp to zero (share s from 1 to 0), so that the QP's answer does not jump when the task
    leaves; while handing back the impedance state is frozen, not integrated further (at a falling weight θ
    drifts and pulls the momentum with it).

    It answers pushes the feet take in place, and stays out until this push's regulation ends once a capture
    step has been taken since the push, while a walking pattern plays (θ integrates the gait's own momentum
    and drifts to its limit within a step), or while the capture point is outside the support (a step is
    coming and the COG task needs the whole body)."""

    def __init__(self, config: RegulatorConfig, momentum_weight: float, period: float) -> None:
        self.config, self.momentum_weight, self.period = config, momentum_weight, period
        self.impedance = AngularMomentumRegulator(
            ImpedanceGains.from_frequency(config.inertia, config.natural_frequency_hz, config.damping_ratio),
            config.max_angle, config.momentum_cutoff_hz)
        self.enabled = True
        self.reset()

    def reset(self) -> None:
        self.impedance.reset()
        self.regulated_ticks = 0          # ticks whose QP had the regulator's targets
        self._regulating_since: float | None = None
        self._released_at: float | None = None
        self._stepped_since_push = False
        self._release_output: RegulatorOutput | None = None

    def update(self, est: EstimatedState, sensing: PushSensingOutput, locomotion: LocomotionFlags) -> Regulation:
        if not self.enabled:
            return Regulation.idle()
        rc, t, push = self.config, est.t, sensing.push
        if push.pushed:
            if self._regulating_since is None:
                self.impedance.reset()
                self._stepped_since_push = locomotion.stepping
            self._regulating_since, self._released_at = t, None
        elif self._regulating_since is not None:
            self._released_at = self._released_at if self._released_at is not None else t
            if t - self._released_at > rc.hold + rc.release:
                self._regulating_since = None
                self._stepped_since_push = False
        if locomotion.stepping:
            self._stepped_since_push = True
        if (self._regulating_since is None or self._stepped_since_push or locomotion.walking
                or locomotion.stepping_soon):
            return Regulation.idle()
        share = 1.0
        if self._released_at is not None and t - self._released_at > rc.hold:
            share = max(0.0, 1.0 - (t - self._released_at - rc.hold) / max(rc.release, 1e-9))
        momentum = est.terms.momentum[3:]
        heading = est.heading
        if share < 1.0 and self._release_output is not None:
            out = self._release_output
        else:
            # roll and pitch are about the heading's axes: the momentum and T_COG in the heading frame
            moment = heading[:2, :2].T @ sensing.cog_moment
            out = self.impedance.update(self.period, heading.T @ momentum, moment)
            self._release_output = out
        self.regulated_ticks += 1
        return Regulation(out, momentum, heading @ out.momentum_rate, share * self.momentum_weight,
                          share * out.angle)
